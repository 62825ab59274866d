"""Time-aligned histories of the input streams, all on the host's CLOCK_MONOTONIC (int64 ns).

- ClockOffset maps a source clock (the XR app's ``t_ns``) onto the host clock. It keeps the
  smallest ``host_arrival - source_time`` seen in a sliding window: transport delay is never
  negative, so the fastest sample bounds the offset best (the usual min-delay filter). A constant
  part of the delay cannot be told from an offset this way; the per-stream lag settings cover it.
- SampleBuffer holds HMD or fingertip WorldSamples and answers "which samples fall in this host
  time window".
- The stylus's history is ``drivers.history.StylusHistory`` (the reader and the daemon share it).
All are thread-safe: zenoh callbacks and the device reader thread write, the capture worker reads.
"""
from __future__ import annotations

import bisect
import threading
from collections import deque

from hapticalign.daemon.core.clock_guard import ClockGuard, ClockRules
from hapticalign.daemon.wire.payloads import PayloadError, WorldSample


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
RATE_WINDOW_NS = 2_000_000_000   # stream rates in status are counted over this much of the source's stamps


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
        self._times: list[int] = []
        self._samples: list[WorldSample] = []
        self.received = 0
        self.last_arrival_ns: int | None = None
        self._seq_last: int | None = None
        self.seq_gaps = 0
        self.clock_outliers = 0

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
        with self._lock:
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
            self._count_seq(sample.seq)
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

    def rate_hz(self, now_ns: int | None = None) -> float:
        """Samples per second over the last ``RATE_WINDOW_NS`` of the source's own stamps (Hz); 0 when
        the stream has stopped (nothing arrived for that long before ``now_ns``) or has < 2 stamps.

        From the stamps, not from arrival times: the worker drains zenoh's samples in batches, so
        the arrivals of a batch lie microseconds apart and a count over them read 3,000 Hz for a 60 Hz
        stream (issue 28)."""
        with self._lock:
            if now_ns is not None and (self.last_arrival_ns is None or now_ns - self.last_arrival_ns > RATE_WINDOW_NS):
                return 0.0
            if len(self._times) < 2:
                return 0.0
            i = bisect.bisect_left(self._times, self._times[-1] - RATE_WINDOW_NS)
            first, last, n = self._times[i], self._times[-1], len(self._times) - i
        if n < 2 or last == first:
            return 0.0
        return (n - 1) / ((last - first) * 1e-9)

    def stats(self, now_ns: int) -> dict:
        return {
            "received": self.received,
            "rate_hz": round(self.rate_hz(now_ns), 2),
            "age_ms": None if self.last_arrival_ns is None else round((now_ns - self.last_arrival_ns) / 1e6, 1),
            "clock_offset_ns": self.clock.offset_ns,
            "seq_gaps": self.seq_gaps,
            "clock_resets": self.clock.resets,
            "clock_outliers": self.clock_outliers,
        }
