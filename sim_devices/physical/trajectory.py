"""A time-continuous stylus motion: joint-space minimum-jerk segments, with the grip carried along."""
from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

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

    def joints_at(self, times_s) -> np.ndarray:
        """``joints`` at many times (s) at once: (N, 6), element for element the scalar form's values."""
        t = np.asarray(times_s, dtype=float)
        seg_t0, seg_t1, seg_q0, seg_dq = self._segment_arrays()
        i = np.clip(np.searchsorted(self._starts, t, side="right") - 1, 0, len(self.segments) - 1)
        t0, t1 = seg_t0[i], seg_t1[i]
        moving = t1 > t0
        s = np.where(moving, min_jerk((t - t0) / np.where(moving, t1 - t0, 1.0)), 0.0)
        return seg_q0[i] + seg_dq[i] * s[:, None]

    def _segment_arrays(self):
        """(t0, t1, q0, q1 − q0) of every segment as arrays, built once the script is complete."""
        cached = getattr(self, "_arrays", None)
        if cached is None or cached[0] != len(self.segments):
            segs = self.segments
            cached = (len(segs), (np.array([g.t0 for g in segs]), np.array([g.t1 for g in segs]),
                                  np.array([g.q0 for g in segs]), np.array([g.q1 - g.q0 for g in segs])))
            self._arrays = cached
        return cached[1]

    def _grip_arrays(self):
        """Every segment's grip ends as arrays (offsets, start rotations, relative rotation
        vectors), built once the script is complete: scipy takes ~1 µs a rotation, and the
        simulated headset samples the grip for every block of captures."""
        cached = getattr(self, "_grips", None)
        if cached is None or cached[0] != len(self.segments):
            segs = self.segments
            cached = (len(segs), (np.array([g.g0.translation for g in segs]), np.array([g.g1.translation for g in segs]),
                                  Rotation.concatenate([g.g0.rotation for g in segs]),
                                  np.array([(g.g0.rotation.inv() * g.g1.rotation).as_rotvec() for g in segs])))
            self._grips = cached
        return cached[1]

    def grip(self, t_s: float) -> Pose:
        seg, s = self._segment(t_s)
        return seg.g0 if seg.g0 is seg.g1 else slerp_pose(seg.g0, seg.g1, s)

    def sample(self, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, Rotation]:
        """Vectorised: joints (N, 6), grip offsets (N, 3) and grip rotations R_P_F at the times."""
        t = np.asarray(times_s, dtype=float)
        idx = np.clip(np.searchsorted(self._starts, t, side="right") - 1, 0, len(self.segments) - 1)
        t0 = np.array([g.t0 for g in self.segments])[idx]
        t1 = np.array([g.t1 for g in self.segments])[idx]
        s = min_jerk(np.where(t1 > t0, (t - t0) / np.where(t1 > t0, t1 - t0, 1.0), 0.0))[:, None]
        q0 = np.array([g.q0 for g in self.segments])[idx]
        q1 = np.array([g.q1 for g in self.segments])[idx]
        o0, o1, r0, rel = self._grip_arrays()
        rot = r0[idx] * Rotation.from_rotvec(rel[idx] * s)
        o0, o1 = o0[idx], o1[idx]
        return q0 + (q1 - q0) * s, o0 + (o1 - o0) * s, rot

    def stylus_pose(self, t_s: float) -> Pose:
        return self.kin.forward(self.joints(t_s))
