/* libHD stub: the HD API calls hapticalign_bridge makes, scripted by a trajectory file.
 *
 * HDSTUB_TRAJECTORY=FILE (required), one record per line, '#' comments:
 *   s T_NS M0 .. M15 J0 J1 J2 G0 G1 G2 BUTTONS INKWELL
 *       from host CLOCK_MONOTONIC T_NS on, the device reports HD_CURRENT_TRANSFORM = M (16 doubles,
 *       column-major, position in mm, as OpenHaptics reports it), HD_CURRENT_JOINT_ANGLES = J and
 *       HD_CURRENT_GIMBAL_ANGLES = G (rad), HD_CURRENT_BUTTONS = BUTTONS (HD_DEVICE_BUTTON_* bits),
 *       HD_CURRENT_INKWELL_SWITCH = INKWELL. Before the first record the first one holds, after the
 *       last the last one (a Touch keeps reporting where it rests).
 *   error T_NS CODE
 *       the first frame at or after T_NS reports CODE (e.g. 0x0302 HD_COMM_ERROR: unplugged) from
 *       hdGetError, once, if the device was initialised before T_NS: a bridge started after the
 *       error (restarted, the Touch plugged back in) carries on with the trajectory.
 * HDSTUB_INIT_ERROR=CODE: hdInitDevice fails with CODE (no Touch there).
 * HDSTUB_CLOCK=monotonic (default) | realtime: the clock T_NS is on. monotonic is the host's
 *   CLOCK_MONOTONIC (QueryPerformanceCounter on Windows); realtime is ns since 1970 UTC
 *   (CLOCK_REALTIME; GetSystemTimePreciseAsFileTime on Windows), the one clock a Windows build
 *   under Wine shares with the Linux host exactly (Wine's QueryPerformanceCounter counts
 *   CLOCK_MONOTONIC_RAW, which drifts from CLOCK_MONOTONIC by the NTP corrections since boot).
 *
 * The scheduler is a thread calling the scheduled callbacks every 1/rate s on absolute deadlines
 * of a monotonic clock. Built as libHD.so on Linux and as HD.dll with MinGW-w64 (winpthreads).
 */
#define _GNU_SOURCE
#include <HD/hd.h>

#include <pthread.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#ifdef _WIN32
#include <windows.h>
#include <timeapi.h>
#endif

typedef struct {
    int64_t t_ns;
    double m[16], joints[3], gimbal[3];
    int buttons, inkwell;
} sample_t;

typedef struct {
    int64_t t_ns;
    HDerror code;
    int fired;
} event_t;

#define MAX_CALLBACKS 4

static sample_t *samples;
static size_t n_samples, cur;
static event_t *events;
static size_t n_events;
static HHD device = HD_INVALID_HANDLE;
static int64_t init_ns;
static HDErrorInfo pending;   /* one error slot: what hdGetError returns next */
static int in_frame;
static unsigned long rate_hz = 1000;
static struct { HDSchedulerCallback cb; void *data; int active; } callbacks[MAX_CALLBACKS];
static pthread_t thread;
static atomic_int running;
static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;

static int use_realtime;   /* HDSTUB_CLOCK=realtime */

/* the scheduler's clock, ns, any epoch */
static int64_t monotonic_ns(void)
{
#ifdef _WIN32
    static LARGE_INTEGER freq;
    LARGE_INTEGER c;
    if (!freq.QuadPart) QueryPerformanceFrequency(&freq);
    QueryPerformanceCounter(&c);
    return (int64_t)(c.QuadPart / freq.QuadPart) * 1000000000LL + (int64_t)(c.QuadPart % freq.QuadPart) * 1000000000LL / freq.QuadPart;
#else
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
#endif
}

/* the trajectory's clock (HDSTUB_CLOCK), ns */
static int64_t now_ns(void)
{
    if (!use_realtime)
        return monotonic_ns();
#ifdef _WIN32
    FILETIME ft;
    GetSystemTimePreciseAsFileTime(&ft);
    /* 100 ns ticks since 1601; 11644473600 s from 1601 to 1970 */
    int64_t ticks = (int64_t)(((uint64_t)ft.dwHighDateTime << 32) | ft.dwLowDateTime) - 116444736000000000LL;
    return ticks * 100;
#else
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
#endif
}

/* Sleep until the monotonic deadline (ns). Windows has no clock_nanosleep on a monotonic clock
 * (winpthreads refuses it): Sleep whole milliseconds, at least 1 when ahead, so the thread never
 * spins; a late tick runs at once and the absolute deadlines keep the mean rate. */
