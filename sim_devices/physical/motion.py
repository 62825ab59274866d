"""Shared motion pieces: minimum-jerk profiles, the head looking at the fingertip, pen poses a hand holds."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from hapticalign.core import Pose
from hapticalign.errors import InputError
from hapticalign.sim_devices.physical.kinematics import USABLE_BOX_M, TouchKinematics
from hapticalign.sim_devices.physical.user import SimUser

# Assumed: how a right-handed user holds the stylus, in {D}: the back end up, toward the user
# and to the right; the top (buttons) facing up and away from the user.
_BACK_END_D = np.array([0.25, 0.75, 0.60])
_TOP_HINT_D = np.array([0.0, 0.6, -0.8])
# Assumed: how far apart a user puts the fingertip between presses: a margin over the daemon's
# 3.2 cm rule (paper §2.4, §3.4), which rejects a press closer than that to an accepted one.
PRESS_SEPARATION_M = 0.040
# Assumed spread of the pen orientation between presses (uniform, ± deg about x, y, z of {P}).
PEN_ORIENTATION_SPREAD_DEG = np.array([25.0, 30.0, 35.0])


def _held_orientation() -> Rotation:
    z = _BACK_END_D / np.linalg.norm(_BACK_END_D)
    y = _TOP_HINT_D - (_TOP_HINT_D @ z) * z
    y /= np.linalg.norm(y)
    return Rotation.from_matrix(np.column_stack([np.cross(y, z), y, z]))


R_D_P_HELD = _held_orientation()


def min_jerk(s):
    """Minimum-jerk phase 0→1 for normalised time s in [0, 1] (zero velocity and acceleration at the ends)."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s * s)


# The headset's pose is the OpenXR view: it looks along its own −z, +y up, +x right. In the gaze
# frame of ``look_at`` (x along the gaze, y left, z up): x_view = −y, y_view = z, z_view = −x.
R_GAZE_VIEW = Rotation.from_matrix(np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]]))


def look_at(eye_W: np.ndarray, target_W: np.ndarray, roll_rad: float = 0.0) -> Rotation:
    """R_W_H for a head at eye_W looking at target_W: x_H forward along the gaze, z_H up-ish."""
    x = np.asarray(target_W, dtype=float) - np.asarray(eye_W, dtype=float)
    x /= np.linalg.norm(x)
    y = np.cross([0.0, 0.0, 1.0], x)
    y /= np.linalg.norm(y)
    z = np.cross(x, y)
    return Rotation.from_matrix(np.column_stack([x, y, z])) * Rotation.from_rotvec([roll_rad, 0.0, 0.0])


def look_at_many(eye_W: np.ndarray, target_W: np.ndarray) -> Rotation:
    """Vectorised look_at without roll: R_W_H (N) for eyes (N, 3) looking at targets (N, 3)."""
    x = np.asarray(target_W, dtype=float) - np.asarray(eye_W, dtype=float)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross([0.0, 0.0, 1.0], x)
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    return Rotation.from_matrix(np.stack([x, y, np.cross(x, y)], axis=-1))


def hmd_from_eye(user: SimUser, eye_W: np.ndarray, target_W: np.ndarray, roll_rad: float = 0.0) -> Pose:
    """T_W_H of the headset worn by ``user`` whose eyes are at eye_W and look at target_W; {H} has
    the OpenXR view axes (−z along the gaze, +y up). ``user.hmd_offset_H`` is in the gaze frame."""
    gaze = look_at(eye_W, target_W, roll_rad)
    return Pose(gaze * R_GAZE_VIEW, np.asarray(eye_W, dtype=float) + gaze.apply(user.hmd_offset_H))


def sample_pen_orientation(rng: np.random.Generator) -> Rotation:
    """A stylus orientation R_D_P a hand holding the pen would give."""
    angles = rng.uniform(-PEN_ORIENTATION_SPREAD_DEG, PEN_ORIENTATION_SPREAD_DEG)
    return R_D_P_HELD * Rotation.from_euler("XYZ", angles, degrees=True)


@dataclass(frozen=True)
class PressTarget:
    """The true state at one press: joints, T_D_P, the grip T_P_F and the fingertip T_W_F."""

    joints: np.ndarray
    T_D_P: Pose
    grip: Pose
    T_W_F: Pose


def sample_press_targets(
    rng: np.random.Generator,
    kin: TouchKinematics,
    T_W_D: Pose,
    user: SimUser,
    n: int,
    *,
    min_separation_m: float = PRESS_SEPARATION_M,
    cluster_radius_m: float | None = None,
    max_tries: int = 3_000,
) -> list[PressTarget]:
    """n reachable press poses, the gimbal centre in the usable box (kinematics.USABLE_BOX_M), with
    their fingertips ≥ min_separation_m apart, or, in clustered
    mode, all within cluster_radius_m of one reference point (paper §3.4; no separation rule).

    Raises InputError after ``max_tries`` consecutive candidates fail to fit.
    """
    T_D_W = T_W_D.inverse()

    def candidate() -> tuple[Pose, Pose]:
        """A pen pose and grip: anywhere in reach, or with the fingertip near the reference."""
        rot, grip = sample_pen_orientation(rng), user.press_grip(rng)
        if ref is None:   # users press inside the usable workspace, not anywhere the arm reaches
            return Pose(rot, rng.uniform(USABLE_BOX_M[:, 0], USABLE_BOX_M[:, 1])), grip
        d = rng.normal(size=3)
        f_W = ref + d / np.linalg.norm(d) * cluster_radius_m * rng.uniform() ** (1 / 3)
        return Pose(rot, T_D_W.apply(f_W) - rot.apply(grip.translation)), grip

    def accept(T_D_P: Pose, grip: Pose, chosen: list[PressTarget]) -> PressTarget | None:
        f = (T_W_D @ T_D_P @ grip).translation
        if ref is None and any(np.linalg.norm(f - o.T_W_F.translation) < min_separation_m for o in chosen):
            return None
        if ref is not None and np.linalg.norm(f - ref) > cluster_radius_m:
            return None
        q = kin.inverse(T_D_P)
        if q is None:
            return None
        T_D_P = kin.forward(q)
        return PressTarget(q, T_D_P, grip, T_W_D @ T_D_P @ grip)

    ref = None
    if cluster_radius_m is not None:
        if cluster_radius_m <= 0:
            raise InputError(f"cluster_radius_m: must be > 0, got {cluster_radius_m}")
        for _ in range(max_tries):
            first = accept(*candidate(), [])
            if first is not None:
                ref = first.T_W_F.translation
                break
    out: list[PressTarget] = []
    misses = 0
    while len(out) < n and misses < max_tries:
        t = accept(*candidate(), out)
        if t is None:
            misses += 1
            continue
        out.append(t)
        misses = 0
    if len(out) < n:
        raise InputError(
            f"could not place {n} presses (min_separation_m={min_separation_m}, "
            f"cluster_radius_m={cluster_radius_m}): only {len(out)} fit"
        )
    return out


def slerp_pose(a: Pose, b: Pose, s: float) -> Pose:
    """Interpolate two poses: linear in translation, slerp in rotation (s in [0, 1])."""
    rots = Rotation.concatenate([a.rotation, b.rotation])
    # min_jerk's polynomial can land an ulp past 1 (or 0), which scipy's Slerp refuses: the
    # simulated headset's thread died of it mid-demo
    s_rot = min(max(float(s), 0.0), 1.0)
    return Pose(Slerp([0.0, 1.0], rots)([s_rot])[0], (1 - s) * a.translation + s * b.translation)
