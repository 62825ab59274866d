"""The simulated headset's samples, a block at a time, on a device's schedule.

One ``SampleStream`` per stream (HMD at ``hmd_rate_hz``, fingertip at ``hand_rate_hz``). A stream
captures on a fixed grid of host times; the Scenario's measurement models are evaluated for a
block of upcoming captures at once (``Scenario.measure_hmds_at`` / ``measure_fingertips_at``,
batched, from the stream's own random generator), so a capture in real time only formats and
publishes. Each sample carries the host time it describes.

Time, as a headset keeps it: a stream that falls behind does not work off its backlog. A sample
it could not publish within ``MAX_AGE_S`` of its capture is dropped and counted
(``dropped_late``), as a runtime drops a late frame; a stall costs samples, never seconds of
lateness.
"""
from __future__ import annotations

import numpy as np

from hapticalign.sim_devices import xr_frames

# A sample older than this (s) is not sent: a pose that late is no use to an app, nor to the daemon.
MAX_AGE_S = 0.1
# Captures sampled in one batched call (about 1 s of a stream).
BLOCK_SAMPLES = 32


class SampleStream:
    """Captures ``kind`` ('hmd' or 'fingertip') every ``period_ns`` from host monotonic ``start_ns``,
    each published ``delay_ns(capture ns)`` after its capture (the app and network; never before
    the one captured before it).

    ``measure(host_ns array) -> (positions (N, 3) in internal {W}, Rotation, tracked (N,))`` is
    the measurement for a block; ``due(now_ns)`` returns the samples to publish by now, as (index,
    capture host ns, position, quaternion or None, tracked), with the app's convention applied."""

    def __init__(self, kind: str, period_ns: int, start_ns: int, measure, convention: str, epoch=lambda: None,
                 delay_ns=lambda capture_ns: 0) -> None:
        self.kind, self.period_ns, self.start_ns = kind, int(period_ns), int(start_ns)
        self.measure, self.convention, self.epoch, self.delay_ns = measure, convention, epoch, delay_ns
        self.n = 0                  # the next capture's index
        self.dropped_late = 0
        self._block: tuple | None = None   # (first index, epoch, positions, quats, tracked)
        self._last_publish_ns = 0
        self._publish_ns = self._publish_time()

    def capture_ns(self, n: int) -> int:
        return self.start_ns + n * self.period_ns

    def _publish_time(self) -> int:
        t = self.capture_ns(self.n)
        return max(t + int(self.delay_ns(t)), self._last_publish_ns)

    def next_due_ns(self) -> int:
        """When the next sample is to be published (host monotonic ns)."""
        return self._publish_ns

    def _fill(self, n0: int) -> tuple:
        host = self.start_ns + np.arange(n0, n0 + BLOCK_SAMPLES, dtype=np.int64) * self.period_ns
        pos, rot, tracked = self.measure(host)
        ok = np.flatnonzero(tracked)
        positions, quats = [None] * len(host), [None] * len(host)
        if len(ok):
            p, q = xr_frames.app_poses(pos[ok], rot[ok], self.convention)
            for j, i in enumerate(ok.tolist()):
                positions[i], quats[i] = p[j], q[j]
        return (n0, self.epoch(), positions, quats, tracked.tolist())

    def _row(self, n: int):
        b = self._block
        if b is None or not b[0] <= n < b[0] + BLOCK_SAMPLES or b[1] != self.epoch():
            b = self._block = self._fill(n)
        i = n - b[0]
        return b[2][i], b[3][i], b[4][i]

    def due(self, now_ns: int) -> list[tuple]:
        out = []
        oldest = now_ns - int(MAX_AGE_S * 1e9)
        if self.capture_ns(self.n) < oldest:      # behind by more than a sample's useful age: skip ahead
            first_fresh = -(-(oldest - self.start_ns) // self.period_ns)
            self.dropped_late += first_fresh - self.n
            self.n = first_fresh
            self._publish_ns = self._publish_time()
        while self._publish_ns <= now_ns:
            n = self.n
            position, quat, tracked = self._row(n)
            out.append((n, self.capture_ns(n), position, quat, tracked))
            self._last_publish_ns = self._publish_ns
            self.n += 1
            self._publish_ns = self._publish_time()
        return out

    def prepare(self) -> None:
        """Idle-time work: sample the block holding the next capture ahead of its time."""
        self._row(self.n)
