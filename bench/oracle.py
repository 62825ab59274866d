"""The floor every accuracy scoreboard shows: an oracle fit, and honesty of the reported σ.

* ``oracle``: the rigid fit (Kabsch, closed form) of the presses' fingertips to the stylus points
  with the user's *true* fingertip offset, on the presses the simulator did not give a gross
  error. What it leaves is what the hand-tracking error field leaves to any method that has to
  fit a rigid pose: the part of the field that looks like a shift or turn of the device. Unlike
  the first-order bounds it obeys the sessions' real noise (field, gimbal, grip), so ratios to it
  are never quoted against a bound the sessions do not obey.
* ``z_rms``: RMS over sessions and axes of error/σ, position (internal {W} axes) and rotation
  (rotation vector, left-multiplied, the estimators' convention); 1 is honest, below 1 σ is too
  large, above 1 too small.
* ``gross_cost``: what gross errors cost a method: its RMSE over the oracle's on the sessions with
  gross errors (the oracle leaves those presses out: the inliers' floor), divided by the same ratio
  on clean sessions. 1.15 means the gross errors cost 15 %.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.bench import metrics
from hapticalign.models.estimators.closed_form import kabsch

ORACLE = "oracle"


def oracle_pose(sim):
    """T_W_D from the inlier presses of a simulated session with the user's true fingertip offset
    (``sim.user.fingertip_offset_P``, {P}, m); None if they do not fix a rotation."""
    keep = [i for i in range(len(sim.presses)) if i not in set(sim.gross_indices)]
    if len(keep) < 3:
        return None
    o = np.asarray(sim.user.fingertip_offset_P, dtype=float)
    a = np.array([sim.presses[i].pen_position + sim.presses[i].pen_orientation.apply(o) for i in keep])
    b = np.array([sim.presses[i].fingertip_position for i in keep])
    return kabsch(a, b)


def oracle_estimates(sessions) -> tuple[np.ndarray, np.ndarray]:
    """(translations (N, 3) m, quaternions (N, 4)) of the oracle fit; NaN rows where it fails."""
    t = np.full((len(sessions), 3), np.nan)
    q = np.tile([0.0, 0.0, 0.0, 1.0], (len(sessions), 1))
    for i, s in enumerate(sessions):
        pose = oracle_pose(s) if hasattr(s, "user") else None
        if pose is not None:
            t[i], q[i] = pose.translation, pose.quat_xyzw
    return t, q


def z_rms(t_est, q_est, pos_std, rot_std_deg, t_true, q_true) -> tuple[float, float]:
    """(position z-RMS, rotation z-RMS) over the rows where estimate and σ are finite."""
    if pos_std is None or rot_std_deg is None:
        return float("nan"), float("nan")
    ok = np.all(np.isfinite(t_est), axis=1) & np.all(np.isfinite(pos_std), axis=1) & np.all(pos_std > 0, axis=1)
    if not ok.any():
        return float("nan"), float("nan")
    dp = (np.asarray(t_est)[ok] - np.asarray(t_true)[ok]) / np.asarray(pos_std)[ok]
    dr = metrics.rotvec_errors_deg(Rotation.from_quat(np.asarray(q_est)[ok]), Rotation.from_quat(np.asarray(q_true)[ok]))
    dr = dr / np.asarray(rot_std_deg)[ok]
    return float(np.sqrt(np.mean(dp**2))), float(np.sqrt(np.mean(dr**2)))


def rmse_mm(t_est, t_true) -> float:
    ok = np.all(np.isfinite(t_est), axis=1)
    return float(np.sqrt(np.mean(np.sum((np.asarray(t_est)[ok] - np.asarray(t_true)[ok]) ** 2, axis=1))) * 1000)


def gross_cost(ratio_gross: float, ratio_clean: float) -> float:
    """(method ÷ oracle on gross-error sessions) ÷ (method ÷ oracle on clean sessions)."""
    return float(ratio_gross / ratio_clean) if ratio_clean > 0 else float("nan")
