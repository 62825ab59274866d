"""``deterministic``: the paper's kinematic chain (§3.6, Eq. 1), the baseline it beat by 10×.

Per press i: T_W_Dᵢ = T_W_Fᵢ · T_F_P · T_P_Dᵢ, where T_W_Fᵢ is the tracked fingertip pose, T_P_Dᵢ
the inverse of the stylus pose the device reports, and T_F_P the fixed fingertip-to-pen transform:
the fingertip's rotation is taken as the pen's (R_F_P = I, "the pen's rotation is assumed to be
identical to the fingertip's rotation") and the pen's centre lies at the fixed nominal offset
from the fingertip (the fingertip sits at ``NOMINAL_FINGERTIP_OFFSET_P`` in {P}, so t_F_P = −o).
The session's pose is the average over presses: mean translation, ``Rotation.mean`` rotation.

Its σ: the chain knows nothing of the user's grip, so the errors common to every press (the grip
rotation R_F_P and the fingertip offset, which differ between users, and the tracker's bias) do
not show in the spread over presses, and the standard error of the mean alone is far too small
(σ z-RMS 2.6 / 6.1 on the scoreboard). The covariance adds them, linearised at each press and
averaged as the pose is (``_common_covariance``):

* the grip rotation, a rotation δ in {F} with σ ``grip_rotation_std_deg`` per axis [12°]: the
  paper's one user holds the pen 20.3° from the chain's assumption (fitted to Table 8,
  docs/simulation.md), and no figure exists for a population, so 20.3°/√3 ≈ 12° per axis is
  assumed, isotropic (the pose's rotation error is R_W_Fᵢ δ, its translation error
  −R_W_Fᵢ [R_F_P (t_P_Dᵢ − o)]× δ);
* the fingertip offset, σ ``FINGERTIP_OFFSET_PRIOR_STD_M`` per {P} axis (stylus.py, assumed);
* the tracker's shared bias and field over the presses, from a ``FingertipNoiseModel``
  (``tracker``, [``hand-tracking``]: the published figures, models/estimators/noise.py).

The mean's rotation, translation and the extra terms are not refitted: the pose is the paper's.
"""
from __future__ import annotations

import copy
from typing import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import Estimate, Pose, Press
from hapticalign.errors import ConfigError
from hapticalign.models.estimators.base import Estimator, validate_presses
from hapticalign.models.estimators.noise import DEFAULT_TRACKER, FingertipNoiseModel
from hapticalign.stylus import FINGERTIP_OFFSET_PRIOR_STD_M, NOMINAL_FINGERTIP_OFFSET_P

# Assumed σ per axis of a user's grip rotation about the chain's R_F_P = I (module doc), degrees.
GRIP_ROTATION_STD_DEG = 12.0


