"""World conventions at the edges: OpenXR, Unity and the internal {W}.

Internal {W}: right-handed, x forward, y left, z up (ROS REP-103), metres.
OpenXR:       right-handed, x right, y up, -z forward, metres.
Unity:        left-handed,  x right, y up, +z forward, metres.

Each convention is a fixed 3×3 axis map ``M`` with ``p_internal = M @ p_external``. Rotations map
as ``R_internal = M R_external Mᵀ``, which stays a proper rotation also for Unity's mirror
(det M = −1), so one formula serves both.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import Pose
from hapticalign.errors import InputError

# Rows: internal x (forward), y (left), z (up), expressed in the external axes.
_AXES = {
    "internal": np.eye(3),
    # forward = -z, left = -x, up = +y
    "openxr": np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
    # forward = +z, left = -x, up = +y
    "unity": np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
}

WORLD_CONVENTIONS = tuple(_AXES)


def axis_map(convention: str) -> np.ndarray:
    """The matrix M with ``p_internal = M @ p_external`` for a world convention name."""
    try:
        return _AXES[convention]
    except KeyError:
        raise InputError(f"unknown world convention {convention!r}; expected one of {', '.join(WORLD_CONVENTIONS)}") from None


def position_to_internal(p, convention: str) -> np.ndarray:
    return np.asarray(p, dtype=float) @ axis_map(convention).T


def position_from_internal(p, convention: str) -> np.ndarray:
    return np.asarray(p, dtype=float) @ axis_map(convention)


def rotation_to_internal(r: Rotation, convention: str) -> Rotation:
    m = axis_map(convention)
    return Rotation.from_matrix(m @ r.as_matrix() @ m.T)


def rotation_from_internal(r: Rotation, convention: str) -> Rotation:
    m = axis_map(convention)
    return Rotation.from_matrix(m.T @ r.as_matrix() @ m)


def quat_to_internal(q_xyzw, convention: str) -> np.ndarray:
    return rotation_to_internal(Rotation.from_quat(q_xyzw), convention).as_quat()


def quat_from_internal(q_xyzw, convention: str) -> np.ndarray:
    return rotation_from_internal(Rotation.from_quat(q_xyzw), convention).as_quat()


def world_pose_to_internal(pose: Pose, convention: str) -> Pose:
    """A pose whose parent frame is the world (e.g. T_W_D, T_W_H) from an external convention."""
    return Pose(rotation_to_internal(pose.rotation, convention), position_to_internal(pose.translation, convention))


def world_pose_from_internal(pose: Pose, convention: str) -> Pose:
    return Pose(rotation_from_internal(pose.rotation, convention), position_from_internal(pose.translation, convention))


def world_covariance_from_internal(cov6: np.ndarray, convention: str) -> np.ndarray:
    """Map a 6×6 (δθ, δt) covariance expressed in internal {W} axes into the external axes.

    Unity's mirror flips the sense of rotation vectors (axial vectors pick up det M), which does
    not change variances, so one block-diagonal map serves.
    """
    m = axis_map(convention)
    big = np.zeros((6, 6))
    big[:3, :3] = m.T * np.linalg.det(m)
    big[3:, 3:] = m.T
    return big @ cov6 @ big.T


def axis_std_from_internal(std3, convention: str) -> np.ndarray:
    """Per-axis σ (position or rotation) re-labelled to the external axes (absolute values)."""
    return np.abs(axis_map(convention).T) @ np.asarray(std3, dtype=float)
