"""How an XR runtime writes the simulated scene's poses: OpenXR, and Unity by its mirror.

Written from the outside world's definitions (``../shared/research/physical-facts.md``, "Frame
contracts"), not from the daemon's input conversion, so the two can disagree when one is wrong.

The scene's own world is right-handed: x forward (the user's initial gaze), y left, z up. An
OpenXR reference space for the same user has +x to the user's right, +y up and +z toward the
user's back (its −z is forward). A point's OpenXR coordinates are its components along those three
directions. A frame with physical axes of its own (the Touch base {D}, the stylus {P}, the
index-tip joint {F}, the view {H}) keeps them: the columns of its OpenXR rotation matrix are its
own axes written in OpenXR coordinates.

Unity (left-handed: x right, y up, z forward) reads an OpenXR pose as position (x, y, −z) and
quaternion (−x, −y, z, w): Unity's OpenXR plugin and MRTK mirror z on the world and the body axes.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import Pose
from hapticalign.errors import InputError

# The OpenXR axes written in the scene's axes (x forward, y left, z up).
OPENXR_RIGHT = np.array([0.0, -1.0, 0.0])
OPENXR_UP = np.array([0.0, 0.0, 1.0])
OPENXR_BACK = np.array([-1.0, 0.0, 0.0])
_SCENE_TO_OPENXR = np.vstack([OPENXR_RIGHT, OPENXR_UP, OPENXR_BACK])

APP_CONVENTIONS = ("openxr", "unity", "internal")


def openxr_position(p_scene) -> np.ndarray:
    """A point (or N points) of the scene (m) in OpenXR coordinates."""
    return np.asarray(p_scene, dtype=float) @ _SCENE_TO_OPENXR.T


def openxr_rotation(R_scene_X: Rotation) -> Rotation:
    """The rotation an OpenXR runtime reports for frame X: X's axes in OpenXR coordinates."""
    return Rotation.from_matrix(_SCENE_TO_OPENXR @ R_scene_X.as_matrix())


def unity_from_openxr(position, quat_xyzw) -> tuple[list, list]:
    """Unity's reading of an OpenXR pose: position (x, y, −z), quaternion (−x, −y, z, w)."""
    x, y, z = (float(v) for v in position)
    qx, qy, qz, qw = (float(v) for v in quat_xyzw)
    return [x, y, -z], [-qx, -qy, qz, qw]


def check_convention(convention: str) -> str:
    if convention not in APP_CONVENTIONS:
        raise InputError(f"unknown world convention {convention!r}; expected one of {', '.join(APP_CONVENTIONS)}")
    return convention


def app_position(p_scene, convention: str) -> list:
    """A scene point (m) as an app in ``convention`` sends it."""
    if check_convention(convention) == "internal":
        return np.asarray(p_scene, dtype=float).tolist()
    pos = openxr_position(p_scene)
    return (pos if convention == "openxr" else pos * np.array([1.0, 1.0, -1.0])).tolist()


def app_pose(pose_scene: Pose, convention: str) -> tuple[list, list]:
    """(position, quaternion x, y, z, w) of a scene pose as an app in ``convention`` sends it."""
    if check_convention(convention) == "internal":
        return pose_scene.translation.tolist(), pose_scene.quat_xyzw.tolist()
    pos = openxr_position(pose_scene.translation).tolist()
    quat = openxr_rotation(pose_scene.rotation).as_quat().tolist()
    return (pos, quat) if convention == "openxr" else unity_from_openxr(pos, quat)


def app_poses(positions_scene, rotations_scene: Rotation, convention: str) -> tuple[list, list]:
    """``app_pose`` of N scene poses at once (positions (N, 3), N rotations): lists of positions
    and of quaternions (x, y, z, w), as an app in ``convention`` sends them."""
    if check_convention(convention) == "internal":
        return np.asarray(positions_scene, dtype=float).tolist(), rotations_scene.as_quat().tolist()
    pos = openxr_position(positions_scene)
    quat = Rotation.from_matrix(_SCENE_TO_OPENXR @ rotations_scene.as_matrix()).as_quat()
    if convention == "unity":
        pos, quat = pos * np.array([1.0, 1.0, -1.0]), quat * np.array([-1.0, -1.0, 1.0, 1.0])
    return pos.tolist(), quat.tolist()

