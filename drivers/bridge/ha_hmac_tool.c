/* ha_hmac_tool KEY_HEX MESSAGE_HEX: prints HMAC-SHA256(key, message) in hex, the whole 32 bytes.
 * Only for the tests (tests/test_link_hmac.py checks it against RFC 4231's vectors); the bridge
 * links hmac_sha256.c itself. Exit status 2 for an argument that is not hex. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "hmac_sha256.h"

static int hexval(int c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

static uint8_t *unhex(const char *s, size_t *len, const char *what)
{
    size_t n = strlen(s);
    if (n % 2) { fprintf(stderr, "ha_hmac_tool: %s has an odd number of hex digits\n", what); return NULL; }
    uint8_t *out = malloc(n / 2 + 1);
    for (size_t i = 0; i < n / 2; i++) {
        int hi = hexval(s[2 * i]), lo = hexval(s[2 * i + 1]);
        if (hi < 0 || lo < 0) { fprintf(stderr, "ha_hmac_tool: %s is not hex at digit %zu\n", what, 2 * i); free(out); return NULL; }
        out[i] = (uint8_t)(hi << 4 | lo);
    }
    *len = n / 2;
    return out;
}

int main(int argc, char **argv)
{
    if (argc != 3) { fprintf(stderr, "usage: %s KEY_HEX MESSAGE_HEX\n", argv[0]); return 2; }
    size_t klen, mlen;
    uint8_t *key = unhex(argv[1], &klen, "KEY_HEX"), *msg = unhex(argv[2], &mlen, "MESSAGE_HEX");
    if (!key || !msg) return 2;
    uint8_t tag[HA_SHA256_SIZE];
    ha_hmac_sha256(key, klen, msg, mlen, NULL, 0, NULL, 0, tag);
    for (int i = 0; i < HA_SHA256_SIZE; i++) printf("%02x", tag[i]);
    printf("\n");
    free(key);
    free(msg);
    return 0;
}
