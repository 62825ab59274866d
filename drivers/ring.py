"""A fixed-size ring of stylus states, indexed by host receive time, for ``state_at`` and ``speed``."""
from __future__ import annotations

import threading

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from hapticalign.core import StylusState


class StateRing:
    """Last ``capacity`` states. Host times must not decrease (they are time.monotonic_ns())."""

    def __init__(self, capacity: int) -> None:
        self.capacity = max(2, int(capacity))
        self._host = np.zeros(self.capacity, dtype=np.int64)
        self._dev = np.zeros(self.capacity, dtype=np.int64)
        self._pos = np.zeros((self.capacity, 3))
        self._states: list = [None] * self.capacity
        self._n = 0
        self._head = 0  # next write index
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return self._n

    def append(self, s: StylusState) -> None:
        with self._lock:
            i = self._head
            self._host[i] = s.host_time_ns
            self._dev[i] = s.device_time_ns
            self._pos[i] = s.position
            self._states[i] = s
            self._head = (i + 1) % self.capacity
            self._n = min(self._n + 1, self.capacity)

    def clear(self) -> None:
        with self._lock:
            self._n = 0
            self._head = 0

    def latest(self) -> StylusState | None:
        with self._lock:
            return None if self._n == 0 else self._states[(self._head - 1) % self.capacity]

    def _ordered(self):
        """Chronological copies (host, device, pos, index into _states)."""
        idx = (np.arange(self._n) + (self._head - self._n)) % self.capacity
        return self._host[idx], self._dev[idx], self._pos[idx], idx

    def count_since(self, host_time_ns: int) -> int:
        with self._lock:
            host = self._ordered()[0]
        return int(self._n - np.searchsorted(host, host_time_ns, side="left"))

    def state_at(self, host_time_ns: int, max_gap_ns: int) -> StylusState | None:
        """Interpolated state (position linear, rotation slerp) at a host time; None when outside the
        buffer or when the nearest sample is more than ``max_gap_ns`` away."""
        with self._lock:
            if self._n == 0:
                return None
            host, dev, pos, idx = self._ordered()
            j = int(np.searchsorted(host, host_time_ns, side="left"))
            if j < self._n and host[j] == host_time_ns:
                return self._states[idx[j]]
            if j == 0 or j == self._n:
                k = 0 if j == 0 else self._n - 1
                if abs(int(host[k]) - host_time_ns) > max_gap_ns:
                    return None
                return self._states[idx[k]]
            a, b = j - 1, j
            if int(host[b]) - int(host[a]) > max_gap_ns:
                near = a if host_time_ns - host[a] <= host[b] - host_time_ns else b
                if abs(int(host[near]) - host_time_ns) > max_gap_ns:
                    return None
                return self._states[idx[near]]
            base, other = self._states[idx[a]], self._states[idx[b]]
        span = float(host[b] - host[a])
        w = (host_time_ns - host[a]) / span
        rot = Slerp([0.0, 1.0], Rotation.concatenate([base.orientation, other.orientation]))([w])[0]
        return StylusState(
            device_time_ns=int(dev[a] + round(w * (dev[b] - dev[a]))),
            host_time_ns=int(host_time_ns),
            position=pos[a] + w * (pos[b] - pos[a]),
            orientation=rot,
            buttons=base.buttons,
            flags=base.flags,
            sequence=base.sequence,
            joints_rad=base.joints_rad,
        )

    def speed(self, host_time_ns: int, window_s: float) -> float:
        """Stylus speed (m/s) over [t − w/2, t + w/2]: the norm of the least-squares velocity, so
        sensor quantisation between neighbouring samples does not read as motion. NaN if < 2 samples."""
        half = int(window_s * 0.5e9)
        with self._lock:
            host, dev, pos, _ = self._ordered()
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
