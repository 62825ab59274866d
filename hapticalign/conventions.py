"""World conventions at the edges: OpenXR, Unity and the internal {W} (frame contract v2).

Internal {W}: right-handed, x forward, y left, z up (ROS REP-103), metres.
OpenXR:       right-handed, x right, y up, -z forward, metres.
Unity:        left-handed,  x right, y up, +z forward, metres.

A pose crossing the edge is the pose of a frame with **physical axes of its own** in the world:
{D} has the OpenHaptics axes, {P} the stylus axes, {F} the OpenXR index-tip joint axes (−z toward
the finger tip, +y dorsal), {H} the OpenXR view axes (−z forward, +y up). Only the world side of
such a pose changes with the world convention; the child keeps its axes. So, with ``M`` the fixed
axis map of the world (``p_internal = M p_external``):

- OpenXR: ``p_internal = M p``, ``R_internal = M R``.
- Unity: Unity's OpenXR plugin and MRTK read a right-handed OpenXR pose as position (x, y, −z) and
  quaternion (−x, −y, z, w): the mirror S = diag(1, 1, −1) on the world *and* the body axes
  (``R_unity = S R_openxr S``). So ``R_internal = M_unity R_unity S``, with ``M_unity = M_openxr S``.

``R_internal = M R B`` covers both, with the body map B = I (OpenXR) or S (Unity). A Unity
GameObject placed at a Unity ``base_pose`` therefore has local axes = OpenHaptics' with z negated.
Frame contract v1 (before 2026-12) mapped rotations as ``M R Mᵀ``, which relabels the child's
axes; ``daemon.replay_report.recorded_base_pose`` still reads base_pose messages published under it.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import Pose
from hapticalign.errors import InputError

FRAME_CONTRACT_VERSION = 2

_OPENXR = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # forward = -z, left = -x, up = +y
_MIRROR_Z = np.diag([1.0, 1.0, -1.0])

# Rows: internal x (forward), y (left), z (up), expressed in the external world axes.
_AXES = {
    "internal": np.eye(3),
    "openxr": _OPENXR,
    "unity": _OPENXR @ _MIRROR_Z,  # forward = +z, left = -x, up = +y
}
# The body map B of each convention: how the convention writes a physical child frame's axes.
_BODY = {"internal": np.eye(3), "openxr": np.eye(3), "unity": _MIRROR_Z}

WORLD_CONVENTIONS = tuple(_AXES)


def _check_maps() -> None:
    """Each M must be orthonormal and M·R·B a proper rotation for every rotation R (det M · det B = +1):
    a wrong sign in a table above fails here, at import, not as a reflection inside scipy."""
    for name, m in _AXES.items():
        b = _BODY[name]
        if not np.allclose(m @ m.T, np.eye(3)) or not np.isclose(np.linalg.det(m) * np.linalg.det(b), 1.0):
            raise AssertionError(f"world convention {name!r}: axis map and body map do not make a proper rotation")


_check_maps()


def axis_map(convention: str) -> np.ndarray:
    """The matrix M with ``p_internal = M @ p_external`` for a world convention name."""
    try:
        return _AXES[convention]
    except KeyError:
        raise InputError(f"unknown world convention {convention!r}; expected one of {', '.join(WORLD_CONVENTIONS)}") from None


def body_map(convention: str) -> np.ndarray:
    """The matrix B with ``R_internal = M @ R_external @ B`` (identity, or Unity's z mirror)."""
    axis_map(convention)
    return _BODY[convention]


def position_to_internal(p, convention: str) -> np.ndarray:
    return np.asarray(p, dtype=float) @ axis_map(convention).T


def position_from_internal(p, convention: str) -> np.ndarray:
    return np.asarray(p, dtype=float) @ axis_map(convention)


def orientation_to_internal(r: Rotation, convention: str) -> Rotation:
    """R_W_X of a physical frame X (one or many) given in ``convention`` -> internal {W}: M R B."""
    m, b = axis_map(convention), body_map(convention)
    return Rotation.from_matrix(m @ r.as_matrix() @ b)


def orientation_from_internal(r: Rotation, convention: str) -> Rotation:
    """Internal R_W_X of a physical frame X -> the rotation ``convention`` writes for it: Mᵀ R Bᵀ."""
    m, b = axis_map(convention), body_map(convention)
    return Rotation.from_matrix(m.T @ r.as_matrix() @ b.T)


def quat_to_internal(q_xyzw, convention: str) -> np.ndarray:
    return orientation_to_internal(Rotation.from_quat(q_xyzw), convention).as_quat()


def quat_from_internal(q_xyzw, convention: str) -> np.ndarray:
    return orientation_from_internal(Rotation.from_quat(q_xyzw), convention).as_quat()


def world_pose_to_internal(pose: Pose, convention: str) -> Pose:
    """T_W_X (X a physical frame: {D}, {P}, {F}, {H}) from an external convention to internal {W}."""
    return Pose(orientation_to_internal(pose.rotation, convention), position_to_internal(pose.translation, convention))


def world_pose_from_internal(pose: Pose, convention: str) -> Pose:
    """Internal T_W_X -> the pose ``convention`` writes for it (only the world side changes)."""
    return Pose(orientation_from_internal(pose.rotation, convention), position_from_internal(pose.translation, convention))


def world_covariance_from_internal(cov6: np.ndarray, convention: str) -> np.ndarray:
    """Map a 6×6 (δθ, δt) covariance expressed in internal {W} axes into the external axes.

    The rotation error is left-multiplied (``R = exp([δθ]×) R̂``), so it lives on the world side
    only: δθ_ext = det(M)·Mᵀ δθ (an axial vector picks up det M under Unity's mirror), δt_ext = Mᵀ δt.
    """
    m = axis_map(convention)
    big = np.zeros((6, 6))
    big[:3, :3] = m.T * np.linalg.det(m)
    big[3:, 3:] = m.T
    return big @ cov6 @ big.T


def axis_std_from_internal(std3, convention: str) -> np.ndarray:
    """Per-axis σ (position, or world-side rotation error) re-labelled to the external axes."""
    return np.abs(axis_map(convention).T) @ np.asarray(std3, dtype=float)
