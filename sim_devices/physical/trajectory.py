"""A time-continuous stylus motion: joint-space minimum-jerk segments, with the grip carried along."""
from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np

from hapticalign.core import Pose
from hapticalign.sim_devices.physical.kinematics import TouchKinematics
from hapticalign.sim_devices.physical.motion import min_jerk, slerp_pose


@dataclass(frozen=True)
class Segment:
    """From t0 to t1 (s) the joints go q0 → q1 and the grip g0 → g1 on one minimum-jerk phase."""

    t0: float
    t1: float
    q0: np.ndarray
    q1: np.ndarray
    g0: Pose
    g1: Pose


class Trajectory:
    """Piecewise minimum-jerk joint trajectory; before the first segment and after the last it holds."""

    def __init__(self, kin: TouchKinematics, start_joints: np.ndarray, start_grip: Pose) -> None:
        self.kin = kin
        self.segments: list[Segment] = []
        self._starts: list[float] = []
        self._q, self._g, self._t = np.asarray(start_joints, dtype=float), start_grip, 0.0

    @property
    def end_time(self) -> float:
        return self._t

    @property
    def end_joints(self) -> np.ndarray:
        return self._q

    def move(self, duration_s: float, joints: np.ndarray, grip: Pose | None = None) -> float:
        """Append a segment to ``joints`` (and ``grip``); returns its end time."""
        g1 = self._g if grip is None else grip
        seg = Segment(self._t, self._t + float(duration_s), self._q, np.asarray(joints, dtype=float), self._g, g1)
        self.segments.append(seg)
        self._starts.append(seg.t0)
        self._q, self._g, self._t = seg.q1, g1, seg.t1
        return self._t

    def hold(self, duration_s: float) -> float:
        return self.move(duration_s, self._q)

    def _segment(self, t_s: float) -> tuple[Segment, float]:
        i = max(0, min(bisect.bisect_right(self._starts, t_s) - 1, len(self.segments) - 1))
        seg = self.segments[i]
        s = 0.0 if seg.t1 <= seg.t0 else float(min_jerk((t_s - seg.t0) / (seg.t1 - seg.t0)))
        return seg, s

    def joints(self, t_s: float) -> np.ndarray:
        seg, s = self._segment(t_s)
        return seg.q0 + (seg.q1 - seg.q0) * s

    def grip(self, t_s: float) -> Pose:
        seg, s = self._segment(t_s)
        return seg.g0 if seg.g0 is seg.g1 else slerp_pose(seg.g0, seg.g1, s)

    def stylus_pose(self, t_s: float) -> Pose:
        return self.kin.forward(self.joints(t_s))
