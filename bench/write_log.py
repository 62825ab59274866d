"""Latency from an emitter's write log: the simulated Touch's and the bridge's ``--write-log``
(rows of int64: monotonic ns just after a write, first sequence number written, frames written;
the emitter and this process share CLOCK_MONOTONIC)."""
from __future__ import annotations

import threading

import numpy as np

from hapticalign.core import StylusState


def write_to_state_ms(seqs: np.ndarray, hosts: np.ndarray, writes: np.ndarray) -> np.ndarray:
    """Host receive time minus the emitter's write time, per sequence number found in the write log."""
    if not len(writes) or not len(seqs):
        return np.zeros(0)
    order = np.argsort(writes[:, 1])
    w = writes[order]
    j = np.clip(np.searchsorted(w[:, 1], seqs, side="right") - 1, 0, None)
    ok = (seqs >= w[j, 1]) & (seqs < w[j, 1] + w[j, 2])
    return (hosts[ok] - w[j[ok], 0]) / 1e6


def pct(x: np.ndarray, q: float):
    """The q-th percentile rounded to µs (ms with 3 decimals); None for no samples."""
    return round(float(np.percentile(x, q)), 3) if len(x) else None


class StateLog:
    """A device reader's listener that keeps, while ``recording`` is set, each stylus state's
    sequence, host time and device time (ns) in arrays made once: the 1 kHz path allocates nothing.
    At most ``n_max`` states."""

    def __init__(self, n_max: int) -> None:
        self.seqs, self.hosts, self.devices = (np.empty(n_max, dtype=np.int64) for _ in range(3))
        self.count = 0
        self.recording = threading.Event()

    def __call__(self, ev) -> None:
        i = self.count
        if self.recording.is_set() and isinstance(ev, StylusState) and i < len(self.seqs):
            self.seqs[i], self.hosts[i], self.devices[i] = ev.sequence, ev.host_time_ns, ev.device_time_ns
            self.count = i + 1

    def kept(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(sequences, host times, device times) of the states kept."""
        n = self.count
        return self.seqs[:n], self.hosts[:n], self.devices[:n]
