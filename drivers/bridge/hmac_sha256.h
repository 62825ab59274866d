/* SHA-256 (FIPS 180-4) and HMAC-SHA256 (RFC 2104), pure C99, no library: the keyed link's tags
 * (docs/protocol.md, "Keyed link"). Checked against RFC 4231's test vectors by tests/test_link_hmac.py
 * through ha_hmac_tool.c.
 */
#ifndef HAPTICALIGN_HMAC_SHA256_H
#define HAPTICALIGN_HMAC_SHA256_H

#include <stddef.h>
#include <stdint.h>

#define HA_SHA256_SIZE 32
#define HA_SHA256_BLOCK 64

typedef struct {
    uint32_t h[8];
    uint64_t length;            /* bytes hashed so far */
    uint8_t block[HA_SHA256_BLOCK];
    size_t used;                /* bytes waiting in block */
} ha_sha256_t;

void ha_sha256_init(ha_sha256_t *c);
void ha_sha256_update(ha_sha256_t *c, const uint8_t *data, size_t len);
void ha_sha256_final(ha_sha256_t *c, uint8_t out[HA_SHA256_SIZE]);

/* HMAC-SHA256 of the concatenation of up to 3 message parts (NULL/0 for unused ones): the
 * link's messages are a label, nonces and a frame, hashed without copying them together. */
void ha_hmac_sha256(const uint8_t *key, size_t key_len, const uint8_t *m1, size_t n1, const uint8_t *m2, size_t n2,
                    const uint8_t *m3, size_t n3, uint8_t out[HA_SHA256_SIZE]);

/* 1 when the n bytes at a and b are equal; time independent of where they differ. */
int ha_equal_ct(const uint8_t *a, const uint8_t *b, size_t n);

#endif
