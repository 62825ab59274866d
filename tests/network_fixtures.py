"""Consistent synthetic presses for the network tests (no simulator needed): a random T_W_D,
stylus poses inside the Touch workspace, fingertips at p_i + R_i·o mapped into {W}."""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import Pose, Press
from hapticalign.stylus import NOMINAL_FINGERTIP_OFFSET_P


def random_base(rng) -> Pose:
    yaw = Rotation.from_euler("z", rng.uniform(-np.pi, np.pi))
    # Device facing the user at the origin: D x (right) = −W y, D y (up) = W z, D z (toward user) = −W x.
    d_to_w = Rotation.from_matrix(np.array([[0.0, 0, -1], [-1, 0, 0], [0, 1, 0]]))
    return Pose(yaw * d_to_w, rng.uniform([0.3, -0.3, -0.4], [0.6, 0.3, -0.2]))


def random_session(rng, n: int, *, base: Pose | None = None, offset_P=None, noise_m: float = 0.0):
    base = base or random_base(rng)
    o = NOMINAL_FINGERTIP_OFFSET_P if offset_P is None else np.asarray(offset_P)
    pen = rng.uniform([-0.18, -0.08, -0.08], [0.18, 0.18, 0.08], size=(n, 3))
    rot = Rotation.from_euler("xyz", rng.uniform(-0.6, 0.6, size=(n, 3)))
    tip_D = pen + rot.apply(o)
    tip_W = base.apply(tip_D) + rng.normal(scale=noise_m, size=(n, 3))
    hmd = np.tile([0.0, 0.0, 0.0], (n, 1)) + rng.normal(scale=0.02, size=(n, 3))
    presses = [Press(hmd[i], tip_W[i], pen[i], rot[i]) for i in range(n)]
    return presses, base