static void sleep_until(int64_t deadline_ns)
{
#ifdef _WIN32
    int64_t left = deadline_ns - monotonic_ns();
    if (left > 0)
        Sleep((DWORD)((left + 999999) / 1000000));
#else
    struct timespec next = {(time_t)(deadline_ns / 1000000000LL), (long)(deadline_ns % 1000000000LL)};
    clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL);
#endif
}

static void set_error(HDerror code)
{
    pending.errorCode = code;
    pending.internalErrorCode = (int)code;
    pending.hHD = device;
}

static int load(const char *path)
{
    FILE *f = fopen(path, "r");
    if (!f) {
        fprintf(stderr, "hdstub: cannot open HDSTUB_TRAJECTORY %s\n", path);
        return -1;
    }
    size_t cap = 1024, ecap = 8;
    samples = malloc(cap * sizeof *samples);
    events = malloc(ecap * sizeof *events);
    char line[4096];
    int lineno = 0;
    while (fgets(line, sizeof line, f)) {
        lineno++;
        char *p = line;
        while (*p == ' ' || *p == '\t') p++;
        if (*p == '#' || *p == '\n' || *p == 0) continue;
        if (!strncmp(p, "error ", 6)) {
            long long t;
            unsigned code;
            if (sscanf(p + 6, "%lld %i", &t, (int *)&code) != 2) goto bad;
            if (n_events == ecap) events = realloc(events, (ecap *= 2) * sizeof *events);
            events[n_events++] = (event_t){t, code, 0};
            continue;
        }
        if (strncmp(p, "s ", 2)) goto bad;
        if (n_samples == cap) samples = realloc(samples, (cap *= 2) * sizeof *samples);
        sample_t *s = &samples[n_samples];
        char *end;
        p += 2;
        s->t_ns = strtoll(p, &end, 10);
        if (end == p) goto bad;
        double v[22];
        for (int i = 0; i < 22; i++) {
            p = end;
            v[i] = strtod(p, &end);
            if (end == p) goto bad;
        }
        memcpy(s->m, v, sizeof s->m);
        memcpy(s->joints, v + 16, sizeof s->joints);
        memcpy(s->gimbal, v + 19, sizeof s->gimbal);
        p = end;
        s->buttons = (int)strtol(p, &end, 10);
        if (end == p) goto bad;
        p = end;
        s->inkwell = (int)strtol(p, &end, 10);
        if (end == p) goto bad;
        n_samples++;
    }
    fclose(f);
    if (!n_samples) {
        fprintf(stderr, "hdstub: %s has no samples\n", path);
        return -1;
    }
    return 0;
bad:
    fprintf(stderr, "hdstub: %s line %d: not a trajectory record\n", path, lineno);
    fclose(f);
    return -1;
}

HHD hdInitDevice(HDstring name)
{
    (void)name;
    const char *fail = getenv("HDSTUB_INIT_ERROR");
    if (fail && *fail) {
        set_error((HDerror)strtoul(fail, NULL, 0));
        return HD_INVALID_HANDLE;
    }
    if (device != HD_INVALID_HANDLE) {
        set_error(HD_DEVICE_ALREADY_INITIATED);
        return HD_INVALID_HANDLE;
    }
    const char *clock = getenv("HDSTUB_CLOCK");
    if (clock && *clock && strcmp(clock, "monotonic") && strcmp(clock, "realtime")) {
        fprintf(stderr, "hdstub: HDSTUB_CLOCK=%s: expected monotonic or realtime\n", clock);
        set_error(HD_COMM_CONFIG_ERROR);
        return HD_INVALID_HANDLE;
    }
    use_realtime = clock && !strcmp(clock, "realtime");
    const char *path = getenv("HDSTUB_TRAJECTORY");
    if (!path || load(path) < 0) {
        set_error(HD_COMM_CONFIG_ERROR);
        return HD_INVALID_HANDLE;
    }
    device = 1;
    init_ns = now_ns();
    return device;
}

void hdDisableDevice(HHD h)
{
    if (h != device) { set_error(HD_BAD_HANDLE); return; }
    device = HD_INVALID_HANDLE;
}

HHD hdGetCurrentDevice(void) { return device; }

HDErrorInfo hdGetError(void)
{
    pthread_mutex_lock(&lock);
    HDErrorInfo e = pending;
    pending = (HDErrorInfo){HD_SUCCESS, 0, device};
    pthread_mutex_unlock(&lock);
    return e;
}

