/* The keyed link: see link_auth.h. */
#include "link_auth.h"

#include <ctype.h>
#include <errno.h>
#include <stdio.h>
#include <string.h>

static const char LABEL_DAEMON[] = "hapticalign link v1 daemon";
static const char LABEL_BRIDGE[] = "hapticalign link v1 bridge";
static const char LABEL_SESSION[] = "hapticalign link v1 session";

static int hexval(int c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

int ha_link_load_key(const char *path, uint8_t key[HA_LINK_KEY_SIZE], char *err, size_t errlen)
{
    FILE *f = fopen(path, "rb");
    if (!f) {
        snprintf(err, errlen, "cannot read the key file %s: %s", path, strerror(errno));
        return -1;
    }
    char text[256];
    size_t n = fread(text, 1, sizeof text - 1, f);
    fclose(f);
    text[n] = 0;
    char *p = text, *end = text + n;
    while (p < end && isspace((unsigned char)*p)) p++;
    while (end > p && isspace((unsigned char)end[-1])) end--;
    if (end - p != 2 * HA_LINK_KEY_SIZE) {
        snprintf(err, errlen, "the key file %s must hold %d hex digits (a 32-byte key), it holds %d characters",
                 path, 2 * HA_LINK_KEY_SIZE, (int)(end - p));
        return -1;
    }
    for (int i = 0; i < HA_LINK_KEY_SIZE; i++) {
        int hi = hexval(p[2 * i]), lo = hexval(p[2 * i + 1]);
        if (hi < 0 || lo < 0) {
            snprintf(err, errlen, "the key file %s is not hex at character %d", path, 2 * i + (hi < 0 ? 1 : 2));
            return -1;
        }
        key[i] = (uint8_t)(hi << 4 | lo);
    }
    return 0;
}

void ha_link_hello(const uint8_t nonce_b[HA_LINK_NONCE_SIZE], uint8_t out[HA_LINK_HELLO_SIZE])
{
    memcpy(out, HA_LINK_MAGIC, 4);
    memcpy(out + 4, nonce_b, HA_LINK_NONCE_SIZE);
}

/* HMAC(key, label | nonce_b | nonce_d) */
static void mac_nonces(const uint8_t *key, const char *label, const uint8_t *nonce_b, const uint8_t *nonce_d,
                       uint8_t out[HA_SHA256_SIZE])
{
    ha_hmac_sha256(key, HA_LINK_KEY_SIZE, (const uint8_t *)label, strlen(label), nonce_b, HA_LINK_NONCE_SIZE,
                   nonce_d, HA_LINK_NONCE_SIZE, out);
}

int ha_link_accept(const uint8_t key[HA_LINK_KEY_SIZE], const uint8_t nonce_b[HA_LINK_NONCE_SIZE],
                   const uint8_t answer[HA_LINK_ANSWER_SIZE], ha_link_t *link, uint8_t proof[HA_LINK_PROOF_SIZE])
{
    if (memcmp(answer, HA_LINK_MAGIC, 4) != 0)
        return 0;
    const uint8_t *nonce_d = answer + 4, *their_proof = answer + 4 + HA_LINK_NONCE_SIZE;
    uint8_t mac[HA_SHA256_SIZE];
    mac_nonces(key, LABEL_DAEMON, nonce_b, nonce_d, mac);
    if (!ha_equal_ct(mac, their_proof, HA_LINK_TAG_SIZE))
        return 0;
    mac_nonces(key, LABEL_BRIDGE, nonce_b, nonce_d, mac);
    memcpy(proof, mac, HA_LINK_PROOF_SIZE);
    mac_nonces(key, LABEL_SESSION, nonce_b, nonce_d, link->session_key);
    link->counter = 0;
    return 1;
}

size_t ha_link_seal(ha_link_t *link, const uint8_t *frame, size_t len, uint8_t *out, size_t cap)
{
    if (cap < len + HA_LINK_RECORD_EXTRA)
        return 0;
    memcpy(out, frame, len);
    for (int i = 0; i < 8; i++)
        out[len + i] = (uint8_t)(link->counter >> (8 * i));
    uint8_t mac[HA_SHA256_SIZE];
    ha_hmac_sha256(link->session_key, sizeof link->session_key, out, len + 8, NULL, 0, NULL, 0, mac);
    memcpy(out + len + 8, mac, HA_LINK_TAG_SIZE);
    link->counter++;
    return len + HA_LINK_RECORD_EXTRA;
}
