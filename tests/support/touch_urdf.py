"""The 3D Systems Touch's published geometry, typed here in plain numpy (no project code).

From the sawSensablePhantom URDF (``jhu-saw/sawSensablePhantom`` ``models/urdf/omni.urdf``): joint
origins (m) and fixed rotations of waist (about z), shoulder (about x) and elbow (about x); the
gimbal centre, where OpenHaptics' reported point sits, is the pitch joint's origin, 0.080 (yaw) +
0.0525 (pitch) along the lower arm's y. And OpenHaptics' reading of a docked stylus
(physical-facts.md: a Touch driver's comment).
"""
import numpy as np

URDF_WAIST_Z_M = 0.09
URDF_SHOULDER_ORIGIN_M = np.array([-0.0075, 0.0, 0.035])
URDF_ELBOW_ORIGIN_M = np.array([0.0075, 0.134, 0.0])
URDF_ELBOW_RX_RAD = -1.5
URDF_GIMBAL_ALONG_LOWER_ARM_M = 0.080 + 0.0525
# URDF base axes in {D} (OpenHaptics: x right, y up, z toward the user): the URDF's z is up and its
# y is the arm's forward at waist 0, which on a Touch points at the user; x = y × z.
URDF_TO_D = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
DOCKED_READING_MM = np.array([0.0, -65.51, -88.11])


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def gimbal_centre_D(arm_joints_rad) -> np.ndarray:
    """The gimbal centre (m) relative to the URDF base's origin, in {D} axes, for (waist, shoulder,
    elbow) in the URDF's angles."""
    w, s, e = (float(x) for x in np.asarray(arm_joints_rad, dtype=float)[:3])
    r = _rz(w)
    p = np.array([0.0, 0.0, URDF_WAIST_Z_M]) + r @ URDF_SHOULDER_ORIGIN_M
    r = r @ _rx(s)
    p = p + r @ URDF_ELBOW_ORIGIN_M
    r = r @ _rx(URDF_ELBOW_RX_RAD) @ _rx(e)
    p = p + r @ np.array([0.0, URDF_GIMBAL_ALONG_LOWER_ARM_M, 0.0])
    return URDF_TO_D @ p
