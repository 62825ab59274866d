"""``deterministic``: the paper's kinematic chain (§3.6, Eq. 1), the baseline it beat by 10×.

Per press i: T_W_Dᵢ = T_W_Fᵢ · T_F_P · T_P_Dᵢ, where T_W_Fᵢ is the tracked fingertip pose, T_P_Dᵢ
the inverse of the stylus pose the device reports, and T_F_P the fixed fingertip-to-pen transform:
the fingertip's rotation is taken as the pen's (R_F_P = I, "the pen's rotation is assumed to be
identical to the fingertip's rotation") and the pen's centre lies at the fixed nominal offset
from the fingertip (the fingertip sits at ``NOMINAL_FINGERTIP_OFFSET_P`` in {P}, so t_F_P = −o).
The session's pose is the average over presses: mean translation, ``Rotation.mean`` rotation.

Its σ is the standard error of that mean, from the spread over presses. An error common to all
presses (the user's grip rotation, the tracker's bias) does not show in the spread, so this σ is
honest only about the press-to-press part; this is the weakness the paper describes, kept as is.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import Estimate, Pose, Press
from hapticalign.errors import ConfigError
from hapticalign.models.estimators.base import Estimator, validate_presses
from hapticalign.stylus import NOMINAL_FINGERTIP_OFFSET_P


class DeterministicEstimator(Estimator):
    """The chain T_W_F · T_F_P · T_P_D averaged over presses.

    Options: ``offset_P`` [NOMINAL_FINGERTIP_OFFSET_P]: the fingertip position in {P} (m);
    ``rotation_F_P`` [identity]: R_F_P as a quaternion (x, y, z, w).
    """

    name = "deterministic"

    def __init__(self, *, offset_P=None, rotation_F_P=None):
        o = np.asarray(NOMINAL_FINGERTIP_OFFSET_P if offset_P is None else offset_P, dtype=float)
        if o.shape != (3,) or not np.all(np.isfinite(o)):
            raise ConfigError(f"deterministic: offset_P must be 3 finite numbers (m), got {offset_P!r}")
        r = Rotation.identity() if rotation_F_P is None else Rotation.from_quat(np.asarray(rotation_F_P, dtype=float))
        # The fingertip is at o in {P}: the pen's origin in {F} is −R_F_P·o.
        self.T_F_P = Pose(r, -r.apply(o))
        self.offset_P = o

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
        cov6 = np.cov(samples, rowvar=False, ddof=1) / n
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
