"""One clock for a simulated scene: host CLOCK_MONOTONIC (int ns) → scenario time (s).

Every simulated device in a scene samples the same Scenario through one Timeline, so the Touch on
its pty and the headset on zenoh see the same world at the same instant. Before ``release()`` the
world is frozen at scenario time 0 (the user holds the stylus still and has not started pressing),
so a scene can wait for the daemon to come up without losing a press; after release scenario time
runs with the host clock, and stops at ``duration_s`` (or wraps, with ``loop``).
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np

from hapticalign.sim_devices.physical.ticks import TickSamples, sample_one_by_one


class Timeline:
    """Maps host monotonic ns to scenario seconds; thread-safe."""

    def __init__(self, duration_s: float, *, loop: bool = False) -> None:
        if not duration_s > 0:
            raise ValueError(f"duration_s must be > 0, got {duration_s!r}")
        self.duration_s = float(duration_s)
        self.loop = loop
        self._release_ns: int | None = None
        self._lock = threading.Lock()
        self._released = threading.Event()

    def release(self, at_ns: int | None = None) -> int:
        """Start scenario time (0 at ``at_ns``, default now). Idempotent: returns the release time."""
        with self._lock:
            if self._release_ns is None:
                self._release_ns = time.monotonic_ns() if at_ns is None else int(at_ns)
                self._released.set()
            return self._release_ns

    @property
    def release_ns(self) -> int | None:
        return self._release_ns

    def wait_released(self, timeout: float | None = None) -> bool:
        return self._released.wait(timeout)

    def scenario_time_s(self, host_ns: int) -> float:
        """Scenario time at host monotonic ``host_ns``: 0 before release, clamped or wrapped after."""
        r = self._release_ns
        if r is None or host_ns <= r:
            return 0.0
        t = (host_ns - r) / 1e9
        if self.loop:
            return t % self.duration_s
        return min(t, self.duration_s)

    def host_ns(self, scenario_t_s: float) -> int | None:
        """Host monotonic ns of scenario time ``t`` (first pass), None before release."""
        r = self._release_ns
        return None if r is None else r + int(round(scenario_t_s * 1e9))

    def finished(self, host_ns: int) -> bool:
        r = self._release_ns
        return (not self.loop) and r is not None and (host_ns - r) / 1e9 >= self.duration_s


class TimelineScenario:
    """The Scenario as the simulated Touch sees it through a Timeline.

    The Touch asks for ``stylus_pose(t)`` with ``t`` counted from its own start (``origin_ns``
    on host monotonic); this maps that onto the shared scenario time. Everything else is the
    wrapped Scenario's. ``duration_s`` is infinite: a real Touch never stops sending, so before
    release it reports the frozen start and after the script the last pose, until stopped.
    """

    def __init__(self, scenario, timeline: Timeline, origin_ns: int) -> None:
        self._scenario = scenario
        self._timeline = timeline
        self.origin_ns = int(origin_ns)
        self._cache: dict = {}

    def _t(self, t_s: float) -> float:
        return self._timeline.scenario_time_s(self.origin_ns + int(round(t_s * 1e9)))

    @property
    def duration_s(self) -> float:
        return math.inf

    @property
    def script_end_s(self) -> float | None:
        """Touch time (s from its start) at which the script ends; None before release."""
        r = self._timeline.release_ns
        return None if r is None else (r - self.origin_ns) / 1e9 + self._timeline.duration_s

    def _cached(self, name: str, t_s: float):
        # Frozen before release and still after the script: the same scenario time tick after
        # tick, so one evaluation serves them all (a pose costs ~0.15 ms; the Touch asks 1000×/s).
        t = self._t(t_s)
        hit = self._cache.get(name)
        if hit is not None and hit[0] == t:
            return hit[1]
        fn = getattr(self._scenario, name, None)
        value = None if fn is None else fn(t)
        self._cache[name] = (t, value)
        return value

    def stylus_pose(self, t_s: float):
        return self._cached("stylus_pose", t_s)

    def reported_stylus_pose(self, t_s: float):
        """The pose as the device reports it (gimbal errors) where the scenario models that, on the
        shared scenario time like every other pose (``__getattr__`` would pass Touch time through)."""
        name = "reported_stylus_pose" if hasattr(self._scenario, "reported_stylus_pose") else "stylus_pose"
        return self._cached(name, t_s)

    def buttons(self, t_s: float) -> int:
        return int(self._cached("buttons", t_s))

    @property
    def sampling_epoch(self) -> tuple:
        """What the mapping from Touch time to scenario time depends on besides t: ticks sampled
        ahead under another epoch (before release, or before ``origin_ns`` was set) are stale."""
        return (self._timeline.release_ns, self.origin_ns)

    def scenario_times_s(self, times_s) -> np.ndarray:
        """``_t`` at many Touch times (s) at once."""
        host = self.origin_ns + np.round(np.asarray(times_s, dtype=float) * 1e9).astype(np.int64)
        r = self._timeline.release_ns
        if r is None:
            return np.zeros(len(host))
        t = np.where(host <= r, 0.0, (host - r) / 1e9)
        d = self._timeline.duration_s
        return t % d if self._timeline.loop else np.minimum(t, d)

    def sample_ticks(self, times_s, joints: bool = True) -> TickSamples:
        """The wrapped scenario at the shared scenario time of many Touch times (s): batched where
        it has ``sample_ticks``; else each distinct time once (frozen stretches are one time)."""
        t = self.scenario_times_s(times_s)
        distinct, index = np.unique(t, return_inverse=True)
        inner = getattr(self._scenario, "sample_ticks", None)
        rows = inner(distinct, joints) if inner is not None else sample_one_by_one(self._scenario, distinct, joints)
        return rows.take(index)

    def joints(self, t_s: float):
        return self._cached("joints", t_s)

    def __getattr__(self, name: str):
        return getattr(self._scenario, name)
