"""Frames of the simulated Touch, paced by a clock: the part shared by the pty, HID and sim:// forms.

Tick k samples the scenario at t = k / rate_hz (scenario time, looping if asked) and stamps it
with device time ``clock_offset_ns + k * period_ns``. With ``clock_offset_ns`` = the host's
monotonic time at start, device time equals the host monotonic clock, so another process on the
same machine (a simulated headset, a benchmark) agrees on time.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from hapticalign.drivers.protocol import (STATUS_CALIBRATED, Frame, STATUS_INKWELL, encode_frame, encode_hid_report,
                                          frame_from_pose)
from hapticalign.sim_devices.touch.faults import FaultSpec, parse_faults

MAX_CATCH_UP = 1000  # ticks; after a long suspend, skip ahead rather than flood the port
INKWELL_RADIUS_M = 0.01
# Ticks of scenario samples kept when looping (~0.7 kB each); a longer loop is computed every tick.
MAX_CACHE = 60_000


class FrameSource:
    """Encodes tick after tick from ``scenario`` (stylus_pose(t) -> Pose T_D_P, buttons(t), joints(t))."""

    def __init__(self, scenario, rate_hz: float = 1000.0, faults: "FaultSpec | str | None" = None, *,
                 seed: int = 0, clock_offset_ns: int = 0, loop: bool = True, joints: bool = True,
                 hid: bool = False, first_sequence: int = 0, cache: bool | None = None) -> None:
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.scenario = scenario
        self.rate_hz = float(rate_hz)
        self.period_ns = int(round(1e9 / rate_hz))
        self.faults = parse_faults(faults)
        self.rng = np.random.default_rng(seed)
        self.clock_offset_ns = int(clock_offset_ns)
        self.loop = loop
        self.joints = joints
        self.hid = hid
        self.first_sequence = first_sequence
        self.k = 0
        self.t0_ns: int | None = None
        # Caching assumes the scenario is a pure function of t; only a loop ever hits the cache, so
        # by default only a looping source keeps one (a timeline-driven view runs once, uncached).
        self._cache: dict | None = {} if (loop if cache is None else cache) else None
        self.last_sequences: list[int] = []
        self.frames_encoded = 0
        self.frames_suppressed = 0
        # where a docked stylus sits in {D} (the OpenHaptics origin is not the inkwell)
        self.home = np.asarray(getattr(scenario, "inkwell_position_m", np.zeros(3)), dtype=float)

    @property
    def duration_s(self) -> float:
        return float(getattr(self.scenario, "duration_s", float("inf")))

    @property
    def finished(self) -> bool:
        """True once every tick up to duration_s has been emitted (never when looping)."""
        return not self.loop and self.k * self.period_ns / 1e9 > self.duration_s

    def start(self, now_ns: int) -> None:
        self.t0_ns = int(now_ns)
        self.k = 0

    def next_due_ns(self) -> int:
        return self.t0_ns + self.k * self.period_ns

    @property
    def ticks_per_loop(self) -> int | None:
        d = self.duration_s
        return int(d * 1e9 // self.period_ns) + 1 if np.isfinite(d) and d > 0 else None

    def scenario_time_s(self, k: int) -> float:
        """Scenario time of tick k: looping restarts on a tick, so tick k and k + ticks_per_loop agree."""
        n = self.ticks_per_loop
        if self.loop and n:
            k %= n
        return min(k * self.period_ns / 1e9, self.duration_s) if n else k * self.period_ns / 1e9

    def _sample(self, k: int) -> Frame:
        """The scenario at tick k as a Frame with sequence and time 0 (cached: scenarios are costly)."""
        n = self.ticks_per_loop
        key = k % n if self.loop and n else k
        cached = self._cache.get(key) if self._cache is not None else None
        if cached is not None:
            return cached
        t = self.scenario_time_s(k)
        # what the device reports (gimbal errors included) where the scenario models it
        pose = getattr(self.scenario, "reported_stylus_pose", self.scenario.stylus_pose)(t)
        joints = self.scenario.joints(t) if self.joints and hasattr(self.scenario, "joints") else None
        if joints is not None and len(joints) < 6:
            joints = None
        status = STATUS_CALIBRATED
        if self.home is not None and np.linalg.norm(pose.translation - self.home) < INKWELL_RADIUS_M:
            status |= STATUS_INKWELL
        fr = frame_from_pose(0, 0, pose, int(self.scenario.buttons(t)), status, joints)
        if self._cache is not None and len(self._cache) < MAX_CACHE:
            self._cache[key] = fr
        return fr

    def precompute(self) -> None:
        """Sample one whole loop now, so the run itself only encodes (for a light emitter in benchmarks)."""
        if self._cache is None:
            self._cache = {}
        n = self.ticks_per_loop
        if n is None or n > MAX_CACHE:
            raise ValueError("precompute needs a finite scenario of at most "
                             f"{MAX_CACHE} ticks, this one has {n}")
        for k in range(n):
            self._sample(k)

    def frame(self, k: int) -> Frame:
        return dataclasses.replace(self._sample(k), sequence=(self.first_sequence + k) & 0xFFFFFFFF,
                                   device_time_ns=self.clock_offset_ns + k * self.period_ns)

    def due(self, now_ns: int) -> list[bytes]:
        """Encoded chunks (stream bytes or HID reports) for every tick due by ``now_ns``, faults applied.
        ``last_sequences`` then holds each chunk's sequence number (-1 for injected garbage)."""
        if self.t0_ns is None:
            self.start(now_ns)
        self.last_sequences = seqs = []
        n = (now_ns - self.t0_ns) // self.period_ns + 1 - self.k
        if n <= 0:
            return []
        if n > MAX_CATCH_UP:
            self.frames_suppressed += n - MAX_CATCH_UP
            self.k += n - MAX_CATCH_UP
            n = MAX_CATCH_UP
        out = []
        for _ in range(n):
            k = self.k
            if not self.loop and k * self.period_ns / 1e9 > self.duration_s:
                break
            self.k += 1
            chunks = self._emit(k)
            if chunks:
                seqs.extend([-1] * (len(chunks) - 1))
                seqs.append((self.first_sequence + k) & 0xFFFFFFFF)
                out.extend(chunks)
        return out

    def _emit(self, k: int) -> list[bytes]:
        f = self.faults
        if f.stall and f.stalled(k * self.period_ns / 1e9):
            self.frames_suppressed += 1
            return []
        if f.drop and self.rng.random() < f.drop:
            self.frames_suppressed += 1
            return []
        frame = self.frame(k)
        data = encode_hid_report(frame) if self.hid else encode_frame(frame)
        self.frames_encoded += 1
        if not f.any_frame_fault:
            return [data]
        out = []
        if f.garbage and self.rng.random() < f.garbage:
            out.append(self.rng.bytes(int(self.rng.integers(1, 65))))
        if f.bitflip and self.rng.random() < f.bitflip:
            b = bytearray(data)
            bit = int(self.rng.integers(0, len(b) * 8))
            b[bit // 8] ^= 1 << (bit % 8)
            data = bytes(b)
        if f.truncate and self.rng.random() < f.truncate:
            data = data[: int(self.rng.integers(1, len(data)))]
        out.append(data)
        return out
