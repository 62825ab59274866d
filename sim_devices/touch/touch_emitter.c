/* The simulated Touch's clock: one frame a tick onto a pty, as the device's firmware sends them.
 *
 * Python samples and encodes the frames ahead (sim_devices/touch/source.py) and pushes them into
 * this ring, tick by tick; ha_emit_run, called through ctypes (which releases the GIL), keeps the
 * device's time on that thread with no Python on the path: it sleeps to each tick on the host's
 * CLOCK_MONOTONIC grid t0_ns + k * period_ns and writes that tick's bytes.
 *
 * Time as a device keeps it: a tick that cannot go out within its period (this thread came late,
 * or its frame was not made in time) is skipped and counted, never sent late in a burst. A click
 * that fell in skipped ticks is latched into the next ticks sent for as long as it was down (the
 * firmware saw it): the buttons byte is set and the frame's CRC-32 made again. Bytes the pty does
 * not take wait, up to backlog_bytes, the oldest whole frames dropped beyond that, as a USB serial
 * path buffers more than a pty's 4 KB.
 *
 * One mutex guards the ring's indices, the fd, the counters and the logs; the writer holds it
 * only to copy a slot, to write, and to count, never while it sleeps.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <pthread.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#define SLOT_BYTES 256
#define N_BUTTON_BITS 2
#define LOG_CAP 65536

typedef struct {
    uint16_t len;        /* bytes of this tick (0: a fault took the tick out) */
    int16_t frame_off;   /* where the frame starts in data (after injected garbage); -1: none */
    uint8_t buttons;     /* the frame's buttons byte as sampled */
    uint8_t patchable;   /* the frame is whole and honest: latched clicks may be set into it */
    int64_t sequence;    /* the frame's sequence number, -1 for none */
    uint8_t data[SLOT_BYTES];
} slot_t;

typedef struct {
    pthread_mutex_t mu;
    /* set once by ha_new */
    int64_t t0_ns, period_ns;
    int64_t n_slots;
    int buttons_at, crc_from, crc_at;   /* offsets in a frame: buttons byte, CRC range [from, at) */
    int64_t backlog_bytes;
    slot_t *slots;
    /* ring: ticks [emitted, produced) are made; the writer owns tick `emitted` next */
    int64_t emitted, produced;
    int64_t end_tick;                   /* the last tick + 1 (INT64_MAX: no end) */
    int stop;
    int fd;                             /* pty master, non-blocking; -1 while unplugged */
    /* latched clicks: ticks each button bit is still to be reported down */
    int64_t latched[N_BUTTON_BITS];
    /* bytes the pty did not take yet, and the lengths and sequences of the frames in them */
    uint8_t *pending;
    int64_t pending_len, pending_off;   /* bytes held; of the first frame, bytes already written */
    int64_t *pend_frames;               /* [i] = length of the i-th frame held */
    int64_t *pend_seqs;
    int64_t pend_head, pend_count, pend_cap;
    /* counters */
    int64_t frames_written, frames_dropped, bytes_written, ticks_skipped, write_blocked, max_late_ns;
    /* logs, drained by Python: (monotonic ns the write began, sequence) and (first sequence, ticks) */
    int write_log_on, skip_log_on;
    int64_t *write_log, write_log_n;
    int64_t *skip_log, skip_log_n;
    int64_t first_sequence;
} ring_t;

static uint32_t crc_table[256];

static void crc_init(void) {
    for (uint32_t i = 0; i < 256; i++) {
        uint32_t c = i;
        for (int k = 0; k < 8; k++) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
        crc_table[i] = c;
    }
}

/* zlib's crc32 (IEEE 802.3), as drivers/protocol.py computes it */
static uint32_t crc32_ieee(const uint8_t *p, int64_t n) {
    uint32_t c = 0xFFFFFFFFu;
    for (int64_t i = 0; i < n; i++) c = crc_table[(c ^ p[i]) & 0xFF] ^ (c >> 8);
    return c ^ 0xFFFFFFFFu;
}

static int64_t now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static void sleep_until(int64_t t) {
    struct timespec ts = {.tv_sec = t / 1000000000LL, .tv_nsec = t % 1000000000LL};
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR) {
    }
}

