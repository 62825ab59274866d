"""Time-aligned histories of the input streams, all on the host's CLOCK_MONOTONIC (int64 ns).

- ClockOffset maps a source clock (the XR app's ``t_ns``) onto the host clock. It keeps the
  smallest ``host_arrival - source_time`` seen in a sliding window: transport delay is never
  negative, so the fastest sample bounds the offset best (the usual min-delay filter). A constant
  part of the delay cannot be told from an offset this way; the per-stream lag settings cover it.
- SampleBuffer holds HMD or fingertip WorldSamples and answers "which samples fall in this host
  time window".
- StylusHistory holds the device's StylusStates for the speed check around a press.
All are thread-safe: zenoh callbacks and the device reader thread write, the capture worker reads.
"""
from __future__ import annotations

import bisect
import threading
from collections import deque
from typing import Callable

import numpy as np

from hapticalign.core import StylusState
from hapticalign.daemon.clock_guard import ClockGuard, ClockRules
from hapticalign.drivers.protocol import DecodedStylusState, rotation_cm
from hapticalign.daemon.payloads import PayloadError, WorldSample


class ClockOffset:
    """Source clock -> host clock: ``host ≈ source + offset_ns``.

    ``fixed_ns`` pins the offset (the source already stamps host CLOCK_MONOTONIC: 0).
    ``rules`` (clock_guard.ClockRules) turns on the outlier rules for a stream whose stamps come
    from a peer (``observe_checked``); without them, a jump of more than ``jump_s`` resets.
    """

    def __init__(self, window_s: float = 10.0, fixed_ns: int | None = None, jump_s: float = 5.0,
                 rules: ClockRules | None = None):
        self._window_ns = int(window_s * 1e9)
        self._jump_ns = int(jump_s * 1e9)
        self._fixed = fixed_ns
        self._lock = threading.Lock()
        # Monotone deque of (arrival, delta) with increasing delta: its head is the window minimum.
        self._mins: deque[tuple[int, int]] = deque()
        self.resets = 0
        self.guard = None if rules is None else ClockGuard(rules)

    def observe_checked(self, source_time_ns: int, host_arrival_ns: int) -> tuple[str, str]:
        """``observe`` under the outlier rules (clock_guard): ("ok" | "shift" | "reset" | "outlier",
        detail). An outlier leaves the estimate as it was; a shift or a reset starts it afresh (a
        reset is a new epoch, whose samples cannot be aligned with the old ones)."""
        if self.guard is None:
            return ("reset" if self.observe(source_time_ns, host_arrival_ns) else "ok"), ""
        s, a = int(source_time_ns), int(host_arrival_ns)
        with self._lock:
            mins = self._mins
            while mins and mins[0][0] < a - self._window_ns:
                mins.popleft()    # nothing ordinary for a whole window: the estimate has expired
            est = self._fixed if self._fixed is not None else (mins[0][1] if mins else None)
            verdict, detail = self.guard.judge(a - s, a, est, can_reset=self._fixed is None)
            if verdict == "outlier":
                return verdict, detail
            if verdict in ("reset", "shift"):
                mins.clear()
                self.resets += 1
            elif est is not None and a - s < est - self.guard.slew_ns:
                s = a - (est - self.guard.slew_ns)     # lower the minimum by the slew at most
            self._observe(s, a, jumps=False)
            return verdict, detail

    def observe(self, source_time_ns: int, host_arrival_ns: int) -> bool:
        """Add one arrival; True when it showed the source clock jumped (restarted app, new epoch)
        by more than ``jump_s`` (far beyond any transport stall) and the estimate started afresh."""
        with self._lock:
            return self._observe(int(source_time_ns), int(host_arrival_ns))

    def _observe(self, source_time_ns: int, host_arrival_ns: int, jumps: bool = True) -> bool:
        delta = host_arrival_ns - source_time_ns
        mins = self._mins
        reset = jumps and bool(mins) and self._fixed is None and abs(delta - mins[0][1]) > self._jump_ns
        if reset:
            mins.clear()
            self.resets += 1
        while mins and mins[-1][1] >= delta:
            mins.pop()
        mins.append((host_arrival_ns, delta))
        while mins[0][0] < host_arrival_ns - self._window_ns:
            mins.popleft()
        return reset

    def observe_to_host(self, source_time_ns: int, host_arrival_ns: int) -> int:
        """``observe`` this arrival, then ``to_host(source_time_ns)``, under one lock (1 kHz)."""
        source_time_ns = int(source_time_ns)
        with self._lock:
            self._observe(source_time_ns, int(host_arrival_ns))
            off = self._fixed
            return source_time_ns + (self._mins[0][1] if off is None else off)

    @property
    def offset_ns(self) -> int | None:
        """Current estimate (None before the first sample)."""
        if self._fixed is not None:
            return self._fixed
        with self._lock:
            return self._mins[0][1] if self._mins else None

    def to_host(self, source_time_ns: int) -> int | None:
        off = self.offset_ns
        return None if off is None else int(source_time_ns) + off


