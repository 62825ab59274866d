"""Latency from an emitter's write log: the simulated Touch's and the bridge's ``--write-log``
(rows of int64: monotonic ns just after a write, first sequence number written, frames written;
the emitter and this process share CLOCK_MONOTONIC)."""
from __future__ import annotations

import numpy as np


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