ring_t *ha_new(int64_t t0_ns, int64_t period_ns, int64_t n_slots, int buttons_at, int crc_from, int crc_at,
               int64_t backlog_bytes, int64_t first_sequence) {
    static pthread_once_t once = PTHREAD_ONCE_INIT;
    pthread_once(&once, crc_init);
    ring_t *r = calloc(1, sizeof(ring_t));
    if (!r) return NULL;
    pthread_mutex_init(&r->mu, NULL);
    r->t0_ns = t0_ns;
    r->period_ns = period_ns;
    r->n_slots = n_slots;
    r->buttons_at = buttons_at;
    r->crc_from = crc_from;
    r->crc_at = crc_at;
    r->backlog_bytes = backlog_bytes;
    r->first_sequence = first_sequence;
    r->end_tick = INT64_MAX;
    r->fd = -1;
    r->slots = calloc((size_t)n_slots, sizeof(slot_t));
    r->pending = malloc((size_t)backlog_bytes + SLOT_BYTES);
    r->pend_cap = backlog_bytes / 8 + 2;
    r->pend_frames = calloc((size_t)r->pend_cap, sizeof(int64_t));
    r->pend_seqs = calloc((size_t)r->pend_cap, sizeof(int64_t));
    r->write_log = calloc(2 * LOG_CAP, sizeof(int64_t));
    r->skip_log = calloc(2 * LOG_CAP, sizeof(int64_t));
    if (!r->slots || !r->pending || !r->pend_frames || !r->pend_seqs || !r->write_log || !r->skip_log) return NULL;
    return r;
}

void ha_free(ring_t *r) {
    if (!r) return;
    free(r->slots);
    free(r->pending);
    free(r->pend_frames);
    free(r->pend_seqs);
    free(r->write_log);
    free(r->skip_log);
    pthread_mutex_destroy(&r->mu);
    free(r);
}

void ha_set_logs(ring_t *r, int write_log_on, int skip_log_on) {
    pthread_mutex_lock(&r->mu);
    r->write_log_on = write_log_on;
    r->skip_log_on = skip_log_on;
    pthread_mutex_unlock(&r->mu);
}

/* The ticks the writer owns from now on: [emitted, produced). */
void ha_cursor(ring_t *r, int64_t *emitted, int64_t *produced) {
    pthread_mutex_lock(&r->mu);
    *emitted = r->emitted;
    *produced = r->produced;
    pthread_mutex_unlock(&r->mu);
}

/* Tick `tick`'s bytes: accepted only as the next tick made, within the ring's room. Returns 1 if taken. */
int ha_push(ring_t *r, int64_t tick, const uint8_t *data, int len, int frame_off, int buttons, int patchable,
            int64_t sequence) {
    int ok = 0;
    if (len < 0 || len > SLOT_BYTES) return 0;
    pthread_mutex_lock(&r->mu);
    if (tick == r->produced && tick >= r->emitted && tick < r->emitted + r->n_slots) {
        slot_t *s = &r->slots[tick % r->n_slots];
        s->len = (uint16_t)len;
        s->frame_off = (int16_t)frame_off;
        s->buttons = (uint8_t)buttons;
        s->patchable = (uint8_t)patchable;
        s->sequence = sequence;
        if (len) memcpy(s->data, data, (size_t)len);
        r->produced = tick + 1;
        ok = 1;
    }
    pthread_mutex_unlock(&r->mu);
    return ok;
}

/* n ticks from `tick` of one frame size each, all whole, their sequences first_seq + i: the common
 * case in one call. Returns how many were taken (stops at the ring's room). */
int64_t ha_push_block(ring_t *r, int64_t tick, int64_t n, const uint8_t *data, int frame_len,
                      const uint8_t *buttons, int64_t first_seq) {
    int64_t i = 0;
    if (frame_len <= 0 || frame_len > SLOT_BYTES) return 0;
    pthread_mutex_lock(&r->mu);
    if (tick == r->produced && tick >= r->emitted) {
        for (; i < n && tick + i < r->emitted + r->n_slots; i++) {
            slot_t *s = &r->slots[(tick + i) % r->n_slots];
            s->len = (uint16_t)frame_len;
            s->frame_off = 0;
            s->buttons = buttons[i];
            s->patchable = 1;
            s->sequence = (first_seq + i) & 0xFFFFFFFFLL;
            memcpy(s->data, data + i * frame_len, (size_t)frame_len);
        }
        r->produced = tick + i;
    }
    pthread_mutex_unlock(&r->mu);
    return i;
}

