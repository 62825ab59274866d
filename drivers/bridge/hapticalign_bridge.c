/* hapticalign_bridge: reads a 3D Systems Touch through OpenHaptics HDAPI and writes hapticalign
 * stylus frames (docs/protocol.md) at the servo rate to a serial port, a pty or stdout.
 *
 *   hapticalign_bridge [--device NAME] [--out PATH|-] [--baud N] [--no-angles]
 *     --device  OpenHaptics device name (default: HD_DEFAULT_DEVICE, as set in Touch Setup)
 *     --out     a serial port (/dev/ttyUSB0), a pty slave, a FIFO or '-' for stdout (default '-')
 *
 * Example (the daemon on the same machine through a pty pair made by socat):
 *   socat -d -d pty,raw,echo=0,link=/tmp/touch-in pty,raw,echo=0,link=/tmp/touch-out &
 *   ./build/hapticalign_bridge --out /tmp/touch-in   # then: hapticalign device monitor /tmp/touch-out
 *
 * The servo callback (1 kHz, hdScheduleAsynchronous) only samples and encodes into a lock-free
 * single-producer ring; the main thread writes, so a slow port never stalls the servo loop (frames
 * that do not fit are dropped and show up as sequence gaps on the daemon side).
 * Build: make bridge (needs the OpenHaptics SDK). Not compiled in CI: no SDK there. POSIX only.
 */
#include <HD/hd.h>

#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "frame_encoder.h"

#define RING_FRAMES 1024  /* about one second at 1 kHz */

typedef struct {
    uint8_t bytes[HA_MAX_FRAME];
    size_t len;
} slot_t;

static slot_t ring[RING_FRAMES];
static atomic_uint_fast32_t ring_head;  /* written by the servo thread */
static atomic_uint_fast32_t ring_tail;  /* written by the main thread */
static atomic_uint_fast32_t dropped;
static uint32_t sequence;
static int send_angles = 1;
static volatile sig_atomic_t stop_requested;

static int64_t monotonic_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static HDCallbackCode HDCALLBACK servo_callback(void *unused)
{
    (void)unused;
    HDdouble transform[16], joints[3], gimbal[3];
    HDint buttons = 0, inkwell = 0;
    ha_frame_t f;
    memset(&f, 0, sizeof f);
    int64_t t_ns = monotonic_ns();

    hdBeginFrame(hdGetCurrentDevice());
    hdGetDoublev(HD_CURRENT_TRANSFORM, transform);
    hdGetIntegerv(HD_CURRENT_BUTTONS, &buttons);
    hdGetDoublev(HD_CURRENT_JOINT_ANGLES, joints);
    hdGetDoublev(HD_CURRENT_GIMBAL_ANGLES, gimbal);
    hdGetIntegerv(HD_CURRENT_INKWELL_SWITCH, &inkwell);
    hdEndFrame(hdGetCurrentDevice());
    HDErrorInfo err = hdGetError();

    f.sequence = sequence++;
    f.device_time_ns = t_ns;
    ha_frame_set_transform(&f, transform);
    f.buttons = (uint8_t)(((buttons & HD_DEVICE_BUTTON_1) ? HA_BUTTON_1 : 0) |
                          ((buttons & HD_DEVICE_BUTTON_2) ? HA_BUTTON_2 : 0));
    /* The inkwell switch's polarity is not documented for the Touch [unverified]: check on hardware. */
    f.status = (uint8_t)((inkwell ? HA_STATUS_INKWELL : 0) |
                         (hdCheckCalibration() == HD_CALIBRATION_OK ? HA_STATUS_CALIBRATED : 0) |
                         (HD_DEVICE_ERROR(err) ? HA_STATUS_FAULT : 0));
    if (send_angles) {
        f.has_joints = f.has_gimbal = 1;
        for (int i = 0; i < 3; i++) {
            f.joints_rad[i] = (float)joints[i];
            f.gimbal_rad[i] = (float)gimbal[i];
        }
    }

    uint32_t head = (uint32_t)atomic_load_explicit(&ring_head, memory_order_relaxed);
    uint32_t tail = (uint32_t)atomic_load_explicit(&ring_tail, memory_order_acquire);
    if (head - tail >= RING_FRAMES) {
        atomic_fetch_add(&dropped, 1);
    } else {
        slot_t *s = &ring[head % RING_FRAMES];
        s->len = ha_encode_frame(&f, s->bytes, sizeof s->bytes);
        atomic_store_explicit(&ring_head, head + 1, memory_order_release);
    }
    return HD_CALLBACK_CONTINUE;
}

