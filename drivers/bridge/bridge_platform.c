/* POSIX and Windows implementations of bridge_platform.h. */
#if !defined(_WIN32) && !defined(_DEFAULT_SOURCE)
#define _DEFAULT_SOURCE  /* cfmakeraw, getaddrinfo, MSG_NOSIGNAL */
#endif
#include "bridge_platform.h"

#include <errno.h>
#include <stdio.h>
#include <string.h>
#include <time.h>

#ifdef _WIN32
#include <windows.h>
#include <bcrypt.h>
#else
#include <fcntl.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>
#endif

volatile sig_atomic_t ha_stop_requested;

#ifdef _WIN32

static HANDLE stopped_event;

/* Runs on a thread of its own. For a console close, logoff-less shutdown or the like Windows ends
 * the process when the handler returns, so it waits (up to 5 s) for main to have cleaned up. */
static BOOL WINAPI on_console_event(DWORD event)
{
    switch (event) {
    case CTRL_C_EVENT:
    case CTRL_BREAK_EVENT:
        ha_stop_requested = 1;
        return TRUE;
    case CTRL_CLOSE_EVENT:
    case CTRL_SHUTDOWN_EVENT:
        ha_stop_requested = 1;
        if (stopped_event)
            WaitForSingleObject(stopped_event, 5000);
        return TRUE;
    case CTRL_LOGOFF_EVENT:
        return TRUE;  /* a user logging off must not stop a bridge run as a service */
    default:
        return FALSE;
    }
}

void ha_install_stop_handlers(void)
{
    stopped_event = CreateEventW(NULL, TRUE, FALSE, NULL);
    SetConsoleCtrlHandler(on_console_event, TRUE);
}

void ha_stopped(void)
{
    if (stopped_event)
        SetEvent(stopped_event);
}

int64_t ha_monotonic_ns(void)
{
    static LARGE_INTEGER freq;
    LARGE_INTEGER c;
    if (!freq.QuadPart)
        QueryPerformanceFrequency(&freq);
    QueryPerformanceCounter(&c);
    /* split to keep c * 1e9 from overflowing */
    return (int64_t)(c.QuadPart / freq.QuadPart) * 1000000000LL +
           (int64_t)(c.QuadPart % freq.QuadPart) * 1000000000LL / freq.QuadPart;
}

void ha_sleep_ns(int64_t ns)
{
    DWORD ms = (DWORD)((ns + 999999) / 1000000);
    Sleep(ms ? ms : 1);
}

int ha_random_bytes(uint8_t *out, size_t n)
{
    return BCryptGenRandom(NULL, out, (ULONG)n, BCRYPT_USE_SYSTEM_PREFERRED_RNG) == 0 ? 0 : -1;
}

int ha_net_init(void)
{
    WSADATA w;
    return WSAStartup(MAKEWORD(2, 2), &w) == 0 ? 0 : -1;
}

const char *ha_socket_error(void)
{
    static char text[256];
    int code = WSAGetLastError();
    DWORD n = FormatMessageA(FORMAT_MESSAGE_FROM_SYSTEM | FORMAT_MESSAGE_IGNORE_INSERTS, NULL, (DWORD)code, 0, text,
                             sizeof text, NULL);
    while (n && (text[n - 1] == '\n' || text[n - 1] == '\r' || text[n - 1] == '.')) text[--n] = 0;
    if (!n)
        snprintf(text, sizeof text, "Winsock error %d", code);
    return text;
}

void ha_close_socket(ha_socket_t s) { closesocket(s); }

int ha_set_nonblocking(ha_socket_t s)
{
    u_long on = 1;
    return ioctlsocket(s, FIONBIO, &on) == 0 ? 0 : -1;
}

static int would_block(void) { return WSAGetLastError() == WSAEWOULDBLOCK; }

#else  /* POSIX */

static void on_signal(int sig) { (void)sig; ha_stop_requested = 1; }

void ha_install_stop_handlers(void)
{
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);
}

void ha_stopped(void) {}

int64_t ha_monotonic_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

void ha_sleep_ns(int64_t ns)
{
    struct timespec ts = {(time_t)(ns / 1000000000LL), (long)(ns % 1000000000LL)};
    nanosleep(&ts, NULL);
}

int ha_random_bytes(uint8_t *out, size_t n)
{
    int fd = open("/dev/urandom", O_RDONLY | O_CLOEXEC);
    if (fd < 0)
        return -1;
    size_t got = 0;
    while (got < n) {
        ssize_t r = read(fd, out + got, n - got);
        if (r <= 0 && errno != EINTR) { close(fd); return -1; }
        if (r > 0) got += (size_t)r;
    }
    close(fd);
    return 0;
}

int ha_net_init(void) { return 0; }

const char *ha_socket_error(void) { return strerror(errno); }

void ha_close_socket(ha_socket_t s) { close(s); }

int ha_set_nonblocking(ha_socket_t s)
{
    int flags = fcntl(s, F_GETFL);
    return flags >= 0 && fcntl(s, F_SETFL, flags | O_NONBLOCK) == 0 ? 0 : -1;
}

static int would_block(void) { return errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR; }

#endif

int ha_wait_readable(ha_socket_t s, int timeout_ms)
{
    fd_set r;
    FD_ZERO(&r);
    FD_SET(s, &r);
    struct timeval tv = {timeout_ms / 1000, (timeout_ms % 1000) * 1000};
    int n = select((int)s + 1, &r, NULL, NULL, &tv);
    return n < 0 ? (errno == EINTR ? 0 : -1) : n > 0;
}

static int wait_writable(ha_socket_t s, int timeout_ms)
{
    fd_set w;
    FD_ZERO(&w);
    FD_SET(s, &w);
    struct timeval tv = {timeout_ms / 1000, (timeout_ms % 1000) * 1000};
    return select((int)s + 1, NULL, &w, NULL, &tv);
}

int ha_send_all(ha_socket_t s, const uint8_t *data, size_t len)
{
    size_t off = 0;
    while (off < len) {
        if (ha_stop_requested)
            return 1;
#ifdef _WIN32
        int n = send(s, (const char *)data + off, (int)(len - off), 0);
#else
        ssize_t n = send(s, data + off, len - off, MSG_NOSIGNAL);
#endif
        if (n > 0) {
            off += (size_t)n;
            continue;
        }
        if (n < 0 && would_block()) {
            wait_writable(s, 100);  /* the slice in which a stop request is seen */
            continue;
        }
        return -1;
    }
    return 0;
}

int ha_recv_exact(ha_socket_t s, uint8_t *out, size_t len, int timeout_ms)
{
    int64_t deadline = ha_monotonic_ns() + (int64_t)timeout_ms * 1000000LL;
    size_t got = 0;
    while (got < len) {
        int64_t left_ms = (deadline - ha_monotonic_ns()) / 1000000LL;
        if (left_ms <= 0 || ha_stop_requested || ha_wait_readable(s, (int)left_ms) < 0)
            return -1;
#ifdef _WIN32
        int n = recv(s, (char *)out + got, (int)(len - got), 0);
#else
        ssize_t n = recv(s, out + got, len - got, 0);
#endif
        if (n == 0)
            return -1;
        if (n < 0) {
            if (would_block()) continue;
            return -1;
        }
        got += (size_t)n;
    }
    return 0;
}