void hdBeginFrame(HHD h)
{
    if (h != device) { set_error(HD_BAD_HANDLE); return; }
    if (in_frame) { set_error(HD_ILLEGAL_BEGIN); return; }
    in_frame = 1;
    int64_t t = now_ns();
    while (cur + 1 < n_samples && samples[cur + 1].t_ns <= t) cur++;
    for (size_t i = 0; i < n_events; i++) {
        if (!events[i].fired && t >= events[i].t_ns) {
            events[i].fired = 1;
            if (events[i].t_ns >= init_ns) {
                pthread_mutex_lock(&lock);
                set_error(events[i].code);
                pthread_mutex_unlock(&lock);
            }
        }
    }
}

void hdEndFrame(HHD h)
{
    if (h != device) { set_error(HD_BAD_HANDLE); return; }
    if (!in_frame) { set_error(HD_ILLEGAL_END); return; }
    in_frame = 0;
}

void hdGetDoublev(HDenum pname, HDdouble *params)
{
    const sample_t *s = &samples[cur];
    if (!in_frame) { set_error(HD_INVALID_OPERATION); return; }
    switch (pname) {
    case HD_CURRENT_TRANSFORM: memcpy(params, s->m, sizeof s->m); break;
    case HD_CURRENT_JOINT_ANGLES: memcpy(params, s->joints, sizeof s->joints); break;
    case HD_CURRENT_GIMBAL_ANGLES: memcpy(params, s->gimbal, sizeof s->gimbal); break;
    default: set_error(HD_INVALID_ENUM);
    }
}

void hdGetIntegerv(HDenum pname, HDint *params)
{
    const sample_t *s = &samples[cur];
    if (!in_frame) { set_error(HD_INVALID_OPERATION); return; }
    switch (pname) {
    case HD_CURRENT_BUTTONS: *params = s->buttons; break;
    case HD_CURRENT_INKWELL_SWITCH: *params = s->inkwell; break;
    default: set_error(HD_INVALID_ENUM);
    }
}

HDenum hdCheckCalibration(void) { return HD_CALIBRATION_OK; }

void hdSetSchedulerRate(HDulong n) { if (n > 0) rate_hz = n; else set_error(HD_INVALID_VALUE); }

HDSchedulerHandle hdScheduleAsynchronous(HDSchedulerCallback cb, void *data, HDushort priority)
{
    (void)priority;
    pthread_mutex_lock(&lock);
    for (int i = 0; i < MAX_CALLBACKS; i++) {
        if (!callbacks[i].active) {
            callbacks[i].cb = cb;
            callbacks[i].data = data;
            callbacks[i].active = 1;
            pthread_mutex_unlock(&lock);
            return (HDSchedulerHandle)(i + 1);
        }
    }
    pthread_mutex_unlock(&lock);
    set_error(HD_SCHEDULER_FULL);
    return 0;
}

void hdUnschedule(HDSchedulerHandle h)
{
    pthread_mutex_lock(&lock);
    if (h >= 1 && h <= MAX_CALLBACKS) callbacks[h - 1].active = 0;
    else set_error(HD_INVALID_OPERATION);
    pthread_mutex_unlock(&lock);
}

static void *servo(void *unused)
{
    (void)unused;
    int64_t next = monotonic_ns();
    int64_t period = (int64_t)(1000000000L / rate_hz);
    while (atomic_load(&running)) {
        for (int i = 0; i < MAX_CALLBACKS; i++) {
            pthread_mutex_lock(&lock);
            int active = callbacks[i].active;
            HDSchedulerCallback cb = callbacks[i].cb;
            void *data = callbacks[i].data;
            pthread_mutex_unlock(&lock);
            if (active && cb(data) == HD_CALLBACK_DONE) {
                pthread_mutex_lock(&lock);
                callbacks[i].active = 0;
                pthread_mutex_unlock(&lock);
            }
        }
        next += period;
        sleep_until(next);
    }
    return NULL;
}

void hdStartScheduler(void)
{
    if (device == HD_INVALID_HANDLE) { set_error(HD_INVALID_OPERATION); return; }
    if (atomic_exchange(&running, 1)) return;
#ifdef _WIN32
    timeBeginPeriod(1);  /* 1 ms sleeps on real Windows (15.6 ms otherwise); Wine's are exact already */
#endif
    if (pthread_create(&thread, NULL, servo, NULL) != 0) {
        atomic_store(&running, 0);
        set_error(HD_TIMER_ERROR);
    }
}

void hdStopScheduler(void)
{
    if (atomic_exchange(&running, 0))
        pthread_join(thread, NULL);
}
