/* SHA-256 and HMAC-SHA256: see hmac_sha256.h. */
#include "hmac_sha256.h"

#include <string.h>

/* FIPS 180-4 section 4.2.2: the first 32 bits of the fractional parts of the cube roots of the
 * first 64 primes */
static const uint32_t K[64] = {
    0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4, 0xab1c5ed5,
    0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe, 0x9bdc06a7, 0xc19bf174,
    0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f, 0x4a7484aa, 0x5cb0a9dc, 0x76f988da,
    0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7, 0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967,
    0x27b70a85, 0x2e1b2138, 0x4d2c6dfc, 0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85,
    0xa2bfe8a1, 0xa81a664b, 0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070,
    0x19a4c116, 0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
    0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7, 0xc67178f2,
};

static uint32_t rotr(uint32_t x, int n) { return (x >> n) | (x << (32 - n)); }

static void compress(uint32_t h[8], const uint8_t *p)
{
    uint32_t w[64];
    for (int t = 0; t < 16; t++)
        w[t] = (uint32_t)p[4 * t] << 24 | (uint32_t)p[4 * t + 1] << 16 | (uint32_t)p[4 * t + 2] << 8 | p[4 * t + 3];
    for (int t = 16; t < 64; t++) {
        uint32_t s0 = rotr(w[t - 15], 7) ^ rotr(w[t - 15], 18) ^ (w[t - 15] >> 3);
        uint32_t s1 = rotr(w[t - 2], 17) ^ rotr(w[t - 2], 19) ^ (w[t - 2] >> 10);
        w[t] = w[t - 16] + s0 + w[t - 7] + s1;
    }
    uint32_t a = h[0], b = h[1], c = h[2], d = h[3], e = h[4], f = h[5], g = h[6], k = h[7];
    for (int t = 0; t < 64; t++) {
        uint32_t t1 = k + (rotr(e, 6) ^ rotr(e, 11) ^ rotr(e, 25)) + ((e & f) ^ (~e & g)) + K[t] + w[t];
        uint32_t t2 = (rotr(a, 2) ^ rotr(a, 13) ^ rotr(a, 22)) + ((a & b) ^ (a & c) ^ (b & c));
        k = g; g = f; f = e; e = d + t1; d = c; c = b; b = a; a = t1 + t2;
    }
    h[0] += a; h[1] += b; h[2] += c; h[3] += d; h[4] += e; h[5] += f; h[6] += g; h[7] += k;
}

void ha_sha256_init(ha_sha256_t *c)
{
    /* section 5.3.3: the fractional parts of the square roots of the first 8 primes */
    static const uint32_t H0[8] = {0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a,
                                   0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19};
    memcpy(c->h, H0, sizeof H0);
    c->length = 0;
    c->used = 0;
}

void ha_sha256_update(ha_sha256_t *c, const uint8_t *data, size_t len)
{
    c->length += len;
    while (len) {
        size_t take = HA_SHA256_BLOCK - c->used;
        if (take > len) take = len;
        memcpy(c->block + c->used, data, take);
        c->used += take;
        data += take;
        len -= take;
        if (c->used == HA_SHA256_BLOCK) {
            compress(c->h, c->block);
            c->used = 0;
        }
    }
}

void ha_sha256_final(ha_sha256_t *c, uint8_t out[HA_SHA256_SIZE])
{
    uint64_t bits = c->length * 8;
    uint8_t pad = 0x80, zero = 0, len_be[8];
    ha_sha256_update(c, &pad, 1);
    while (c->used != HA_SHA256_BLOCK - 8)
        ha_sha256_update(c, &zero, 1);
    for (int i = 0; i < 8; i++)
        len_be[i] = (uint8_t)(bits >> (56 - 8 * i));
    ha_sha256_update(c, len_be, 8);
    for (int i = 0; i < 8; i++) {
        out[4 * i] = (uint8_t)(c->h[i] >> 24);
        out[4 * i + 1] = (uint8_t)(c->h[i] >> 16);
        out[4 * i + 2] = (uint8_t)(c->h[i] >> 8);
        out[4 * i + 3] = (uint8_t)c->h[i];
    }
}

void ha_hmac_sha256(const uint8_t *key, size_t key_len, const uint8_t *m1, size_t n1, const uint8_t *m2, size_t n2,
                    const uint8_t *m3, size_t n3, uint8_t out[HA_SHA256_SIZE])
{
    uint8_t k0[HA_SHA256_BLOCK] = {0}, pad[HA_SHA256_BLOCK], inner[HA_SHA256_SIZE];
    ha_sha256_t c;
    if (key_len > HA_SHA256_BLOCK) {  /* RFC 2104: a key longer than a block is hashed first */
        ha_sha256_init(&c);
        ha_sha256_update(&c, key, key_len);
        ha_sha256_final(&c, k0);
    } else if (key_len) {
        memcpy(k0, key, key_len);
    }
    for (int i = 0; i < HA_SHA256_BLOCK; i++) pad[i] = k0[i] ^ 0x36;
    ha_sha256_init(&c);
    ha_sha256_update(&c, pad, sizeof pad);
    if (n1) ha_sha256_update(&c, m1, n1);
    if (n2) ha_sha256_update(&c, m2, n2);
    if (n3) ha_sha256_update(&c, m3, n3);
    ha_sha256_final(&c, inner);
    for (int i = 0; i < HA_SHA256_BLOCK; i++) pad[i] = k0[i] ^ 0x5c;
    ha_sha256_init(&c);
    ha_sha256_update(&c, pad, sizeof pad);
    ha_sha256_update(&c, inner, sizeof inner);
    ha_sha256_final(&c, out);
}

int ha_equal_ct(const uint8_t *a, const uint8_t *b, size_t n)
{
    uint8_t diff = 0;
    for (size_t i = 0; i < n; i++) diff |= (uint8_t)(a[i] ^ b[i]);
    return diff == 0;
}
