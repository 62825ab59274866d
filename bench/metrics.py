"""Error metrics every benchmark shares, defined as the paper reports them (§3.2).

* distance error: |t_est − t_true| (m), and per-axis |Δt| (m);
* per-axis rotation error: both rotations to Euler angles, per-axis difference wrapped to
  [−180°, 180°), absolute value (paper §3.2: "converting both predicted and ground truth quaternions
  into Euler angles and computing per-axis differences … normalized to the range of −180° to +180°");
  the paper's numbers come from Unity, so ``paper_euler_errors_deg`` uses Unity's axes and its
  Euler order (z, then x, then y, about the fixed axes);
* geodesic angle between the rotations (deg), and the left-multiplied rotation-vector error in
  {W} per axis (rad → deg), the quantity the estimators' σ describe;
* summaries: min, mean, max, median, p99.9 and RMSE of any error column.

Inputs are arrays of N estimates vs N truths; every function is vectorised over N.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign import conventions


def position_errors(t_est: np.ndarray, t_true: np.ndarray) -> np.ndarray:
    """(N, 3) signed per-axis position errors t_est − t_true (units of the input)."""
    return np.atleast_2d(np.asarray(t_est, dtype=float)) - np.atleast_2d(np.asarray(t_true, dtype=float))


def distance_errors(t_est: np.ndarray, t_true: np.ndarray) -> np.ndarray:
    """(N,) Euclidean distance errors (units of the input)."""
    return np.linalg.norm(position_errors(t_est, t_true), axis=1)


def wrap_deg(angle_deg: np.ndarray) -> np.ndarray:
    """Angles wrapped into [−180°, 180°)."""
    return (np.asarray(angle_deg, dtype=float) + 180.0) % 360.0 - 180.0


def euler_errors_deg(r_est: Rotation, r_true: Rotation, seq: str = "xyz") -> np.ndarray:
    """(N, 3) |wrapped Euler-angle differences| in degrees, columns in the order of ``seq``'s axes
    re-sorted to x, y, z (``seq`` as scipy takes it: lower case extrinsic, upper case intrinsic)."""
    e = wrap_deg(np.atleast_2d(r_est.as_euler(seq, degrees=True)) - np.atleast_2d(r_true.as_euler(seq, degrees=True)))
    order = [seq.lower().index(a) for a in "xyz"]
    return np.abs(e[:, order])


def paper_euler_errors_deg(r_est_W: Rotation, r_true_W: Rotation) -> np.ndarray:
    """(N, 3) per-axis rotation errors (deg) as the paper computes them: in Unity's world axes
    (x right, y up, z forward) with Unity's Euler order (z, x, y about the fixed axes).

    Inputs are internal-{W} rotations (e.g. R_W_D); Unity's handedness only flips every angle's
    sign, which the absolute value removes.
    """
    to_u = conventions.orientation_from_internal(r_est_W, "unity")
    tr_u = conventions.orientation_from_internal(r_true_W, "unity")
    return euler_errors_deg(to_u, tr_u, seq="zxy")


def geodesic_deg(r_est: Rotation, r_true: Rotation) -> np.ndarray:
    """(N,) angle of r_true⁻¹·r_est (deg)."""
    return np.atleast_1d(np.degrees((r_true.inv() * r_est).magnitude()))


def rotvec_errors_deg(r_est: Rotation, r_true: Rotation) -> np.ndarray:
    """(N, 3) signed left-multiplied rotation error δθ with r_true = exp([δθ]×)·r_est, per world axis (deg).

    The same quantity as the estimators' covariance (docs/conventions.md), so error/σ is meaningful.
    """
    return np.atleast_2d(np.degrees((r_true * r_est.inv()).as_rotvec()))


def summary(values: np.ndarray) -> dict:
    """min, mean, max, median, p99.9 and RMSE of a 1-D error column (NaN ignored), plus the count."""
    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"n": 0, "min": np.nan, "mean": np.nan, "max": np.nan, "median": np.nan, "p99.9": np.nan, "rmse": np.nan}
    return {
        "n": int(v.size),
        "min": float(v.min()),
        "mean": float(v.mean()),
        "max": float(v.max()),
        "median": float(np.median(v)),
        "p99.9": float(np.percentile(v, 99.9)),
        "rmse": float(np.sqrt(np.mean(v**2))),
    }


def rmse(values: np.ndarray, axis: int = 0) -> np.ndarray:
    """Root mean square along ``axis`` (NaN ignored)."""
    v = np.asarray(values, dtype=float)
    return np.sqrt(np.nanmean(v**2, axis=axis))


def pose_error_table(t_est, r_est: Rotation, t_true, r_true: Rotation) -> dict:
    """Everything a benchmark prints for N poses: distance and per-axis errors (as given, m),
    paper-style Euler errors (deg), geodesic angle (deg) and rotation-vector errors (deg)."""
    pos = position_errors(t_est, t_true)
    return {
        "distance": np.linalg.norm(pos, axis=1),
        "position_axis": np.abs(pos),
        "position_signed": pos,
        "euler_axis_deg": paper_euler_errors_deg(r_est, r_true),
        "geodesic_deg": geodesic_deg(r_est, r_true),
        "rotvec_deg": rotvec_errors_deg(r_est, r_true),
    }
