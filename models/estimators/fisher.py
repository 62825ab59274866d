"""First-order (Fisher) bound on the covariance of T_W_D from one session's presses.

With R ← exp([δθ]×)R, press i's fingertip fᵢ = R(pᵢ + Rᵢo) + t has the Jacobian
[−[R(pᵢ + Rᵢo)]×, I, R Rᵢ] in (δθ, t, o); the information is F = Σ Jᵢᵀ Σᵢ⁻¹ Jᵢ and any unbiased
estimator's covariance is ⪰ F⁻¹ (Cramér-Rao). With the offset known the o columns are dropped;
unknown, it is marginalised (the 6×6 block of the 9×9 inverse), optionally with a Gaussian prior.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from hapticalign.core import Pose, Press
from hapticalign.errors import EstimationError, InputError
from hapticalign.stylus import NOMINAL_FINGERTIP_OFFSET_P


def fisher_bound(
    presses: Sequence[Press],
    truth: Pose,
    covariances: np.ndarray,
    offset_known: bool,
    offset_P=None,
    offset_prior_std_m=None,
) -> np.ndarray:
    """6×6 lower bound on Cov(δθ [rad, left, {W}], δt [m]) of T_W_D.

    ``covariances`` (N, 3, 3): each fingertip's error covariance in {W} (m²), independent between
    presses. ``offset_P``: the true fingertip offset in {P} (m) [nominal]. ``offset_prior_std_m``:
    when the offset is unknown, a per-axis prior σ (m) to include; None for the pure Fisher bound.
    """
    covs = np.asarray(covariances, dtype=float)
    n = len(presses)
    if covs.shape != (n, 3, 3):
        raise InputError(f"covariances: expected shape ({n}, 3, 3), got {covs.shape}")
    o = np.asarray(NOMINAL_FINGERTIP_OFFSET_P if offset_P is None else offset_P, dtype=float)
    R = truth.rotation.as_matrix()
    info = np.zeros((9, 9))
    for p, c in zip(presses, covs):
        rp = p.pen_orientation.as_matrix()
        x = R @ (np.asarray(p.pen_position, dtype=float) + rp @ o)
        j = np.zeros((3, 9))
        j[:, 0:3] = -np.array([[0, -x[2], x[1]], [x[2], 0, -x[0]], [-x[1], x[0], 0]])
        j[:, 3:6] = np.eye(3)
        j[:, 6:9] = R @ rp
        info += j.T @ np.linalg.solve(c, j)
    try:
        if offset_known:
            return np.linalg.inv(info[:6, :6])
        if offset_prior_std_m is not None:
            info[6:, 6:] += np.diag(1.0 / np.asarray(offset_prior_std_m, dtype=float) ** 2)
        return np.linalg.inv(info)[:6, :6]
    except np.linalg.LinAlgError:
        raise EstimationError("Fisher information is singular: the presses do not determine the pose") from None
