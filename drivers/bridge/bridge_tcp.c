/* The bridge's TCP output: see bridge_tcp.h. */
#if !defined(_WIN32) && !defined(_DEFAULT_SOURCE)
#define _DEFAULT_SOURCE  /* cfmakeraw, getaddrinfo, MSG_NOSIGNAL */
#endif
#include "bridge_tcp.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifndef _WIN32
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <sys/socket.h>
#endif

#define HANDSHAKE_MS 2000

static int is_loopback(const struct sockaddr *a)
{
    if (a->sa_family == AF_INET)
        return (ntohl(((const struct sockaddr_in *)a)->sin_addr.s_addr) >> 24) == 127;
    if (a->sa_family == AF_INET6) {
        static const uint8_t one[16] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1};
        return !memcmp(&((const struct sockaddr_in6 *)a)->sin6_addr, one, 16);
    }
    return 0;
}

ha_socket_t ha_tcp_listen(const char *host_port, int *loopback)
{
    char host[256];
    const char *colon = strrchr(host_port, ':');
    size_t hlen = colon ? (size_t)(colon - host_port) : 0;
    char *end = NULL;
    long port = colon ? strtol(colon + 1, &end, 10) : 0;
    if (!colon || !hlen || hlen >= sizeof host || !end || *end || end == colon + 1 || port < 1 || port > 65535) {
        fprintf(stderr, "hapticalign_bridge: --tcp %s: expected HOST:PORT with a port from 1 to 65535\n", host_port);
        return HA_NO_SOCKET;
    }
    memcpy(host, host_port, hlen);
    host[hlen] = 0;
    if (host[0] == '[' && host[hlen - 1] == ']') {  /* [::1]:7700 */
        memmove(host, host + 1, hlen - 2);
        host[hlen - 2] = 0;
    }
    struct addrinfo hints, *res = NULL;
    memset(&hints, 0, sizeof hints);
    hints.ai_family = AF_UNSPEC;
    hints.ai_socktype = SOCK_STREAM;
    hints.ai_flags = AI_PASSIVE;
    int rc = getaddrinfo(host, colon + 1, &hints, &res);
    if (rc != 0 || !res) {
        fprintf(stderr, "hapticalign_bridge: --tcp %s: cannot resolve %s: %s\n", host_port, host, gai_strerror(rc));
        return HA_NO_SOCKET;
    }
    ha_socket_t s = socket(res->ai_family, SOCK_STREAM, 0);
    if (s == HA_NO_SOCKET) {
        fprintf(stderr, "hapticalign_bridge: --tcp %s: socket: %s\n", host_port, ha_socket_error());
        freeaddrinfo(res);
        return HA_NO_SOCKET;
    }
    int on = 1;
#ifdef _WIN32
    /* Windows' SO_REUSEADDR would let another program take the port; exclusive use instead (a
     * restarted bridge still binds: Windows keeps no listener's port in TIME_WAIT) */
    setsockopt(s, SOL_SOCKET, SO_EXCLUSIVEADDRUSE, (const char *)&on, sizeof on);
#else
    /* a bridge restarted by systemd binds again at once, whatever its last reader left in TIME_WAIT */
    setsockopt(s, SOL_SOCKET, SO_REUSEADDR, &on, sizeof on);
#endif
    if (bind(s, res->ai_addr, (int)res->ai_addrlen) != 0 || listen(s, 4) != 0) {
        fprintf(stderr, "hapticalign_bridge: cannot listen on %s: %s\n", host_port, ha_socket_error());
        ha_close_socket(s);
        freeaddrinfo(res);
        return HA_NO_SOCKET;
    }
    *loopback = is_loopback(res->ai_addr);
    freeaddrinfo(res);
    return s;
}

/* The keyed handshake on a fresh reader (link_auth.h): 1 when it proved the key. */
static int handshake(ha_socket_t s, const uint8_t *key, ha_link_t *link)
{
    uint8_t nonce[HA_LINK_NONCE_SIZE], hello[HA_LINK_HELLO_SIZE], answer[HA_LINK_ANSWER_SIZE], proof[HA_LINK_PROOF_SIZE];
    if (ha_random_bytes(nonce, sizeof nonce) != 0) {
        fprintf(stderr, "hapticalign_bridge: no random bytes for the handshake's nonce\n");
        return 0;
    }
    ha_link_hello(nonce, hello);
    if (ha_send_all(s, hello, sizeof hello) != 0 || ha_recv_exact(s, answer, sizeof answer, HANDSHAKE_MS) != 0) {
        fprintf(stderr, "hapticalign_bridge: reader refused: no answer to the handshake within %d ms\n", HANDSHAKE_MS);
        return 0;
    }
    if (!ha_link_accept(key, nonce, answer, link, proof)) {
        fprintf(stderr, "hapticalign_bridge: reader refused: its answer does not prove the station key "
                        "(a wrong key, or not a hapticalign daemon)\n");
        return 0;
    }
    return ha_send_all(s, proof, sizeof proof) == 0;
}

ha_socket_t ha_tcp_accept(ha_socket_t listener, const uint8_t *key, ha_link_t *link, unsigned long *refused)
{
    if (ha_wait_readable(listener, 0) <= 0)
        return HA_NO_SOCKET;
    struct sockaddr_storage peer;
    socklen_t plen = sizeof peer;
    ha_socket_t s = accept(listener, (struct sockaddr *)&peer, &plen);
    if (s == HA_NO_SOCKET)
        return HA_NO_SOCKET;
    char name[NI_MAXHOST] = "?";
    getnameinfo((struct sockaddr *)&peer, plen, name, sizeof name, NULL, 0, NI_NUMERICHOST);
    int on = 1;
    setsockopt(s, IPPROTO_TCP, TCP_NODELAY, (const char *)&on, sizeof on);
    if (ha_set_nonblocking(s) != 0) {
        ha_close_socket(s);
        return HA_NO_SOCKET;
    }
    if (key && !handshake(s, key, link)) {
        (*refused)++;
        fprintf(stderr, "hapticalign_bridge: closed the connection from %s (%lu refused so far)\n", name, *refused);
        ha_close_socket(s);
        return HA_NO_SOCKET;
    }
    fprintf(stderr, "hapticalign_bridge: reader connected from %s%s\n", name, key ? " (keyed)" : "");
    return s;
}