/* Forget the ticks made from `tick` on (their sampling is stale): made again by Python. The tick
 * the writer has already copied still goes. Returns the first tick Python is to make. */
int64_t ha_truncate(ring_t *r, int64_t tick) {
    pthread_mutex_lock(&r->mu);
    if (tick < r->emitted) tick = r->emitted;
    if (tick < r->produced) r->produced = tick;
    int64_t from = r->produced;
    pthread_mutex_unlock(&r->mu);
    return from;
}

/* The writer is past the ticks Python made (it came back after a stop): carry on making from
 * `tick`, skipping what lies between, with the clicks seen there latched. */
int64_t ha_resume_at(ring_t *r, int64_t tick, int64_t latch_bit0, int64_t latch_bit1) {
    pthread_mutex_lock(&r->mu);
    if (r->produced < r->emitted) r->produced = r->emitted;
    if (tick > r->produced) {
        if (latch_bit0 > r->latched[0]) r->latched[0] = latch_bit0;
        if (latch_bit1 > r->latched[1]) r->latched[1] = latch_bit1;
        r->produced = tick;
    }
    int64_t from = r->produced;
    pthread_mutex_unlock(&r->mu);
    return from;
}

void ha_set_end(ring_t *r, int64_t end_tick) {
    pthread_mutex_lock(&r->mu);
    r->end_tick = end_tick;
    pthread_mutex_unlock(&r->mu);
}

void ha_stop(ring_t *r) {
    pthread_mutex_lock(&r->mu);
    r->stop = 1;
    pthread_mutex_unlock(&r->mu);
}

static void drop_pending(ring_t *r) {
    r->frames_dropped += r->pend_count;
    r->pending_len = r->pending_off = 0;
    r->pend_head = r->pend_count = 0;
}

/* The port: -1 unplugs it (held bytes are lost with it). Returns the fd it replaced. */
int ha_set_fd(ring_t *r, int fd) {
    pthread_mutex_lock(&r->mu);
    int old = r->fd;
    r->fd = fd;
    if (fd < 0) drop_pending(r);
    pthread_mutex_unlock(&r->mu);
    return old;
}

/* counters: frames_written, frames_dropped, bytes_written, ticks_skipped, write_blocked, max_late_ns,
 * emitted, produced, pending frames, ended (the end tick has gone out and nothing is held) */
void ha_stats(ring_t *r, int64_t *out) {
    pthread_mutex_lock(&r->mu);
    out[0] = r->frames_written;
    out[1] = r->frames_dropped;
    out[2] = r->bytes_written;
    out[3] = r->ticks_skipped;
    out[4] = r->write_blocked;
    out[5] = r->max_late_ns;
    out[6] = r->emitted;
    out[7] = r->produced;
    out[8] = r->pend_count;
    out[9] = r->emitted >= r->end_tick && r->pending_len == 0;
    pthread_mutex_unlock(&r->mu);
}

/* Copy up to `cap` entries (pairs) of a log into out and clear it; returns the count. */
static int64_t drain(int64_t *log, int64_t *n, int64_t *out, int64_t cap) {
    int64_t k = *n < cap ? *n : cap;
    memcpy(out, log, (size_t)(2 * k) * sizeof(int64_t));
    memmove(log, log + 2 * k, (size_t)(2 * (*n - k)) * sizeof(int64_t));
    *n -= k;
    return k;
}

int64_t ha_drain_write_log(ring_t *r, int64_t *out, int64_t cap) {
    pthread_mutex_lock(&r->mu);
    int64_t k = drain(r->write_log, &r->write_log_n, out, cap);
    pthread_mutex_unlock(&r->mu);
    return k;
}

