"""Physical invariants the end-to-end tests check, in plain numpy written here (no project code).

A published base pose must explain the presses it came from: each accepted press put the tracked
fingertip at f_W = t + R (p_i + R_i o), with (p_i, R_i) the stylus pose T_D_P the device reported
and o the user's fingertip offset in {P}, unknown but the same for every press. Fit o by least
squares and look at what is left: a pose rotated or shifted wrongly leaves tens of mm.
"""
import numpy as np

from support.frames import internal_from_app, quat_matrix


def press_residuals_mm(position_W, R_W_D, presses) -> tuple[np.ndarray, np.ndarray]:
    """(per-press residual in mm, fitted offset o in {P} in m) for presses given as recorded
    (``Press.to_json``: internal ``fingertip_position``, {D} ``pen_position`` / ``pen_orientation``)."""
    t, R = np.asarray(position_W, dtype=float), np.asarray(R_W_D, dtype=float)
    A = np.vstack([R @ quat_matrix(p["pen_orientation"]) for p in presses])
    b = np.concatenate([np.asarray(p["fingertip_position"], dtype=float) - t - R @ np.asarray(p["pen_position"], dtype=float)
                        for p in presses])
    o, *_ = np.linalg.lstsq(A, b, rcond=None)
    res = (A @ o - b).reshape(-1, 3)
    return np.linalg.norm(res, axis=1) * 1000.0, o


def accepted_presses(rec) -> list[dict]:
    """The accepted presses of a recorded session (``/capture`` messages), in order."""
    caps = sorted((m.message for m in rec.messages("/capture")), key=lambda c: c["index"])
    return [c["press"] for c in caps if c["accepted"] and c.get("press")]


def base_pose_internal(msg: dict) -> tuple[np.ndarray, np.ndarray]:
    """A published base_pose message (OpenXR or Unity) inside, by the frame contract's own rules."""
    return internal_from_app(msg["position"], msg["orientation"], msg["convention"])


def assert_pose_explains_presses(msg: dict, presses: list[dict], *, median_mm: float, max_mm: float) -> np.ndarray:
    """The published pose explains its presses: median and largest residual (offset fitted) within
    the limits the scene's hand-tracking noise allows, over the presses the estimate did not name
    as outliers (``msg["outliers"]``, indices into the accepted presses). Returns the residuals (mm)."""
    outliers = set(msg.get("outliers", []))
    assert len(outliers) <= 3, f"the estimate dropped {sorted(outliers)} of {len(presses)} presses"
    presses = [p for i, p in enumerate(presses) if i not in outliers]
    assert len(presses) >= 5, f"only {len(presses)} inlier presses to check the pose against"
    t, R = base_pose_internal(msg)
    res, o = press_residuals_mm(t, R, presses)
    assert np.median(res) <= median_mm and res.max() <= max_mm, \
        f"the published pose misses its presses by {np.round(res, 1).tolist()} mm (offset fitted: {np.round(o * 1000, 1).tolist()} mm)"
    return res
