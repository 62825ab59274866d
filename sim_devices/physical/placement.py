"""Where the device base sits in the world: T_W_D.

Internal {W}: x forward (the user's initial gaze), y left, z up, HMD starting at the origin
(paper §2.3). The device faces the user: {D}'s +z (toward the user) is −x of {W}, {D}'s +y is up.

``paper``: the paper's one physical placement plus its 74 translation biases (§2.3).
``desk``: placements the paper never trained on: continuous positions in front of the user, yaw
±30° about the vertical and a tilt of 1–2° (an uneven desk).
"""
from __future__ import annotations

import itertools

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import Pose
from hapticalign.errors import InputError
from hapticalign.sim_devices.physical.kinematics import INKWELL_M, TABLE_Y_M
from hapticalign.sim_devices.physical.user import SimUser

# Columns of R_W_D: D's x (right) = −y_W, D's y (up) = +z_W, D's z (toward the user) = −x_W.
R_W_D_FACING_USER = Rotation.from_matrix(np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]))


def _paper_biases() -> np.ndarray:
    # Paper axes (Unity): x right, y up, z forward; x, z in −0.2…0.2, y in 0…0.2, 0.1 m steps.
    # Internal: forward = paper z, left = −paper x, up = paper y.
    steps5 = np.round(np.arange(-0.2, 0.2001, 0.1), 10)
    steps3 = np.round(np.arange(0.0, 0.2001, 0.1), 10)
    rows = [(z, -x, y) for x, y, z in itertools.product(steps5, steps3, steps5)]
    # The paper dropped one combination without saying which (its symbol did not survive the
    # text); assumed: the last in this order, paper (x, y, z) = (0.2, 0.2, 0.2).
    return np.array(rows[:-1]) + 0.0  # + 0.0 turns −0.0 into 0.0


PAPER_BIASES = _paper_biases()
PAPER_BIASES.setflags(write=False)

# Assumed: the paper's one physical placement, its inkwell 0.5 m ahead of the headset and 0.40 m
# below it. {D}'s origin is the OpenHaptics origin, INKWELL_M away from the inkwell.
_PAPER_INKWELL_W = np.array([0.50, 0.0, -0.40])
_PAPER_BASE_TRANSLATION = _PAPER_INKWELL_W - R_W_D_FACING_USER.apply(INKWELL_M)

# Assumed ranges for `desk` placements.
DESK_YAW_DEG = 30.0
DESK_TILT_DEG = (1.0, 2.0)
DESK_LATERAL_M = (-0.20, 0.08)   # right-handed users put the device a little to their right (−y)
DESK_REACH_FRACTION = (0.55, 0.85)  # inkwell distance ahead of the eyes, as a fraction of arm length


def paper_base_placement() -> Pose:
    """The paper's one physical device placement (assumed values, docs/simulation.md)."""
    return Pose(R_W_D_FACING_USER, _PAPER_BASE_TRANSLATION.copy())


def sample_placement(
    rng: np.random.Generator,
    profile: str = "paper",
    bias_index: int | None = None,
    user: SimUser | None = None,
) -> Pose:
    """A device placement T_W_D.

    ``paper``: the base placement shifted by one of PAPER_BIASES (``bias_index``, random if None).
    The bias moves the device, not the headset, so the head–device geometry changes as different
    heights and arm lengths would (what the paper's augmentation stands for).
    ``desk``: continuous; with ``user`` the height follows the user's eye height above the table
    and the distance their arm length.
    """
    if profile == "paper":
        if bias_index is None:
            bias_index = int(rng.integers(len(PAPER_BIASES)))
        if not 0 <= int(bias_index) < len(PAPER_BIASES):
            raise InputError(f"bias_index: {bias_index} is outside 0…{len(PAPER_BIASES) - 1}")
        base = paper_base_placement()
        return Pose(base.rotation, base.translation + PAPER_BIASES[int(bias_index)])
    if profile == "desk":
        if bias_index is not None:
            raise InputError("bias_index: only the 'paper' profile has biases")
        head = user.head_height_m if user is not None else rng.uniform(0.38, 0.55)
        arm = user.arm_length_m if user is not None else rng.uniform(0.62, 0.80)
        forward = rng.uniform(*DESK_REACH_FRACTION) * arm
        lateral = rng.uniform(*DESK_LATERAL_M)
        # {D}'s origin sits -TABLE_Y_M above the table top.
        up = -head - TABLE_Y_M
        yaw = Rotation.from_rotvec([0.0, 0.0, np.radians(rng.uniform(-DESK_YAW_DEG, DESK_YAW_DEG))])
        axis_angle = rng.uniform(0, 2 * np.pi)
        tilt_axis = np.array([np.cos(axis_angle), np.sin(axis_angle), 0.0])
        tilt = Rotation.from_rotvec(tilt_axis * np.radians(rng.uniform(*DESK_TILT_DEG)))
        rot = tilt * yaw * R_W_D_FACING_USER
        # forward and lateral place the inkwell; {D}'s origin lies INKWELL_M from it, level with it
        # plus the inkwell's height below the origin
        inkwell_h = R_W_D_FACING_USER.apply(INKWELL_M)
        t = np.array([forward, lateral, up]) - (yaw.apply(inkwell_h) * np.array([1.0, 1.0, 0.0]))
        return Pose(rot, t)
    raise InputError(f"placement profile: {profile!r} is not 'paper' or 'desk'")
