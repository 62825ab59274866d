/* hapticalign_bridge: reads a 3D Systems Touch through OpenHaptics HDAPI and writes hapticalign
 * stylus frames (docs/protocol.md) at the servo rate to a serial port, a pty, stdout, a Unix
 * socket or TCP. One source for Linux and Windows.
 *
 *   hapticalign_bridge [--device NAME] [--out PATH|- | --listen SOCKET | --tcp HOST:PORT [--key FILE]]
 *                      [--baud N] [--no-angles] [--write-log FILE]
 *     --device  OpenHaptics device name (default: HD_DEFAULT_DEVICE, as set in Touch Setup)
 *     --out     a serial port (/dev/ttyUSB0), a pty slave, a FIFO or '-' for stdout (default '-');
 *               on Windows '-' or a file
 *     --listen  (POSIX) serve frames on a Unix stream socket it binds (mode 0660): one reader at a
 *               time, the next one is accepted when it goes (the daemon: unix://SOCKET)
 *     --tcp     serve frames on TCP, one reader at a time as --listen does. Without --key only on
 *               a loopback address (the daemon: socket://HOST:PORT); with --key FILE (the station's
 *               bridge key, 64 hex digits) the link is keyed: a handshake, then a tag on every
 *               frame (docs/protocol.md "Keyed link"; the daemon: keyed://HOST:PORT?key=FILE)
 *     --write-log  after each frame written, append (monotonic ns after the write, sequence, 1) as
 *               three little-endian int64 to FILE: the write -> state latency of `hapticalign bench
 *               drivers` (the simulated Touch's --write-log, in the same layout)
 *   Started by systemd through hapticalign-bridge@.socket (LISTEN_FDS=1), it serves the socket
 *   systemd passes instead; --out, --listen and --tcp are then refused.
 *
 * The supported station (docs/service.md): hapticalign-bridge@<station>.socket owns
 * /run/hapticalign/<station>/touch.sock (group hapticalign, 0660), this program runs as
 * hapticalign-bridge@<station>.service with the Touch, and the daemon reads
 * unix:///run/hapticalign/<station>/touch.sock. A Touch on a Windows PC: --tcp with --key
 * (docs/service.md, "Touch on a Windows PC"). Tests build it against drivers/bridge/hdstub, on
 * Linux and, cross-built with MinGW-w64, under Wine.
 *
 * Exit status: 0 on SIGTERM/SIGINT (Windows: Ctrl-C, Ctrl-Break, console close, shutdown), 1 for
 * a bad output or key or a failed hdInitDevice/scheduler start, 2 usage, 3 when OpenHaptics
 * reports a device error while running (HD_DEVICE_FAULT, HD_COMM_ERROR, HD_COMM_CONFIG_ERROR,
 * HD_TIMER_ERROR: unplugged or failing): systemd (or the Windows service's recovery) restarts it.
 *
 * The servo callback (1 kHz, hdScheduleAsynchronous) only samples and encodes into a lock-free
 * single-producer ring; the main thread writes (and, keyed, tags), so a slow port never stalls the
 * servo loop (frames that do not fit are dropped and show up as sequence gaps on the daemon side).
 * Build: make bridge (needs the OpenHaptics SDK), make win-bridge (MinGW-w64 against the SDK's
 * Windows library). In the tests: make stub-bridge and make win-stub-bridge, against the stub of
 * the HD API in drivers/bridge/hdstub (no SDK there).
 */
#if !defined(_WIN32) && !defined(_DEFAULT_SOURCE)
#define _DEFAULT_SOURCE  /* cfmakeraw, getaddrinfo, MSG_NOSIGNAL */
#endif
#include <HD/hd.h>

#include <errno.h>
#include <fcntl.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef _WIN32
#include <io.h>
#else
#include <poll.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <termios.h>
#include <unistd.h>
#endif

#include "bridge_platform.h"
#include "bridge_tcp.h"
#include "frame_encoder.h"
#include "link_auth.h"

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
static atomic_uint device_error;   /* an HD device-level error code seen by the servo callback */

/* Errors that mean the device itself is gone or failing (hdDefines.h "Device errors"). Force
 * errors and the like only mark the frame as a fault: the stylus pose is still good. */
static int is_device_failure(HDerror code)
{
    return code == HD_DEVICE_FAULT || code == HD_COMM_ERROR || code == HD_COMM_CONFIG_ERROR || code == HD_TIMER_ERROR;
}

