/* The bridge's TCP output (--tcp HOST:PORT): a listener, one reader at a time, keyless or keyed
 * (link_auth.h). Built on bridge_platform.h, the same on POSIX and Windows.
 */
#ifndef HAPTICALIGN_BRIDGE_TCP_H
#define HAPTICALIGN_BRIDGE_TCP_H

#include "bridge_platform.h"
#include "link_auth.h"

/* Listen on HOST:PORT ("127.0.0.1:7700", "0.0.0.0:7700", "[::1]:7700"). *loopback is set when
 * the address is a loopback one (127/8, ::1): only there may frames go out unkeyed. Prints what
 * is wrong and returns HA_NO_SOCKET on failure. */
ha_socket_t ha_tcp_listen(const char *host_port, int *loopback);

/* A reader that is waiting to connect, or HA_NO_SOCKET. With key (keyed mode) it runs the
 * handshake first (2 s at most); a reader that does not prove the key is closed, counted in
 * *refused and reported, and HA_NO_SOCKET is returned. The socket returned is non-blocking with
 * TCP_NODELAY (a 96-byte frame each millisecond must not wait for Nagle). */
ha_socket_t ha_tcp_accept(ha_socket_t listener, const uint8_t *key, ha_link_t *link, unsigned long *refused);

#endif
