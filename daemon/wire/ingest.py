"""The budget of work one zenoh key may cost the daemon per second, applied before a payload is
even copied out of zenoh (the stream callback, ``Daemon._take``).

The XR streams are 30-90 Hz of a few hundred bytes. A flood (a peer with a bug, or a hostile one)
on the same keys can send thousands a second; each is copied, parsed and schema-checked on the
worker thread, and all of that holds the interpreter lock the 1 kHz stylus reader needs. Each key
gets a token bucket of ``per_s`` payloads and ``bytes_per_s`` bytes, refilled continuously, at
most one second's worth banked. Beyond it a payload is dropped unread and counted (reason
``rate``), never recorded one by one. zenoh gives no sender identity per sample that a peer cannot
choose (``source_info`` is the publisher's own claim), so the budget is per key: a flood on a key
also crowds out the good samples on it, and the status says so.
"""
from __future__ import annotations

import threading

# Ten times the fastest hand tracking or HMD stream, and 1 kHz replays of recorded sessions.
PER_KEY_PER_S = 1000
PER_KEY_BYTES_PER_S = 4 * 1024 * 1024


class IngestGate:
    """Per-key token buckets (thread-safe: several zenoh callback threads may ask at once)."""

    def __init__(self, per_s: float = PER_KEY_PER_S, bytes_per_s: float = PER_KEY_BYTES_PER_S):
        self.per_s, self.bytes_per_s = float(per_s), float(bytes_per_s)
        self._lock = threading.Lock()
        self._buckets: dict[str, list] = {}      # key -> [last ns, payload tokens, byte tokens]
        self.dropped: dict[str, int] = {}

    def admit(self, key: str, size: int, now_ns: int) -> bool:
        """True when ``key`` may spend one payload of ``size`` bytes now; False (counted) when over budget."""
        with self._lock:
            b = self._buckets.get(key)
            if b is None:
                if len(self._buckets) > 256:     # keys are few (hmd, fingertip, truth); never grow without bound
                    self._buckets.clear()
                b = self._buckets[key] = [now_ns, self.per_s, self.bytes_per_s]
            dt = max(0, now_ns - b[0]) * 1e-9
            b[0] = now_ns
            b[1] = min(self.per_s, b[1] + dt * self.per_s)
            b[2] = min(self.bytes_per_s, b[2] + dt * self.bytes_per_s)
            if b[1] >= 1.0 and b[2] >= size:
                b[1] -= 1.0
                b[2] -= size
                return True
            self.dropped[key] = self.dropped.get(key, 0) + 1
            return False

    def stats(self) -> dict:
        with self._lock:
            return {"per_key_per_s": self.per_s, "per_key_bytes_per_s": self.bytes_per_s,
                    "dropped": sum(self.dropped.values()), "dropped_by_key": dict(self.dropped)}