int64_t ha_drain_skip_log(ring_t *r, int64_t *out, int64_t cap) {
    pthread_mutex_lock(&r->mu);
    int64_t k = drain(r->skip_log, &r->skip_log_n, out, cap);
    pthread_mutex_unlock(&r->mu);
    return k;
}

static void log_pair(int64_t *log, int64_t *n, int64_t a, int64_t b) {
    if (*n >= LOG_CAP) return;   /* Python drains far more often than this fills */
    log[2 * *n] = a;
    log[2 * *n + 1] = b;
    (*n)++;
}

/* Skip ticks [emitted, emitted + count): past their deadline. Their clicks are latched. */
static void skip_ticks(ring_t *r, int64_t count) {
    if (r->emitted + count > r->end_tick) count = r->end_tick - r->emitted;
    if (count <= 0) return;
    int64_t down[N_BUTTON_BITS] = {0, 0};
    for (int64_t k = r->emitted; k < r->emitted + count && k < r->produced; k++) {
        const slot_t *s = &r->slots[k % r->n_slots];
        for (int b = 0; b < N_BUTTON_BITS; b++)
            if (s->buttons & (1 << b)) down[b]++;
    }
    for (int b = 0; b < N_BUTTON_BITS; b++)
        if (down[b] > r->latched[b]) r->latched[b] = down[b];
    r->ticks_skipped += count;
    if (r->skip_log_on) log_pair(r->skip_log, &r->skip_log_n, (r->first_sequence + r->emitted) & 0xFFFFFFFFLL, count);
    r->emitted += count;
}

/* The latched clicks into a frame about to go: bits set (and the CRC made again) where they add one. */
static void apply_latched(ring_t *r, slot_t *s) {
    int extra = 0;
    for (int b = 0; b < N_BUTTON_BITS; b++) {
        if (r->latched[b] > 0) {
            extra |= 1 << b;
            r->latched[b]--;
        }
    }
    if (!(extra & ~s->buttons) || !s->patchable || s->frame_off < 0) return;
    uint8_t *f = s->data + s->frame_off;
    f[r->buttons_at] = (uint8_t)(s->buttons | extra);
    uint32_t c = crc32_ieee(f + r->crc_from, r->crc_at - r->crc_from);
    memcpy(f + r->crc_at, &c, 4);   /* little-endian, as the protocol's */
}

/* Write what is held; returns 1 when nothing is left held. Under the mutex. */
static int flush(ring_t *r, int64_t began_ns) {
    if (r->pending_len == 0) return 1;
    ssize_t n = write(r->fd, r->pending, (size_t)r->pending_len);
    if (n < 0) {
        if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) {
            r->write_blocked++;
        } else {
            drop_pending(r);   /* the port is going away: its bytes with it */
        }
        return 0;
    }
    r->bytes_written += n;
    memmove(r->pending, r->pending + n, (size_t)(r->pending_len - n));
    r->pending_len -= n;
    int64_t left = n + r->pending_off;
    while (r->pend_count && r->pend_frames[r->pend_head] <= left) {
        left -= r->pend_frames[r->pend_head];
        int64_t seq = r->pend_seqs[r->pend_head];
        if (r->write_log_on && seq >= 0) log_pair(r->write_log, &r->write_log_n, began_ns, seq);
        r->frames_written++;
        r->pend_head = (r->pend_head + 1) % r->pend_cap;
        r->pend_count--;
    }
    r->pending_off = left;
    return r->pending_len == 0;
}

