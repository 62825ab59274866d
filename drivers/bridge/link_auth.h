/* The keyed link (docs/protocol.md, "Keyed link"): the bridge's side of the handshake and the tag
 * on every frame. Pure C99 on top of hmac_sha256.c; the sockets are the caller's.
 *
 *   bridge -> daemon  HELLO   "HAL1" | nonce_b (16 random bytes)
 *   daemon -> bridge  ANSWER  "HAL1" | nonce_d (16) | HMAC(K, "hapticalign link v1 daemon" | nonce_b | nonce_d)[:16]
 *   bridge -> daemon  PROOF   HMAC(K, "hapticalign link v1 bridge" | nonce_b | nonce_d)[:16]
 *   session key       S = HMAC(K, "hapticalign link v1 session" | nonce_b | nonce_d) (32 bytes)
 *   then records      frame (A5 5A ... CRC) | counter u64 LE (0, 1, ...) | HMAC(S, frame | counter)[:16]
 *
 * K is the station's 32-byte bridge key, a file of 64 hex digits (`hapticalign keys` writes it).
 */
#ifndef HAPTICALIGN_LINK_AUTH_H
#define HAPTICALIGN_LINK_AUTH_H

#include <stddef.h>
#include <stdint.h>

#include "hmac_sha256.h"

#define HA_LINK_MAGIC "HAL1"
#define HA_LINK_KEY_SIZE 32
#define HA_LINK_NONCE_SIZE 16
#define HA_LINK_TAG_SIZE 16
#define HA_LINK_HELLO_SIZE (4 + HA_LINK_NONCE_SIZE)
#define HA_LINK_ANSWER_SIZE (4 + HA_LINK_NONCE_SIZE + HA_LINK_TAG_SIZE)
#define HA_LINK_PROOF_SIZE HA_LINK_TAG_SIZE
#define HA_LINK_RECORD_EXTRA (8 + HA_LINK_TAG_SIZE)

typedef struct {
    uint8_t session_key[HA_SHA256_SIZE];
    uint64_t counter;   /* the next record's counter */
} ha_link_t;

/* Read a key file (64 hex digits, surrounding whitespace allowed). 0 on success; -1 with a
 * message naming the file and the fault in err. */
int ha_link_load_key(const char *path, uint8_t key[HA_LINK_KEY_SIZE], char *err, size_t errlen);

/* HELLO for a fresh nonce_b. */
void ha_link_hello(const uint8_t nonce_b[HA_LINK_NONCE_SIZE], uint8_t out[HA_LINK_HELLO_SIZE]);

/* Check the daemon's ANSWER to our nonce_b. 1: it proves the key; link is keyed (counter 0) and
 * proof holds the bridge's PROOF to send. 0: wrong magic or a proof made with another key. */
int ha_link_accept(const uint8_t key[HA_LINK_KEY_SIZE], const uint8_t nonce_b[HA_LINK_NONCE_SIZE],
                   const uint8_t answer[HA_LINK_ANSWER_SIZE], ha_link_t *link, uint8_t proof[HA_LINK_PROOF_SIZE]);

/* One record: the frame, the link counter and the tag, into out (cap >= len + HA_LINK_RECORD_EXTRA).
 * Returns the record's length (0 if cap is too small); advances the counter. */
size_t ha_link_seal(ha_link_t *link, const uint8_t *frame, size_t len, uint8_t *out, size_t cap);

#endif
