"""First-order (Fisher) bound on the covariance of T_W_D from one session's presses.

With R ← exp([δθ]×)R, press i's fingertip fᵢ = R(pᵢ + Rᵢo) + t has the Jacobian
[−[R(pᵢ + Rᵢo)]×, I, R Rᵢ] in (δθ, t, o); the information is F = Σ Jᵢᵀ Σᵢ⁻¹ Jᵢ and any unbiased
estimator's covariance is ⪰ F⁻¹ (Cramér-Rao). With the offset known the o columns are dropped;
unknown, it is marginalised (the 6×6 block of the 9×9 inverse), optionally with a Gaussian prior.

With ``bias_covariance`` the errors are no longer independent: a systematic error shared between
presses (3N×3N) is added to the white blocks, C = diag(Σᵢ) + B, and F = Jᵀ C⁻¹ J over the stacked
3N rows. For a Gaussian bias this is the bound of the marginal model, the bias integrated out: a
part shared by every press is indistinguishable from a shift of the device and stays in t.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy.linalg import block_diag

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
    bias_covariance=None,
) -> np.ndarray:
    """6×6 lower bound on Cov(δθ [rad, left, {W}], δt [m]) of T_W_D.

    ``covariances`` (N, 3, 3): each fingertip's error covariance in {W} (m²), independent between
    presses. ``offset_P``: the true fingertip offset in {P} (m) [nominal]. ``offset_prior_std_m``:
    when the offset is unknown, a per-axis prior σ (m) to include; None for the pure Fisher bound.
    ``bias_covariance`` (3N, 3N): an error shared between presses (m², {W}, press-major), or None.
    """
    covs = np.asarray(covariances, dtype=float)
    n = len(presses)
    if covs.shape != (n, 3, 3):
        raise InputError(f"covariances: expected shape ({n}, 3, 3), got {covs.shape}")
    o = np.asarray(NOMINAL_FINGERTIP_OFFSET_P if offset_P is None else offset_P, dtype=float)
    R = truth.rotation.as_matrix()
    J = np.zeros((n, 3, 9))
    for j, p in zip(J, presses):
        rp = p.pen_orientation.as_matrix()
        x = R @ (np.asarray(p.pen_position, dtype=float) + rp @ o)
        j[:, 0:3] = -np.array([[0, -x[2], x[1]], [x[2], 0, -x[0]], [-x[1], x[0], 0]])
        j[:, 3:6] = np.eye(3)
        j[:, 6:9] = R @ rp
    c = block_diag(*covs)
    if bias_covariance is not None:
        b = np.asarray(bias_covariance, dtype=float)
        if b.shape != c.shape:
            raise InputError(f"bias_covariance: expected shape ({3 * n}, {3 * n}), got {b.shape}")
        c = c + b
    Js = J.reshape(3 * n, 9)
    try:
        info = Js.T @ np.linalg.solve(c, Js)
        if offset_known:
            return np.linalg.inv(info[:6, :6])
        if offset_prior_std_m is not None:
            info[6:, 6:] += np.diag(1.0 / np.asarray(offset_prior_std_m, dtype=float) ** 2)
        return np.linalg.inv(info)[:6, :6]
    except np.linalg.LinAlgError:
        raise EstimationError("Fisher information is singular: the presses do not determine the pose") from None