static speed_t baud_constant(long baud)
{
    switch (baud) {
    case 115200: return B115200;
    case 230400: return B230400;
#ifdef B921600
    case 921600: return B921600;
#endif
#ifdef B1000000
    case 1000000: return B1000000;
#endif
#ifdef B2000000
    case 2000000: return B2000000;
#endif
    default: return 0;
    }
}

static int open_output(const char *path, long baud)
{
    if (!strcmp(path, "-"))
        return STDOUT_FILENO;
    int fd = open(path, O_WRONLY | O_NOCTTY);
    if (fd < 0) {
        fprintf(stderr, "hapticalign_bridge: cannot open %s: %s%s\n", path, strerror(errno),
                errno == EACCES ? " (add yourself to the dialout group)" : "");
        return -1;
    }
    if (isatty(fd)) {
        struct termios tio;
        if (tcgetattr(fd, &tio) == 0) {
            cfmakeraw(&tio);  /* binary frames: no CR/LF translation, no echo */
            speed_t sp = baud_constant(baud);
            if (sp) { cfsetispeed(&tio, sp); cfsetospeed(&tio, sp); }
            tcsetattr(fd, TCSANOW, &tio);
        }
    }
    return fd;
}

static void on_signal(int sig) { (void)sig; stop_requested = 1; }

int main(int argc, char **argv)
{
    const char *device = HD_DEFAULT_DEVICE, *out = "-";
    long baud = 1000000;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--device") && i + 1 < argc) device = argv[++i];
        else if (!strcmp(argv[i], "--out") && i + 1 < argc) out = argv[++i];
        else if (!strcmp(argv[i], "--baud") && i + 1 < argc) baud = strtol(argv[++i], NULL, 10);
        else if (!strcmp(argv[i], "--no-angles")) send_angles = 0;
        else { fprintf(stderr, "usage: %s [--device NAME] [--out PATH|-] [--baud N] [--no-angles]\n", argv[0]); return 2; }
    }
    int fd = open_output(out, baud);
    if (fd < 0)
        return 1;

    HHD hhd = hdInitDevice(device);
    HDErrorInfo err = hdGetError();
    if (HD_DEVICE_ERROR(err)) {
        fprintf(stderr, "hapticalign_bridge: hdInitDevice(%s) failed: error 0x%04x (is Touch Setup / the "
                        "OpenHaptics driver installed and the device paired?)\n",
                device ? device : "default", (unsigned)err.errorCode);
        return 1;
    }
    hdSetSchedulerRate(1000);
    HDSchedulerHandle handle = hdScheduleAsynchronous(servo_callback, NULL, HD_DEFAULT_SCHEDULER_PRIORITY);
    hdStartScheduler();
    err = hdGetError();
    if (HD_DEVICE_ERROR(err)) {
        fprintf(stderr, "hapticalign_bridge: hdStartScheduler failed: error 0x%04x\n", (unsigned)err.errorCode);
        hdDisableDevice(hhd);
        return 1;
    }
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    signal(SIGPIPE, SIG_IGN);

    int rc = 0;
    while (!stop_requested) {
        uint32_t tail = (uint32_t)atomic_load_explicit(&ring_tail, memory_order_relaxed);
        uint32_t head = (uint32_t)atomic_load_explicit(&ring_head, memory_order_acquire);
        if (tail == head) {
            struct timespec ts = {0, 200000};  /* 0.2 ms: well under one servo tick */
            nanosleep(&ts, NULL);
            continue;
        }
        slot_t *s = &ring[tail % RING_FRAMES];
        size_t off = 0;
        while (off < s->len) {
            ssize_t n = write(fd, s->bytes + off, s->len - off);
            if (n < 0) {
                if (errno == EINTR) continue;
                fprintf(stderr, "hapticalign_bridge: write failed: %s\n", strerror(errno));
                rc = 1;
                stop_requested = 1;
                break;
            }
            off += (size_t)n;
        }
        atomic_store_explicit(&ring_tail, tail + 1, memory_order_release);
    }
    hdStopScheduler();
    hdUnschedule(handle);
    hdDisableDevice(hhd);
    fprintf(stderr, "hapticalign_bridge: %u frames sent, %u dropped (ring full)\n",
            (unsigned)sequence, (unsigned)atomic_load(&dropped));
    return rc;
}