class DeviceClock:
    """The stylus device's tick times on the host clock (CLOCK_MONOTONIC ns).

    The port delivers frames in bursts stamped with one read time; the device's own tick times
    mapped through the min-delay offset over ``window_s`` do not bunch. A mapped time is never
    later than its read (a device clock that jumped) and never more than ``MAX_DEVICE_LAG_NS``
    earlier; a reconnected device may restart its clock, so ``reset`` starts the offset anew.
    """

    MAX_DEVICE_LAG_NS = 1_000_000_000

    def __init__(self, window_s: float = 10.0):
        self._window_s = window_s
        self.offset = ClockOffset(window_s=window_s)

    def reset(self) -> None:
        self.offset = ClockOffset(window_s=self._window_s)

    def _clamped(self, t: int | None, host_ns: int) -> int:
        return host_ns if t is None or t > host_ns or host_ns - t > self.MAX_DEVICE_LAG_NS else t

    def observe(self, device_ns: int, host_ns: int) -> int:
        """A stylus state read at ``host_ns``: observed, and its device time on the host clock."""
        return self._clamped(self.offset.observe_to_host(device_ns, host_ns), host_ns)

    def to_host(self, device_ns: int, host_ns: int) -> int:
        """An event's device time on the host clock (no observation: only states set the offset)."""
        return self._clamped(self.offset.to_host(device_ns), host_ns)


# A stream's samples kept at most, per second of keep_s: 5x the fastest XR stream (the ingest
# budget lets 1000/s through per key; the oldest beyond this go).
MAX_RATE_HZ = 500