static HDCallbackCode HDCALLBACK servo_callback(void *unused)
{
    (void)unused;
    HDdouble transform[16], joints[3], gimbal[3];
    HDint buttons = 0, inkwell = 0;
    ha_frame_t f;
    memset(&f, 0, sizeof f);
    int64_t t_ns = ha_monotonic_ns();

    hdBeginFrame(hdGetCurrentDevice());
    hdGetDoublev(HD_CURRENT_TRANSFORM, transform);
    hdGetIntegerv(HD_CURRENT_BUTTONS, &buttons);
    hdGetDoublev(HD_CURRENT_JOINT_ANGLES, joints);
    hdGetDoublev(HD_CURRENT_GIMBAL_ANGLES, gimbal);
    hdGetIntegerv(HD_CURRENT_INKWELL_SWITCH, &inkwell);
    hdEndFrame(hdGetCurrentDevice());
    HDErrorInfo err = hdGetError();
    if (HD_DEVICE_ERROR(err) && is_device_failure(err.errorCode)) {
        atomic_store(&device_error, (unsigned)err.errorCode);
        return HD_CALLBACK_DONE;
    }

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

#ifndef _WIN32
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

/* The listening socket systemd passed (sd_listen_fds without libsystemd), or -1. */
static int inherited_listener(void)
{
    const char *pid = getenv("LISTEN_PID"), *fds = getenv("LISTEN_FDS");
    if (!pid || !fds || strtol(pid, NULL, 10) != (long)getpid() || strtol(fds, NULL, 10) != 1)
        return -1;
    unsetenv("LISTEN_PID");
    unsetenv("LISTEN_FDS");
    unsetenv("LISTEN_FDNAMES");
    fcntl(3, F_SETFD, FD_CLOEXEC);
    return 3;
}

static int bind_listener(const char *path)
{
    struct sockaddr_un addr;
    memset(&addr, 0, sizeof addr);
    addr.sun_family = AF_UNIX;
    if (strlen(path) >= sizeof addr.sun_path) {
        fprintf(stderr, "hapticalign_bridge: socket path too long: %s\n", path);
        return -1;
    }
    strcpy(addr.sun_path, path);
    int fd = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    if (fd < 0)
        return -1;
    unlink(path);  /* a socket left by a killed bridge */
    mode_t old = umask(0117);  /* 0660: the socket's group (the daemon's) may connect */
    int rc = bind(fd, (struct sockaddr *)&addr, sizeof addr);
    umask(old);
    if (rc < 0 || listen(fd, 4) < 0) {
        fprintf(stderr, "hapticalign_bridge: cannot listen on %s: %s\n", path, strerror(errno));
        close(fd);
        return -1;
    }
    return fd;
}

/* A reader that connected since the last call (non-blocking), or -1. */
static int accept_reader(int listener)
{
    struct pollfd p = {listener, POLLIN, 0};
    if (poll(&p, 1, 0) <= 0)
        return -1;
    int fd = accept(listener, NULL, NULL);
    if (fd >= 0)
        fprintf(stderr, "hapticalign_bridge: reader connected\n");
    return fd;
}

/* Write one frame to the fd or Unix-socket reader: 0 written, -1 the reader went (*fd closed,
 * set to -1), -2 the output failed (stop, exit 1). */
static int write_frame(int *fd, int is_socket, const uint8_t *bytes, size_t len)
{
    size_t off = 0;
    while (off < len) {
        ssize_t n = is_socket ? send(*fd, bytes + off, len - off, MSG_NOSIGNAL) : write(*fd, bytes + off, len - off);
        if (n < 0) {
            if (errno == EINTR && !ha_stop_requested) continue;
            if (errno == EINTR) return 0;
            if (is_socket) {  /* the reader went: wait for the next one */
                fprintf(stderr, "hapticalign_bridge: reader gone (%s)\n", strerror(errno));
                close(*fd);
                *fd = -1;
                return -1;
            }
            fprintf(stderr, "hapticalign_bridge: write failed: %s\n", strerror(errno));
            return -2;
        }
        off += (size_t)n;
    }
    return 0;
}
#else  /* Windows: stdout or a file; the Touch's network route is --tcp */
static int open_output(const char *path, long baud)
{
    (void)baud;
    if (!strcmp(path, "-")) {
        _setmode(1, _O_BINARY);  /* binary frames: no LF -> CRLF */
        return 1;
    }
    int fd = _open(path, _O_WRONLY | _O_CREAT | _O_TRUNC | _O_BINARY, 0644);
    if (fd < 0)
        fprintf(stderr, "hapticalign_bridge: cannot open %s: %s\n", path, strerror(errno));
    return fd;
}

static int write_frame(int *fd, int is_socket, const uint8_t *bytes, size_t len)
{
    (void)is_socket;
    size_t off = 0;
    while (off < len) {
        int n = _write(*fd, bytes + off, (unsigned)(len - off));
        if (n < 0) {
            fprintf(stderr, "hapticalign_bridge: write failed: %s\n", strerror(errno));
            return -2;
        }
        off += (size_t)n;
    }
    return 0;
}
#endif

/* Drop what the servo loop made while nobody was reading, so a new reader starts with fresh
 * frames; the count dropped. */
static uint32_t discard_ring(void)
{
    uint32_t head = (uint32_t)atomic_load_explicit(&ring_head, memory_order_acquire);
    uint32_t n = head - (uint32_t)atomic_load_explicit(&ring_tail, memory_order_relaxed);
    atomic_store_explicit(&ring_tail, head, memory_order_release);
    return n;
}

static const char *device_error_name(unsigned code)
{
    return code == HD_COMM_ERROR ? "HD_COMM_ERROR" : code == HD_DEVICE_FAULT ? "HD_DEVICE_FAULT"
           : code == HD_COMM_CONFIG_ERROR ? "HD_COMM_CONFIG_ERROR" : "HD_TIMER_ERROR";
}

/* --write-log: one record per frame written, stamped when its write began (a reader on another
   core may have the bytes before the write call returns); buffered by stdio, no syscall per frame */
static FILE *write_log;

static void log_write(const uint8_t *frame, int64_t write_began_ns)
{
    if (!write_log)
        return;
    int64_t rec[3];
    rec[0] = write_began_ns;
    rec[1] = (int64_t)((uint32_t)frame[8] | (uint32_t)frame[9] << 8 | (uint32_t)frame[10] << 16 | (uint32_t)frame[11] << 24);
    rec[2] = 1;
    fwrite(rec, sizeof rec, 1, write_log);   /* x86-64 and ARM64: little-endian already */
}

static int usage(const char *argv0)
{
    fprintf(stderr, "usage: %s [--device NAME] [--out PATH|- | --listen SOCKET | --tcp HOST:PORT [--key FILE]] "
                    "[--baud N] [--no-angles] [--write-log FILE]\n", argv0);
    return 2;
}

int main(int argc, char **argv)
{
    const char *device = HD_DEFAULT_DEVICE, *out = NULL, *listen_path = NULL, *tcp = NULL, *key_path = NULL,
               *write_log_path = NULL;
    long baud = 1000000;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--device") && i + 1 < argc) device = argv[++i];
        else if (!strcmp(argv[i], "--out") && i + 1 < argc) out = argv[++i];
        else if (!strcmp(argv[i], "--listen") && i + 1 < argc) listen_path = argv[++i];
        else if (!strcmp(argv[i], "--tcp") && i + 1 < argc) tcp = argv[++i];
        else if (!strcmp(argv[i], "--key") && i + 1 < argc) key_path = argv[++i];
        else if (!strcmp(argv[i], "--baud") && i + 1 < argc) baud = strtol(argv[++i], NULL, 10);
        else if (!strcmp(argv[i], "--no-angles")) send_angles = 0;
        else if (!strcmp(argv[i], "--write-log") && i + 1 < argc) write_log_path = argv[++i];
        else return usage(argv[0]);
    }
    if (!!out + !!listen_path + !!tcp > 1) {
        fprintf(stderr, "hapticalign_bridge: --out, --listen and --tcp exclude each other\n");
        return 2;
    }
    if (key_path && !tcp) {
        fprintf(stderr, "hapticalign_bridge: --key keys a TCP link: give --tcp HOST:PORT with it\n");
        return 2;
    }
    int listener = -1;
#ifndef _WIN32
    listener = inherited_listener();
    if (listener >= 0 && (out || listen_path || tcp)) {
        fprintf(stderr, "hapticalign_bridge: started with a socket from systemd; --out/--listen/--tcp do not apply\n");
        return 2;
    }
    if (listener < 0 && listen_path && (listener = bind_listener(listen_path)) < 0)
        return 1;
#else
    if (listen_path) {
        fprintf(stderr, "hapticalign_bridge: --listen (a Unix socket) is for Linux; on Windows serve --tcp HOST:PORT\n");
        return 2;
    }
#endif
    uint8_t key[HA_LINK_KEY_SIZE];
    char key_error[512];
    if (key_path && ha_link_load_key(key_path, key, key_error, sizeof key_error) != 0) {
        fprintf(stderr, "hapticalign_bridge: %s\n", key_error);
        return 1;
    }
    ha_socket_t tcp_listener = HA_NO_SOCKET, reader = HA_NO_SOCKET;
    if (tcp) {
        int loopback = 0;
        if (ha_net_init() != 0) {
            fprintf(stderr, "hapticalign_bridge: cannot start the network stack: %s\n", ha_socket_error());
            return 1;
        }
        if ((tcp_listener = ha_tcp_listen(tcp, &loopback)) == HA_NO_SOCKET)
            return 1;
        /* anyone on the LAN could read (and pose as) an unkeyed link: keyless only on loopback */
        if (!loopback && !key_path) {
            fprintf(stderr, "hapticalign_bridge: --tcp %s is not a loopback address: frames leaving this machine "
                            "must be keyed; give --key FILE (the station's bridge.key, `hapticalign keys`)\n", tcp);
            ha_close_socket(tcp_listener);
            return 2;
        }
    }
    if (write_log_path && !(write_log = fopen(write_log_path, "wb"))) {
        fprintf(stderr, "hapticalign_bridge: cannot write --write-log %s: %s\n", write_log_path, strerror(errno));
        return 1;
    }
    int fd = -1;
    if (listener < 0 && !tcp && (fd = open_output(out ? out : "-", baud)) < 0)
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
    ha_install_stop_handlers();

    int rc = 0;
    unsigned long unread = 0;   /* frames made while no reader was connected */
    unsigned long refused = 0;  /* keyed: readers that did not prove the key */
    ha_link_t link;
    uint8_t record[HA_MAX_FRAME + HA_LINK_RECORD_EXTRA];
    while (!ha_stop_requested) {
        unsigned failed = atomic_load(&device_error);
        if (failed) {
            fprintf(stderr, "hapticalign_bridge: device error 0x%04x (%s): the Touch is gone or failing\n", failed,
                    device_error_name(failed));
            rc = 3;
            break;
        }
        int waiting = 0;
#ifndef _WIN32
        if (listener >= 0 && fd < 0 && (fd = accept_reader(listener)) < 0)
            waiting = 1;
#endif
        if (tcp_listener != HA_NO_SOCKET && reader == HA_NO_SOCKET) {
            reader = ha_tcp_accept(tcp_listener, key_path ? key : NULL, &link, &refused);
            /* what came during the handshake is stale too */
            unread += discard_ring();
            waiting = reader == HA_NO_SOCKET;
        }
        if (waiting) {
            unread += discard_ring();
            ha_sleep_ns(1000000);
            continue;
        }
        uint32_t tail = (uint32_t)atomic_load_explicit(&ring_tail, memory_order_relaxed);
        uint32_t head = (uint32_t)atomic_load_explicit(&ring_head, memory_order_acquire);
        if (tail == head) {
            ha_sleep_ns(200000);  /* 0.2 ms: well under one servo tick (Windows: 1 ms) */
            continue;
        }
        slot_t *s = &ring[tail % RING_FRAMES];
        int64_t write_began_ns = write_log ? ha_monotonic_ns() : 0;
        if (reader != HA_NO_SOCKET) {
            const uint8_t *bytes = s->bytes;
            size_t len = s->len;
            if (key_path) {
                len = ha_link_seal(&link, s->bytes, s->len, record, sizeof record);
                bytes = record;
            }
            int sent = ha_send_all(reader, bytes, len);
            if (sent < 0) {  /* the reader went: wait for the next one */
                fprintf(stderr, "hapticalign_bridge: reader gone (%s)\n", ha_socket_error());
                ha_close_socket(reader);
                reader = HA_NO_SOCKET;
            } else if (sent == 0) {
                log_write(s->bytes, write_began_ns);
            }
        } else {
            int written = write_frame(&fd, listener >= 0, s->bytes, s->len);
            if (written == 0 && fd >= 0)
                log_write(s->bytes, write_began_ns);
            if (written == -2) {
                rc = 1;
                ha_stop_requested = 1;
            }
        }
        atomic_store_explicit(&ring_tail, tail + 1, memory_order_release);
    }
    hdStopScheduler();
    hdUnschedule(handle);
    hdDisableDevice(hhd);
    if (reader != HA_NO_SOCKET)
        ha_close_socket(reader);
    if (tcp_listener != HA_NO_SOCKET)
        ha_close_socket(tcp_listener);
#ifndef _WIN32
    if (listen_path)
        unlink(listen_path);
#endif
    fprintf(stderr, "hapticalign_bridge: %u frames made, %u dropped (ring full), %lu with no reader",
            (unsigned)sequence, (unsigned)atomic_load(&dropped), unread);
    if (key_path)
        fprintf(stderr, ", %lu readers refused (key not proven)", refused);
    fprintf(stderr, "\n");
    if (write_log)
        fclose(write_log);
    ha_stopped();
    return rc;
}
