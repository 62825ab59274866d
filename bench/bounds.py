"""Lower bounds on one simulated session's pose error, as both accuracy benchmarks report them.

Four first-order bounds at the true pose (``fisher_bound``), each a 6×6 covariance of
(δθ rad, δt m) in {W}:

* ``known`` / ``unknown``: the Fisher bound for the white part of the simulator's fingertip noise
  (independent between presses), with the user's fingertip offset known / marginalised;
* ``known_full`` / ``unknown_full``: the same with the simulator's systematic fingertip error (the
  per-session constant bias and the smooth bias field, with their exact covariance between the
  presses) as a Gaussian error the presses share. A shift common to every press looks like a shift
  of the device, so no estimator can average it out; this is the bound for the noise the
  simulated sessions really have. Gross errors are in neither.
"""
from __future__ import annotations

import numpy as np

from hapticalign.errors import HapticAlignError
from hapticalign.models.estimators import fisher_bound

BOUNDS = {  # key: (offset known, with the shared bias), label
    "known": (True, False, "offset known, white noise only"),
    "unknown": (False, False, "offset unknown, white noise only"),
    "known_full": (True, True, "offset known, full noise model (white + shared bias)"),
    "unknown_full": (False, True, "offset unknown, full noise model (white + shared bias)"),
}


def session_bounds(sim) -> dict[str, np.ndarray] | None:
    """Every bound of BOUNDS for one simulated press session (``presses``, ``truth``,
    ``true_fingertips_W``, ``noise``, ``user.fingertip_offset_P``); None when the presses do not
    determine the pose."""
    hmd = np.array([p.hmd_position for p in sim.presses])
    white = np.array([sim.noise.fingertip_white_covariance(h, f) for h, f in zip(hmd, sim.true_fingertips_W)])
    shared = sim.noise.fingertip_bias_joint_covariance(hmd, sim.true_fingertips_W)
    try:
        return {k: fisher_bound(sim.presses, sim.truth, white, offset_known=known, offset_P=sim.user.fingertip_offset_P,
                                bias_covariance=shared if full else None)
                for k, (known, full, _) in BOUNDS.items()}
    except HapticAlignError:
        return None


def summarise(per_session: list[dict]) -> dict:
    """Mean bound over sessions, per key: distance RMSE (mm), per-axis position (mm, {W}), rotation
    (rotation vector per axis and geodesic, deg)."""
    out = {}
    for k in BOUNDS:
        c = np.array([b[k] for b in per_session if b is not None])
        if not len(c):
            continue
        var = np.mean(np.diagonal(c, axis1=1, axis2=2), axis=0)
        out[k] = {
            "distance_rmse_mm": float(np.sqrt(var[3:].sum()) * 1000),
            "position_rmse_mm": (np.sqrt(var[3:]) * 1000).tolist(),
            "rotation_rotvec_rmse_deg": np.degrees(np.sqrt(var[:3])).tolist(),
            "geodesic_rmse_deg": float(np.degrees(np.sqrt(var[:3].sum()))),
            "sessions": len(c),
        }
    return out
