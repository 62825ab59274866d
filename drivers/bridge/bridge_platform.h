/* What differs between POSIX and Windows for hapticalign_bridge: the clock, sleeping, stopping
 * (signals / a console control handler), sockets (BSD / Winsock) and random bytes. The servo
 * callback and the encoder never see any of it.
 */
#ifndef HAPTICALIGN_BRIDGE_PLATFORM_H
#define HAPTICALIGN_BRIDGE_PLATFORM_H

#include <signal.h>
#include <stddef.h>
#include <stdint.h>

#ifdef _WIN32
#include <winsock2.h>
#include <ws2tcpip.h>
typedef SOCKET ha_socket_t;
#define HA_NO_SOCKET INVALID_SOCKET
#else
typedef int ha_socket_t;
#define HA_NO_SOCKET (-1)
#endif

/* Set by SIGTERM/SIGINT (POSIX) or by Ctrl-C, Ctrl-Break, closing the console and system
 * shutdown (Windows, which is also how service wrappers stop a console program). */
extern volatile sig_atomic_t ha_stop_requested;

/* Install the stop handlers. On POSIX without SA_RESTART, so SIGTERM interrupts a blocked write;
 * SIGPIPE ignored (a reader that went is an error from send, not a signal). */
void ha_install_stop_handlers(void);
/* Tell a Windows console handler waiting on a close or shutdown event that cleanup is done. */
void ha_stopped(void);

/* ns on a monotonic clock (CLOCK_MONOTONIC; QueryPerformanceCounter on Windows): any epoch. */
int64_t ha_monotonic_ns(void);
/* Sleep about ns (at least 1 ms on Windows, whose sleeps count whole milliseconds). */
void ha_sleep_ns(int64_t ns);

/* n bytes from the system's CSPRNG (/dev/urandom; BCryptGenRandom). 0, or -1 on failure. */
int ha_random_bytes(uint8_t *out, size_t n);

/* Sockets. ha_net_init once before any (WSAStartup); the last socket error as text. */
int ha_net_init(void);
const char *ha_socket_error(void);
void ha_close_socket(ha_socket_t s);
int ha_set_nonblocking(ha_socket_t s);
/* 1 readable (or a listener with a connection waiting), 0 not within timeout_ms, -1 error. */
int ha_wait_readable(ha_socket_t s, int timeout_ms);
/* Send all len bytes on a non-blocking socket, waiting for room in slices so a stop request is
 * seen. 0 sent, -1 error (the reader went), 1 stopped before all was sent. */
int ha_send_all(ha_socket_t s, const uint8_t *data, size_t len);
/* Receive exactly len bytes within timeout_ms: 0, or -1 (closed, error or too slow). */
int ha_recv_exact(ha_socket_t s, uint8_t *out, size_t len, int timeout_ms);

#endif
