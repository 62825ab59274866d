"""Outlier rules for a source clock's stamps (the XR app's ``t_ns``) against the offset estimate.

``streams.ClockOffset`` keeps the smallest ``host_arrival - t_ns`` of a sliding window (the
min-delay filter). Left alone, that filter trusts every stamp: one sample stamped 3 s ahead of the
headset's clock has a "delay" 3 s below all others, becomes the window's minimum, and shifts every
sample onto the host clock 3 s early for the next 10 s, so every press in that time found its
samples stale. A stamp far behind (more than the old 5 s jump threshold) cleared the buffer.

The rules here judge each arrival's delay ``d = arrival - t_ns`` against the current estimate
``m`` (the window minimum, or the fixed offset):

- ``m - future_s <= d <= m + late_s``: ordinary (a little faster than the fastest so far, or
  delayed in transport by up to ``late_s``). A faster one lowers the estimate by at most
  ``slew_s`` (the filter's minimum takes ``max(d, m - slew_s)``), so stamps a little ahead cannot
  walk the offset away one after another;
- for its first ``warmup_n`` arrivals an estimate is young: it rests on the few since it started,
  and on a loaded host each of those may have waited tens of ms for the daemon's callback, so an
  honest sample may come faster than all of them by more than ``future_s``. Then up to
  ``warmup_future_s`` ahead is ordinary too (still lowering the estimate by ``slew_s`` at most, so
  a stamp from the future gains nothing more than it would later);
- otherwise an **outlier**: not filed, counted, and named (``future``: stamped ahead of the
  estimate; ``late``: stamped behind it by more than any useful delay);
- unless it is the start of a new clock epoch (an app restart, a new clock): ``confirm_n``
  consecutive outliers whose delays agree within ``confirm_tol_s``, arriving over at least
  ``confirm_span_s``, start the estimate afresh (a **reset**) from the last of them. A burst of
  samples held up in transport and delivered at once has delays that spread by the sample period
  and arrives within milliseconds, so it never confirms; one ordinary arrival in between clears
  the run, so junk interleaved with a live stream never does either. A reset by more than
  ``late_s`` is a new epoch and the stream's history is dropped; a smaller one (the transport got
  faster for good) only restarts the estimate.

With a fixed offset (``xr.clock = "host"``) there is nothing to reset: outliers only.
All times int64 ns; the settings in seconds.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ClockRules:
    """How far a stamp may sit from the estimate (s), and what confirms a new epoch."""

    future_s: float = 0.02      # faster than the window's fastest by more than this: stamped in the future
    warmup_n: int = 90          # an estimate from fewer arrivals than this (1 s at 90 Hz, 3 s at 30 Hz) ...
    warmup_future_s: float = 0.25   # ... takes arrivals up to this much faster as ordinary
    slew_s: float = 0.002       # the most one ordinary arrival lowers the estimate
    late_s: float = 1.0         # slower by more than this: a stamp from the past (or a stall no capture can use)
    confirm_n: int = 5          # consecutive agreeing outliers that show a new clock epoch ...
    confirm_tol_s: float = 0.05  # ... agreeing within this ...
    confirm_span_s: float = 0.1  # ... and arriving over at least this long


class ClockGuard:
    """Per-stream state of the rules: the run of outliers that may be a new epoch, and counts."""

    def __init__(self, rules: ClockRules | None = None):
        self.rules = rules or ClockRules()
        r = self.rules
        self._future_ns = int(r.future_s * 1e9)
        self._warm_future_ns = int(r.warmup_future_s * 1e9)
        self._age = 0   # arrivals the current estimate rests on
        self._late_ns = int(r.late_s * 1e9)
        self.slew_ns = int(r.slew_s * 1e9)
        self._tol_ns = int(r.confirm_tol_s * 1e9)
        self._span_ns = int(r.confirm_span_s * 1e9)
        self._run: list[tuple[int, int]] = []    # (arrival, delay) of the current run of outliers
        self.outliers = {"future": 0, "late": 0}

    def judge(self, delay_ns: int, arrival_ns: int, estimate_ns: int | None, *, can_reset: bool) -> tuple[str, str]:
        """("ok" | "shift" | "reset" | "outlier", detail) for one arrival; ``estimate_ns`` None: no estimate yet."""
        if estimate_ns is None:
            self._age = 1
            return "ok", ""
        off = delay_ns - estimate_ns
        young = can_reset and self._age < self.rules.warmup_n   # a fixed offset is never young
        if -(self._warm_future_ns if young else self._future_ns) <= off <= self._late_ns:
            self._run.clear()
            self._age += 1
            return "ok", ""
        run = self._run
        if run and abs(delay_ns - run[0][1]) > self._tol_ns:
            run.clear()
        run.append((arrival_ns, delay_ns))
        if can_reset and len(run) >= self.rules.confirm_n and arrival_ns - run[0][0] >= self._span_ns:
            run.clear()
            self._age = 1   # the estimate starts afresh from this arrival
            return ("reset" if abs(off) > self._late_ns else "shift"), f"stamps moved by {-off / 1e9:+.3f} s"
        kind = "future" if off < 0 else "late"
        self.outliers[kind] += 1
        if kind == "future":
            detail = f"t_ns is {-off / 1e9:.3f} s ahead of the source clock as estimated (more than {self.rules.future_s} s)"
        else:
            detail = f"t_ns is {off / 1e9:.3f} s behind the source clock as estimated (more than {self.rules.late_s} s)"
        return "outlier", detail

    def clear(self) -> None:
        self._run.clear()
