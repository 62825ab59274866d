"""A small, self-contained press generator for the estimator tests (independent of sim_devices).

Physics only: a device base somewhere on a desk in front of the head, stylus poses in the Touch's
reach, the fingertip at a fixed offset in {P}, an HMD near the world origin. Noise, when asked for,
is drawn from a given FingertipNoiseModel (view-ray white part + smooth shared bias + jitter).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import Pose, Press
from hapticalign.stylus import NOMINAL_FINGERTIP_OFFSET_P


def random_device_pose(rng) -> Pose:
    """T_W_D: {D} (x right, y up, z toward the user) on a desk ~0.5 m in front of the head (internal {W})."""
    # {D} axes in internal {W} (x fwd, y left, z up): x_D = −y_W, y_D = z_W, z_D = −x_W.
    base = Rotation.from_matrix(np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]))
    yaw = Rotation.from_euler("z", rng.uniform(-30, 30), degrees=True)
    tilt = Rotation.from_rotvec(np.r_[rng.normal(0, np.radians(1.5), 2), 0.0])
    t = np.array([rng.uniform(0.45, 0.65), rng.uniform(-0.15, 0.15), rng.uniform(-0.45, -0.3)])
    return Pose(tilt * yaw * base, t)


def random_pen_poses(rng, n: int, box_m: float = 0.4, rot_deg: float = 35.0) -> list[Pose]:
    """T_D_P for n presses: positions in a box_m cube above the inkwell, stylus tilted up to ~rot_deg."""
    out = []
    # Stylus pointing forward-down into the workspace (tip on −z_P), like a pen held over a desk.
    held = Rotation.from_euler("x", -40, degrees=True)
    for _ in range(n):
        p = np.array([rng.uniform(-box_m / 2, box_m / 2), rng.uniform(0.0, box_m * 0.6), rng.uniform(-box_m / 3, box_m / 6)])
        r = Rotation.from_rotvec(rng.normal(0, np.radians(rot_deg) / np.sqrt(3), 3)) * held
        out.append(Pose(r, p))
    return out


def make_session(rng, n=9, *, offset_P=None, truth=None, noise=None, pens=None, hmd=None, fingertip_rotation_P=None):
    """(presses, truth, true_fingertips_W). Fingertip orientation = pen's rotation (∘ optional grip)."""
    truth = truth or random_device_pose(rng)
    o = np.asarray(NOMINAL_FINGERTIP_OFFSET_P if offset_P is None else offset_P, dtype=float)
    pens = pens or random_pen_poses(rng, n)
    n = len(pens)
    hmd = np.zeros((n, 3)) + rng.normal(0, 0.02, (n, 3)) if hmd is None else np.asarray(hmd, dtype=float)
    true_f = np.array([truth.apply(pen.apply(o)) for pen in pens])
    meas = true_f.copy()
    if noise is not None:
        cov = noise.stacked_covariance(hmd, true_f)
        meas = true_f + rng.multivariate_normal(np.zeros(3 * n), cov).reshape(n, 3)
    grip = fingertip_rotation_P or Rotation.identity()
    presses = [
        Press(
            hmd_position=hmd[i],
            fingertip_position=meas[i],
            pen_position=pens[i].translation,
            pen_orientation=pens[i].rotation,
            fingertip_orientation=truth.rotation * pens[i].rotation * grip,
        )
        for i in range(n)
    ]
    return presses, truth, true_f