class SampleBuffer:
    """A bounded history of one stream's WorldSamples, queried on the host clock.

    Samples are kept in source-time order (late arrivals are inserted where they belong).
    """

    def __init__(self, name: str, *, keep_s: float = 10.0, clock: ClockOffset | None = None):
        self.name = name
        self.clock = clock or ClockOffset()
        self._keep_ns = int(keep_s * 1e9)
        self._max_samples = int(keep_s * MAX_RATE_HZ)
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._times: list[int] = []
        self._samples: list[WorldSample] = []
        self.received = 0
        self.last_arrival_ns: int | None = None
        self._seq_last: int | None = None
        self.seq_gaps = 0
        self.clock_outliers = 0
        self._arrivals: deque[int] = deque(maxlen=64)

    def add(self, sample: WorldSample) -> PayloadError | None:
        """File ``sample``; a clock outlier (``ClockOffset.observe_checked``) is not filed and comes
        back as a PayloadError (reason ``clock``: stamped ahead, ``late``: behind) for the caller to
        count, None otherwise."""
        verdict, detail = self.clock.observe_checked(sample.source_time_ns, sample.host_time_ns)
        if verdict == "outlier":
            with self._lock:
                self.clock_outliers += 1
                self._count_seq(sample.seq)   # it arrived: refused for its stamp, not lost on the way
            return PayloadError("clock" if "ahead" in detail else "late", f"{self.name}: {detail}")
        jumped = verdict == "reset"    # a "shift" keeps the history: the same clock, a faster path
        with self._cond:
            if jumped:   # samples on the old epoch cannot be aligned with the new one
                self._times.clear()
                self._samples.clear()
                self._seq_last = None
            t = sample.source_time_ns
            if not self._times or t >= self._times[-1]:
                self._times.append(t)
                self._samples.append(sample)
            else:
                i = bisect.bisect_right(self._times, t)
                self._times.insert(i, t)
                self._samples.insert(i, sample)
            cut = bisect.bisect_left(self._times, self._times[-1] - self._keep_ns)
            if len(self._times) > self._max_samples:
                # a peer repeating one stamp is never "older than keep_s": bound the count too
                cut = max(cut, len(self._times) - self._max_samples // 2)
            if cut > len(self._times) // 2 and cut > 256:
                del self._times[:cut]
                del self._samples[:cut]
            self.received += 1
            self.last_arrival_ns = sample.host_time_ns
            self._arrivals.append(sample.host_time_ns)
            self._count_seq(sample.seq)
            self._cond.notify_all()
        return None

    def _count_seq(self, seq: int | None) -> None:
        """Sequence gaps: samples the source numbered that never arrived (lock held)."""
        if seq is not None:
            if self._seq_last is not None and seq > self._seq_last + 1:
                self.seq_gaps += seq - self._seq_last - 1
            self._seq_last = seq

    def window(self, start_host_ns: int, end_host_ns: int) -> list[WorldSample]:
        """Samples whose source time, mapped to the host clock, lies in [start, end]."""
        off = self.clock.offset_ns
        if off is None:
            return []
        with self._lock:
            i = bisect.bisect_left(self._times, start_host_ns - off)
            j = bisect.bisect_right(self._times, end_host_ns - off)
            return self._samples[i:j]

    def newest_host_ns(self) -> int | None:
        """Host-clock time of the newest sample (by source time), None when empty."""
        off = self.clock.offset_ns
        with self._lock:
            if not self._times or off is None:
                return None
            return self._times[-1] + off

    def nearest(self, host_ns: int) -> tuple[WorldSample | None, int | None]:
        """The sample closest in time to host_ns and its distance (ns)."""
        off = self.clock.offset_ns
        with self._lock:
            if not self._times or off is None:
                return None, None
            t = host_ns - off
            i = bisect.bisect_left(self._times, t)
            best = min((k for k in (i - 1, i) if 0 <= k < len(self._times)), key=lambda k: abs(self._times[k] - t))
            return self._samples[best], abs(self._times[best] - t)

    def since(self, host_ns: int) -> list[WorldSample]:
        """Samples that arrived at or after host_ns (arrival clock), for the pre-roll."""
        with self._lock:
            return [s for s in self._samples if s.host_time_ns >= host_ns]

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        with self._cond:
            return self._cond.wait_for(predicate, timeout_s)

    def rate_hz(self) -> float:
        with self._lock:
            a = list(self._arrivals)
        if len(a) < 2 or a[-1] == a[0]:
            return 0.0
        return (len(a) - 1) / ((a[-1] - a[0]) * 1e-9)

    def stats(self, now_ns: int) -> dict:
        return {
            "received": self.received,
            "rate_hz": round(self.rate_hz(), 2),
            "age_ms": None if self.last_arrival_ns is None else round((now_ns - self.last_arrival_ns) / 1e6, 1),
            "clock_offset_ns": self.clock.offset_ns,
            "seq_gaps": self.seq_gaps,
            "clock_resets": self.clock.resets,
            "clock_outliers": self.clock_outliers,
        }


_NO_JOINTS = (float("nan"),) * 6


class StylusHistory:
    """Recent StylusStates on the host clock, for the speed check around a press.

    Each state is filed under a host time (by default its ``host_time_ns``; the service passes the
    device time mapped onto the host clock, which does not bunch when the port delivers frames in
    bursts). Speeds use the device's own sample times, so a burst read in one go is not mistaken
    for a fast movement.

    The states are kept as numpy columns, as ``drivers.ring.StateRing`` keeps them, not as objects:
    ten seconds at 1 kHz would otherwise be 20,000 live objects (a state and its attribute dict
    each) ageing through every generation of the cyclic GC, whose collections hold the GIL for
    milliseconds per pass and stall the estimate of a press. States wait in a short list and are
    filed into the columns a batch at a time (one numpy conversion per ``FILE_BATCH`` states
    instead of a dozen element writes per state), or at once when a query needs them.
    """

    FILE_BATCH = 64

    def __init__(self, keep_s: float = 10.0):
        self._keep_ns = int(keep_s * 1e9)
        self._lock = threading.Lock()
        self._waiting: list[tuple[int, StylusState]] = []
        self._lo = self._hi = 0           # the live rows are [lo, hi)
        self._columns(4096)

    _COLUMNS = ("_t", "_dev", "_host", "_pos", "_rot", "_ints", "_joints")

    def _columns(self, cap: int) -> None:
        """Fresh columns of ``cap`` rows holding the live rows at the top (lock held)."""
        live = [getattr(self, name)[self._lo:self._hi] for name in self._COLUMNS] if self._hi else None
        self._t = np.zeros(cap, dtype=np.int64)        # filed host time
        self._dev = np.zeros(cap, dtype=np.int64)
        self._host = np.zeros(cap, dtype=np.int64)     # the state's own host_time_ns
        self._pos = np.zeros((cap, 3))
        self._rot = np.zeros((cap, 9))                 # R_D_P column-major, as on the wire
        self._ints = np.zeros((cap, 3), dtype=np.int64)   # buttons, flags, sequence
        self._joints = np.full((cap, 6), np.nan)       # NaN row: no joints sent
        n = self._hi - self._lo
        if live is not None:
            for name, rows in zip(self._COLUMNS, live):
                getattr(self, name)[:n] = rows
        self._lo, self._hi = 0, n

    def add(self, state: StylusState, host_ns: int | None = None) -> None:
        t = int(state.host_time_ns if host_ns is None else host_ns)
        with self._lock:
            last = self._waiting[-1][0] if self._waiting else (int(self._t[self._hi - 1]) if self._hi > self._lo else None)
            if last is not None and t < last:
                t = last          # keep the index sorted across an offset update
            self._waiting.append((t, state))
            if len(self._waiting) >= self.FILE_BATCH:
                self._file()

    def _file(self) -> None:
        """Move the waiting states into the columns and drop those older than ``keep_s`` (lock held)."""
        w = self._waiting
        if not w:
            return
        m = len(w)
        cut = w[-1][0] - self._keep_ns
        self._lo += int(np.searchsorted(self._t[self._lo:self._hi], cut, side="left"))
        cap = len(self._t)
        if self._hi + m > cap:   # out of rows: move the live ones up, into twice the room if they fill half
            self._columns(cap * 2 if self._hi - self._lo + m > cap // 2 else cap)
        a, b = self._hi, self._hi + m
        states = [s for _, s in w]
        self._t[a:b] = [t for t, _ in w]
        self._dev[a:b] = [s.device_time_ns for s in states]
        self._host[a:b] = [s.host_time_ns for s in states]
        self._pos[a:b] = [s.position for s in states]
        self._rot[a:b] = [rotation_cm(s) for s in states]
        self._ints[a:b] = [(s.buttons, s.flags, s.sequence) for s in states]
        self._joints[a:b] = [_NO_JOINTS if s.joints_rad is None else s.joints_rad for s in states]
        self._hi = b
        self._waiting = []

    def _state(self, i: int) -> StylusState:
        joints = self._joints[i]
        return DecodedStylusState(int(self._dev[i]), int(self._host[i]), self._pos[i].copy(), None,
                                  *(int(v) for v in self._ints[i]),
                                  None if np.isnan(joints).all() else joints.copy(),
                                  rotation_cm=tuple(self._rot[i].tolist()))

    def latest(self) -> StylusState | None:
        with self._lock:
            if self._waiting:
                return self._waiting[-1][1]
            return self._state(self._hi - 1) if self._hi > self._lo else None

    def state_at(self, host_ns: int) -> StylusState | None:
        """The newest state at or before host_ns (the first one if all are later)."""
        with self._lock:
            self._file()
            if self._hi == self._lo:
                return None
            i = int(np.searchsorted(self._t[self._lo:self._hi], host_ns, side="right")) - 1
            return self._state(self._lo + max(i, 0))

    def newest_host_ns(self) -> int | None:
        with self._lock:
            if self._waiting:
                return self._waiting[-1][0]
            return int(self._t[self._hi - 1]) if self._hi > self._lo else None

    def max_speed(self, start_ns: int, end_ns: int, step_s: float = 0.02) -> float | None:
        """Largest speed (m/s) over host times [start, end], from displacements over ``step_s`` segments.

        Segments rather than sample-to-sample differences: 1 kHz position quantisation would
        otherwise read as speed. None when there are fewer than two states in the window.
        """
        with self._lock:
            self._file()
            times = self._t[self._lo:self._hi]
            i = self._lo + int(np.searchsorted(times, start_ns, side="left"))
            j = self._lo + int(np.searchsorted(times, end_ns, side="right"))
            if j - i < 2:
                return None
            t = self._dev[i:j].copy()
            if np.any(np.diff(t) <= 0):   # no usable device clock: fall back to host times
                t = self._t[i:j].copy()
            p = self._pos[i:j].copy()
        step_ns = int(step_s * 1e9)
        if t[-1] - t[0] <= step_ns:
            dt = (t[-1] - t[0]) * 1e-9
            return float(np.linalg.norm(p[-1] - p[0]) / dt) if dt > 0 else None
        k = np.searchsorted(t, t + step_ns)
        valid = k < len(t)
        a, b = np.nonzero(valid)[0], k[valid]
        dt = (t[b] - t[a]) * 1e-9
        speeds = np.linalg.norm(p[b] - p[a], axis=1) / dt
        return float(speeds.max())
