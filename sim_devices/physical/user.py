"""A simulated user: head, arm and the grip on the stylus (paper §2, §2.3).

The grip is the fingertip frame {F} in the pen frame {P}: ``T_P_F``. {F} is the tracked index
fingertip joint with OpenXR's joint axes (−z along the finger toward its tip, +y out of the nail),
so a finger lying straight along the top of the stylus has R_P_F = identity: exactly what the
paper's deterministic chain assumes (§3.6). Real users tilt and roll the finger; that rotation,
different per user and a little per press, is what breaks the chain (§2).
All values are assumed (docs/simulation.md): no source gives grip statistics.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import Pose
from hapticalign.stylus import FINGERTIP_OFFSET_PRIOR_STD_M, NOMINAL_FINGERTIP_OFFSET_P

# Assumed per-user spread of the finger's rotation relative to the pen (deg, about x/y/z of {P}),
# and its mean: the finger meets the pen at a small pitch angle.
GRIP_ROTATION_MEAN_DEG = np.array([12.0, 0.0, 0.0])
GRIP_ROTATION_STD_DEG = np.array([8.0, 8.0, 12.0])
# The paper's one user's grip R_P_F (rotation vector, deg, {P}), fitted so that the deterministic
# chain's rotation error on noise-free `paper` sessions matches the paper's Table 8 (rx / ry / rz
# RMSE 17.817 / 4.648 / 4.465°, Unity axes): 20.3°, in the world mostly about the user's
# left-right axis. Fit: Nelder-Mead over 30 sessions (docs/simulation.md); it reproduces
# 17.805 / 4.641 / 4.473°.
PAPER_GRIP_ROTVEC_DEG = np.array([1.33, -11.35, 16.83])


def paper_grip(user: "SimUser") -> "SimUser":
    """``user`` with the paper user's fitted grip rotation (PAPER_GRIP_ROTVEC_DEG)."""
    from dataclasses import replace

    return replace(user, fingertip_rotation_P=Rotation.from_rotvec(np.radians(PAPER_GRIP_ROTVEC_DEG)))


@dataclass(frozen=True)
class SimUser:
    """One user.

    head_height_m: eye height above the table top (m). arm_length_m: shoulder to fingertip (m).
    hmd_offset_H: the HMD's tracked origin relative to the eye midpoint, in the gaze frame (x
    forward along the gaze, y left, z up; m; ``motion.look_at``). fingertip_offset_P: the tracked fingertip point in {P} (m).
    fingertip_rotation_P: R_P_F. press_offset_std_m / press_rotation_std_deg: how much the grip
    shifts between presses (1σ per axis).
    """

    head_height_m: float
    arm_length_m: float
    hmd_offset_H: np.ndarray
    fingertip_offset_P: np.ndarray
    fingertip_rotation_P: Rotation
    press_offset_std_m: float = 0.0015
    press_rotation_std_deg: float = 3.0

    @property
    def grip(self) -> Pose:
        """The user's mean grip T_P_F."""
        return Pose(self.fingertip_rotation_P, self.fingertip_offset_P)

    def press_grip(self, rng: np.random.Generator) -> Pose:
        """T_P_F for one press: the mean grip with this press's small variation."""
        d_off = rng.normal(0.0, self.press_offset_std_m, 3)
        d_rot = Rotation.from_rotvec(np.radians(rng.normal(0.0, self.press_rotation_std_deg, 3)))
        return Pose(self.fingertip_rotation_P * d_rot, self.fingertip_offset_P + d_off)


def _truncated_normal(rng: np.random.Generator, mean, std, limit_sigma: float = 2.0) -> np.ndarray:
    z = np.clip(rng.standard_normal(np.shape(mean)), -limit_sigma, limit_sigma)
    return np.asarray(mean, dtype=float) + z * np.asarray(std, dtype=float)


def sample_user(rng: np.random.Generator) -> SimUser:
    """A random seated user (all distributions assumed; see docs/simulation.md)."""
    return SimUser(
        head_height_m=float(rng.uniform(0.38, 0.55)),
        arm_length_m=float(rng.uniform(0.62, 0.80)),
        hmd_offset_H=_truncated_normal(rng, [0.010, 0.0, 0.020], [0.004, 0.002, 0.004]),
        fingertip_offset_P=_truncated_normal(rng, NOMINAL_FINGERTIP_OFFSET_P, FINGERTIP_OFFSET_PRIOR_STD_M),
        fingertip_rotation_P=Rotation.from_rotvec(
            np.radians(_truncated_normal(rng, GRIP_ROTATION_MEAN_DEG, GRIP_ROTATION_STD_DEG))
        ),
        press_offset_std_m=float(rng.uniform(0.0008, 0.002)),
        press_rotation_std_deg=float(rng.uniform(1.5, 4.0)),
    )
