"""What the Touch reports over a run of ticks, sampled at once.

The batched form of a scenario's ``reported_stylus_pose(t)``, ``buttons(t)`` and ``joints(t)``:
one row per tick. A 1 kHz device cannot afford scipy ``Rotation`` objects per tick (about 1 ms
each turn, more than its own period), so the simulated Touch asks a scenario for a few hundred
ticks at a time (``sample_ticks``) and only writes bytes in real time. ``sample_one_by_one`` is
the same thing through the scalar methods: for scenarios that have no batched form, and the
reference a batched form is checked against.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TickSamples:
    """``positions_m`` (N, 3): T_D_P's translation (m, {D}); ``rotations`` (N, 3, 3): R_D_P;
    ``buttons`` (N,): bit masks; ``joints_rad`` (N, 6) (waist, shoulder, elbow, yaw, pitch, roll)
    or None when the scenario has none."""

    positions_m: np.ndarray
    rotations: np.ndarray
    buttons: np.ndarray
    joints_rad: np.ndarray | None

    def __len__(self) -> int:
        return len(self.buttons)

    def take(self, index) -> "TickSamples":
        """The rows at ``index`` (an index array: repeated rows allowed)."""
        return TickSamples(self.positions_m[index], self.rotations[index], self.buttons[index],
                           None if self.joints_rad is None else self.joints_rad[index])


def sample_one_by_one(scenario, times_s, joints: bool = True) -> TickSamples:
    """The scenario's scalar methods at each time (s): what the device reports (gimbal errors
    included) where the scenario models it, else its true pose."""
    pose_at = getattr(scenario, "reported_stylus_pose", scenario.stylus_pose)
    joints_at = getattr(scenario, "joints", None) if joints else None
    t = np.asarray(times_s, dtype=float)
    n = len(t)
    pos, rot, btn = np.empty((n, 3)), np.empty((n, 3, 3)), np.empty(n, dtype=np.int64)
    jts = None
    for i, ti in enumerate(t.tolist()):
        pose = pose_at(ti)
        pos[i] = pose.translation
        rot[i] = pose.rotation.as_matrix()
        btn[i] = int(scenario.buttons(ti))
        if joints_at is not None:
            q = joints_at(ti)
            if q is not None and len(q) >= 6:
                if jts is None:
                    jts = np.full((n, 6), np.nan)
                jts[i] = np.asarray(q, dtype=float)[:6]
    if jts is not None and np.isnan(jts).any():
        jts = None   # a scenario that reports joints at some ticks only: send none, as before
    return TickSamples(pos, rot, btn, jts)
