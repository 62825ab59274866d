"""The network's σ: what ``NetworkEstimator`` reports as its per-session uncertainty. numpy + scipy.

The network gives no per-session covariance, so its σ is one per-axis figure, calibrated once at
export on held-out samples: the RMSE per internal {W} axis of the position of {D} (m), and of the
left-multiplied rotation error δθ with R_true = exp([δθ]×)·R_est (deg, the estimators' and the
scoreboard's convention), over the test split of a dataset whose test groups (sessions: users,
placements, noise fields) the network never trained on. Error ÷ σ then has an RMS of 1 on sessions
like the calibration set's by construction; the scoreboard's σ z-RMS checks it on other sessions.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.errors import InputError

# At most this many held-out samples are run (a random subset, seeded): the σ estimate's spread is
# set by the number of held-out sessions (samples of one session share its noise field), not samples.
MAX_SAMPLES = 30000


def per_axis_rmse(pos_est_W, rot_est: Rotation, pos_true_W, rot_true: Rotation) -> tuple[np.ndarray, np.ndarray]:
    """(position RMSE per {W} axis (3,) m, rotation-vector RMSE per {W} axis (3,) deg)."""
    dp = np.asarray(pos_est_W, dtype=float) - np.asarray(pos_true_W, dtype=float)
    dr = np.degrees((rot_true * rot_est.inv()).as_rotvec())
    return np.sqrt(np.mean(dp**2, axis=0)), np.sqrt(np.mean(np.atleast_2d(dr) ** 2, axis=0))


def calibrate(predict, ds: dict, *, source: str, seed: int = 0) -> dict:
    """σ from the test split of dataset ``ds`` (``dataset.load_dataset``'s layout), against its
    *true* pose. ``predict(idx) -> (positions (n, 3) m, Rotation of n)`` runs the network on
    samples ``idx``. Returns the card's ``sigma`` entry."""
    test = np.flatnonzero(ds["test"])
    if len(test) == 0:
        raise InputError(f"{source}: no test samples to calibrate σ on")
    idx = np.sort(np.random.default_rng(seed).choice(test, size=min(MAX_SAMPLES, len(test)), replace=False))
    pos, rot = predict(idx)
    p_rmse, r_rmse = per_axis_rmse(pos, rot, ds["truth_position_W"][idx], Rotation.from_quat(ds["truth_quat_W"][idx]))
    meta = ds.get("meta", {})
    return {
        "position_m": p_rmse.tolist(),
        "rotation_deg": r_rmse.tolist(),
        "method": "per-axis RMSE against the true pose on held-out samples",
        "frame": "internal {W} axes; rotation vector of R_true·R_est⁻¹",
        "calibration_data": source,
        "calibration_noise_profile": meta.get("noise_profile"),
        "calibration_profile": meta.get("profile"),
        "calibration_split": meta.get("split"),
        "samples": int(len(idx)),
        "groups": int(len(np.unique(ds["group"][idx]))),
    }