/* Queue one tick's bytes behind what is held, dropping the oldest whole frames beyond the backlog. */
static void hold(ring_t *r, const uint8_t *data, int64_t len, int64_t seq) {
    while (r->pend_count && (r->pending_len + len > r->backlog_bytes || r->pend_count >= r->pend_cap)) {
        /* never a frame already partly written: that would cut it in two */
        int64_t i = r->pending_off ? 1 : 0;
        if (i >= r->pend_count) break;
        int64_t at = r->pending_off ? -r->pending_off : 0;   /* byte offset of frame i in pending */
        for (int64_t j = 0; j < i; j++) at += r->pend_frames[(r->pend_head + j) % r->pend_cap];
        int64_t flen = r->pend_frames[(r->pend_head + i) % r->pend_cap];
        memmove(r->pending + at, r->pending + at + flen, (size_t)(r->pending_len - at - flen));
        r->pending_len -= flen;
        for (int64_t j = i; j + 1 < r->pend_count; j++) {
            r->pend_frames[(r->pend_head + j) % r->pend_cap] = r->pend_frames[(r->pend_head + j + 1) % r->pend_cap];
            r->pend_seqs[(r->pend_head + j) % r->pend_cap] = r->pend_seqs[(r->pend_head + j + 1) % r->pend_cap];
        }
        r->pend_count--;
        r->frames_dropped++;
    }
    if (r->pending_len + len > r->backlog_bytes + SLOT_BYTES) {
        r->frames_dropped++;
        return;
    }
    memcpy(r->pending + r->pending_len, data, (size_t)len);
    r->pending_len += len;
    int64_t tail = (r->pend_head + r->pend_count) % r->pend_cap;
    r->pend_frames[tail] = len;
    r->pend_seqs[tail] = seq;
    r->pend_count++;
}

/* The device's clock: runs on the calling thread until ha_stop or the end tick has gone out. */
void ha_emit_run(ring_t *r) {
    slot_t cur;
    for (;;) {
        pthread_mutex_lock(&r->mu);
        if (r->stop) {
            if (r->fd >= 0) drop_pending(r);   /* what a reader never took */
            pthread_mutex_unlock(&r->mu);
            return;
        }
        if (r->emitted >= r->end_tick) {
            /* the last tick has gone: what is held still goes, as a reader takes it */
            int64_t t = now_ns();
            if (r->fd < 0 || flush(r, t)) {
                pthread_mutex_unlock(&r->mu);
                return;
            }
            pthread_mutex_unlock(&r->mu);
            sleep_until(t + r->period_ns);
            continue;
        }
        int64_t due = r->t0_ns + r->emitted * r->period_ns;
        pthread_mutex_unlock(&r->mu);

        sleep_until(due);

        pthread_mutex_lock(&r->mu);
        int64_t now = now_ns();
        int64_t late = now - due;
        if (late > r->max_late_ns) r->max_late_ns = late;
        /* the newest tick due by now: the ticks before it are past their period */
        int64_t newest = (now - r->t0_ns) / r->period_ns;
        if (newest > r->emitted) skip_ticks(r, newest - r->emitted);
        if (r->emitted >= r->end_tick) {
            pthread_mutex_unlock(&r->mu);
            continue;
        }
        if (r->emitted >= r->produced) {
            /* its frame was not made in time: the tick goes unsent, as a late one does */
            skip_ticks(r, 1);
            pthread_mutex_unlock(&r->mu);
            continue;
        }
        memcpy(&cur, &r->slots[r->emitted % r->n_slots], sizeof(slot_t));
        r->emitted++;
        if (r->latched[0] || r->latched[1]) apply_latched(r, &cur);
        if (r->fd < 0) {
            if (cur.len) r->frames_dropped++;
        } else if (cur.len) {
            int64_t began = now_ns();
            if (r->pending_len == 0) {
                ssize_t n = write(r->fd, cur.data, cur.len);
                if (n == cur.len) {
                    r->bytes_written += n;
                    r->frames_written++;
                    if (r->write_log_on && cur.sequence >= 0) log_pair(r->write_log, &r->write_log_n, began, cur.sequence);
                } else if (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) {
                    r->frames_dropped++;   /* the port is going away */
                } else {
                    /* taken in part or not at all: the rest waits */
                    int64_t taken = n > 0 ? n : 0;
                    r->bytes_written += taken;
                    hold(r, cur.data, cur.len, cur.sequence);
                    r->pending_off = taken;
                    memmove(r->pending, r->pending + taken, (size_t)(r->pending_len - taken));
                    r->pending_len -= taken;
                    if (!taken) r->write_blocked++;
                }
            } else {
                hold(r, cur.data, cur.len, cur.sequence);
                flush(r, began);
            }
        } else if (r->pending_len) {
            flush(r, now);
        }
        pthread_mutex_unlock(&r->mu);
    }
}
