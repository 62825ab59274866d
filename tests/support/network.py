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


class FixtureCollection:
    """A collection session (the ``dataset`` source interface) from the synthetic model above."""

    def __init__(self, rng, m: int = 600, noise_m: float = 0.003, base: Pose | None = None):
        self.truth = base or random_base(rng)
        self.truth_qr = self.truth
        t = np.linspace(0, 1, m)
        phase = rng.uniform(0, 2 * np.pi, 3)
        self.pen_position_D = np.stack(
            [0.17 * np.sin(7 * t + phase[0]), 0.05 + 0.12 * np.sin(5 * t + phase[1]), 0.07 * np.sin(3 * t + phase[2])], -1)
        rot = Rotation.from_euler("xyz", np.stack([0.5 * np.sin(4 * t), 0.5 * np.cos(3 * t), 0.4 * np.sin(2 * t)], -1))
        self.pen_quat_D = rot.as_quat()
        # each collection's user grips a little differently
        tip_D = self.pen_position_D + rot.apply(NOMINAL_FINGERTIP_OFFSET_P + rng.normal(scale=0.006, size=3))
        self.fingertip_W = self.truth.apply(tip_D) + rng.normal(scale=noise_m, size=(m, 3))
        self.hmd_W = rng.normal(scale=0.02, size=(m, 3))
        self.tracked = np.ones(m, dtype=bool)
        self.time_ns = (t * 1e9 * m / 30).astype(np.int64)


class FixtureSource:
    def __init__(self, groups: int, seed: int = 0):
        self.groups, self.seed = groups, seed

    def collections(self):
        rng = np.random.default_rng(self.seed)
        for g in range(self.groups):
            yield g, FixtureCollection(rng)