class DeterministicEstimator(Estimator):
    """The chain T_W_F · T_F_P · T_P_D averaged over presses.

    Options: ``offset_P`` [NOMINAL_FINGERTIP_OFFSET_P]: the fingertip position in {P} (m);
    ``rotation_F_P`` [identity]: R_F_P as a quaternion (x, y, z, w); ``grip_rotation_std_deg``
    [12], ``offset_std_m`` [FINGERTIP_OFFSET_PRIOR_STD_M]: how well those two are known (a grip
    profile knows them better); ``tracker`` [``hand-tracking``]: the tracker model whose shared
    bias enters σ (models/estimators/noise.py).
    """

    name = "deterministic"

    def __init__(self, *, offset_P=None, rotation_F_P=None, grip_rotation_std_deg: float = GRIP_ROTATION_STD_DEG,
                 offset_std_m=None, tracker: str = DEFAULT_TRACKER):
        o = np.asarray(NOMINAL_FINGERTIP_OFFSET_P if offset_P is None else offset_P, dtype=float)
        if o.shape != (3,) or not np.all(np.isfinite(o)):
            raise ConfigError(f"deterministic: offset_P must be 3 finite numbers (m), got {offset_P!r}")
        r = Rotation.identity() if rotation_F_P is None else Rotation.from_quat(np.asarray(rotation_F_P, dtype=float))
        # The fingertip is at o in {P}: the pen's origin in {F} is −R_F_P·o.
        self.T_F_P = Pose(r, -r.apply(o))
        self.offset_P = o
        sd = np.broadcast_to(np.asarray(FINGERTIP_OFFSET_PRIOR_STD_M if offset_std_m is None else offset_std_m, dtype=float), (3,))
        if not (np.isfinite(grip_rotation_std_deg) and grip_rotation_std_deg >= 0) or not np.all(np.isfinite(sd) & (sd >= 0)):
            raise ConfigError("deterministic: grip_rotation_std_deg and offset_std_m must be ≥ 0")
        self.grip_var = np.radians(float(grip_rotation_std_deg)) ** 2
        self.offset_var = sd.copy() ** 2
        self.tracker = FingertipNoiseModel.named(tracker)

    def with_grip(self, *, offset_P, rotation_F_P, grip_rotation_std_deg: float, offset_std_m) -> "DeterministicEstimator":
        """This estimator with another grip (a user's grip profile: its offset, R_F_P and their σ),
        the tracker model kept. A new estimator; this one is unchanged."""
        grip = DeterministicEstimator(offset_P=offset_P, rotation_F_P=rotation_F_P,
                                      grip_rotation_std_deg=grip_rotation_std_deg, offset_std_m=offset_std_m)
        new = copy.copy(self)
        new.T_F_P, new.offset_P, new.grip_var, new.offset_var = grip.T_F_P, grip.offset_P, grip.grip_var, grip.offset_var
        return new

    def estimate(self, presses: Sequence[Press]) -> Estimate:
        presses = list(presses) if presses is not None else None
        validate_presses(presses, need_fingertip_orientation=True)
        per_press = [
            Pose(p.fingertip_orientation, p.fingertip_position) @ self.T_F_P @ p.T_D_P.inverse() for p in presses
        ]
        rots = Rotation.concatenate([t.rotation for t in per_press])
        trans = np.array([t.translation for t in per_press])
        rot = rots.mean()
        pose = Pose(rot, trans.mean(axis=0))
        n = len(per_press)
        # Left-multiplied rotation errors in {W}, as the covariance convention asks.
        dtheta = (rots * rot.inv()).as_rotvec()
        samples = np.hstack([dtheta, trans - pose.translation])
        cov6 = np.cov(samples, rowvar=False, ddof=1) / n + self._common_covariance(presses)
        pred = pose.apply(np.array([p.pen_position + p.pen_orientation.apply(self.offset_P) for p in presses]))
        residuals = np.linalg.norm(pred - np.array([p.fingertip_position for p in presses]), axis=1)
        return Estimate(
            pose=pose,
            method=self.name,
            position_std_m=np.sqrt(np.diag(cov6)[3:]),
            rotation_std_deg=np.degrees(np.sqrt(np.diag(cov6)[:3])),
            covariance=cov6,
            residuals_m=residuals,
            outliers=[],
            warnings=[],
            extras={"per_press_spread_m": float(np.sqrt(np.mean(np.sum((trans - pose.translation) ** 2, axis=1))))},
        )

    def _common_covariance(self, presses) -> np.ndarray:
        """6×6 (δθ rad, δt m) covariance of the mean pose from the errors every press shares
        (module doc): grip rotation δ in {F}, fingertip offset in {P}, tracker bias in {W}."""
        r_f = np.stack([p.fingertip_orientation.as_matrix() for p in presses])      # R_W_Fᵢ
        r_fp = self.T_F_P.rotation.as_matrix()
        # R_F_P (t_P_Dᵢ − o): the base's origin less the fingertip offset, in {F}
        lever = np.stack([-(p.pen_orientation.inv().apply(p.pen_position)) - self.offset_P for p in presses]) @ r_fp.T
        skew = np.zeros((len(presses), 3, 3))
        skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -lever[:, 2], lever[:, 1], -lever[:, 0]
        skew -= np.swapaxes(skew, 1, 2)
        j_grip = np.concatenate([r_f, -r_f @ skew], axis=1).mean(axis=0)           # (6, 3)
        j_off = np.concatenate([np.zeros_like(r_f), -r_f @ r_fp], axis=1).mean(axis=0)  # (6, 3)
        cov = self.grip_var * j_grip @ j_grip.T + j_off @ np.diag(self.offset_var) @ j_off.T
        n = len(presses)
        bias = self.tracker.bias_covariance(np.array([p.fingertip_position for p in presses]))
        cov[3:, 3:] += bias.reshape(n, 3, n, 3).mean(axis=(0, 2))
        return cov
