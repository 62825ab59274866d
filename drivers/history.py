"""The stylus's recent states as numpy columns on the host clock: the one history the device
reader keeps for its users and the daemon keeps for its captures (each files states under its
own host times: the reader under read times, the daemon under device times mapped to the host)."""
from __future__ import annotations

import threading

import numpy as np

from hapticalign.core import StylusState
from hapticalign.drivers.decoded_state import DecodedStylusState, rotation_cm

_NO_JOINTS = (float("nan"),) * 6


class StylusHistory:
    """Recent StylusStates on the host clock, for the speed check around a press.

    Each state is filed under a host time (by default its ``host_time_ns``; the service passes the
    device time mapped onto the host clock, which does not bunch when the port delivers frames in
    bursts). Speeds use the device's own sample times, so a burst read in one go is not mistaken
    for a fast movement.

    The states are kept as numpy columns, not as objects:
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
