"""A fixed-size ring of stylus states, indexed by host receive time, for ``state_at`` and ``speed``.

States are kept as numpy columns, not as objects: ten seconds at 1 kHz would otherwise be 10 000
live Python objects that age into the GC's oldest generation and make its full collections,
which stop every thread, both longer and more frequent.
"""
from __future__ import annotations

import threading

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from hapticalign.core import StylusState
from hapticalign.drivers.protocol import DecodedStylusState, rotation_cm


class StateRing:
    """Last ``capacity`` states. Host times must not decrease (they are time.monotonic_ns())."""

    def __init__(self, capacity: int) -> None:
        c = self.capacity = max(2, int(capacity))
        self._host = np.zeros(c, dtype=np.int64)
        self._dev = np.zeros(c, dtype=np.int64)
        self._pos = np.zeros((c, 3))
        self._rot = np.zeros((c, 9))
        self._joints = np.full((c, 6), np.nan)
        self._has_joints = np.zeros(c, dtype=bool)
        self._ints = np.zeros((c, 3), dtype=np.int64)  # buttons, flags, sequence
        self._last: StylusState | None = None
        self._n = 0
        self._head = 0  # next write index
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return self._n

    def append(self, s: StylusState) -> None:
        rc = rotation_cm(s)
        with self._lock:
            i = self._head
            self._host[i] = s.host_time_ns
            self._dev[i] = s.device_time_ns
            self._pos[i] = s.position
            self._rot[i] = rc
            if s.joints_rad is not None:
                self._joints[i] = s.joints_rad
                self._has_joints[i] = True
            else:
                self._has_joints[i] = False
            self._ints[i] = (s.buttons, s.flags, s.sequence)
            self._last = s
            self._head = (i + 1) % self.capacity
            self._n = min(self._n + 1, self.capacity)

    def clear(self) -> None:
        with self._lock:
            self._n = 0
            self._head = 0
            self._last = None

    def latest(self) -> StylusState | None:
        with self._lock:
            return self._last

    def _index(self):
        """Ring indices in chronological order."""
        return (np.arange(self._n) + (self._head - self._n)) % self.capacity

    def _state(self, i: int, host_time_ns: int | None = None, orientation: Rotation | None = None,
               position=None, device_time_ns: int | None = None) -> StylusState:
        buttons, flags, seq = (int(v) for v in self._ints[i])
        return DecodedStylusState(
            int(self._dev[i]) if device_time_ns is None else device_time_ns,
            int(self._host[i]) if host_time_ns is None else host_time_ns,
            self._pos[i].copy() if position is None else position,
            orientation, buttons, flags, seq,
            self._joints[i].copy() if self._has_joints[i] else None,
            rotation_cm=tuple(self._rot[i].tolist()),
        )

    def count_since(self, host_time_ns: int) -> int:
        with self._lock:
            host = self._host[self._index()]
        return int(len(host) - np.searchsorted(host, host_time_ns, side="left"))

    def state_at(self, host_time_ns: int, max_gap_ns: int) -> StylusState | None:
        """Interpolated state (position linear, rotation slerp) at a host time; None when outside the
        buffer or when the nearest sample is more than ``max_gap_ns`` away."""
        with self._lock:
            n = self._n
            if n == 0:
                return None
            idx = self._index()
            host = self._host[idx]
            j = int(np.searchsorted(host, host_time_ns, side="left"))
            if j < n and host[j] == host_time_ns:
                return self._state(idx[j])
            if j == 0 or j == n:
                k = 0 if j == 0 else n - 1
                if abs(int(host[k]) - host_time_ns) > max_gap_ns:
                    return None
                return self._state(idx[k])
            a, b = j - 1, j
            if int(host[b]) - int(host[a]) > max_gap_ns:
                near = a if host_time_ns - host[a] <= host[b] - host_time_ns else b
                if abs(int(host[near]) - host_time_ns) > max_gap_ns:
                    return None
                return self._state(idx[near])
            ia, ib = idx[a], idx[b]
            w = (host_time_ns - host[a]) / float(host[b] - host[a])
            mats = self._rot[[ia, ib]].reshape(2, 3, 3).transpose(0, 2, 1)  # column-major rows -> matrices
            rot = Slerp([0.0, 1.0], Rotation.from_matrix(mats))([w])[0]
            pos = self._pos[ia] + w * (self._pos[ib] - self._pos[ia])
            dev = int(self._dev[ia] + round(w * (self._dev[ib] - self._dev[ia])))
            return self._state(ia, host_time_ns=int(host_time_ns), orientation=rot, position=pos, device_time_ns=dev)

    def speed(self, host_time_ns: int, window_s: float) -> float:
        """Stylus speed (m/s) over [t − w/2, t + w/2]: the norm of the least-squares velocity, so
        sensor quantisation between neighbouring samples does not read as motion. NaN if < 2 samples."""
        half = int(window_s * 0.5e9)
        with self._lock:
            idx = self._index()
            host, dev, pos = self._host[idx], self._dev[idx], self._pos[idx]
        lo = np.searchsorted(host, host_time_ns - half, side="left")
        hi = np.searchsorted(host, host_time_ns + half, side="right")
        if hi - lo < 2:
            return float("nan")
        # the window is chosen on host time; the fit uses device time, the true sample spacing
        # (frames read in one chunk share a host time)
        t = (dev[lo:hi] - dev[lo]).astype(float) * 1e-9
        if t[-1] - t[0] <= 0:
            return float("nan")
        p = pos[lo:hi]
        tc = t - t.mean()
        v = (tc[:, None] * (p - p.mean(axis=0))).sum(axis=0) / float((tc * tc).sum())
        return float(np.linalg.norm(v))
