"""Forward and inverse kinematics of the 3D Systems Touch: 3 arm joints + 3 gimbal joints.

Everything is in the device frame {D} (metres): OpenHaptics axes, x right, y up, z toward the user,
origin where OpenHaptics puts it: a docked stylus reads (0, −65.51, −88.11) mm (research: a
driver's comment; the project's ``home_inkwell`` protocol vector), so ``forward(home_joints)`` is
that point with the identity rotation. The reported point is the gimbal centre (hapticalign.stylus).

Joint vector (radians), OpenHaptics order ``(waist, shoulder, elbow, yaw, pitch, roll)``:
- waist, shoulder, elbow follow the sawSensablePhantom URDF (``models/urdf/omni.urdf``): waist about
  the vertical, shoulder 0 = upper arm horizontal (positive raises it), elbow relative to the upper
  arm with the URDF's fixed −1.5 rad offset (elbow 0 = lower arm ≈ perpendicular to the upper arm).
- yaw, pitch, roll are gimbal angles whose zero is the docked (inkwell) orientation: yaw about the
  lower-arm axis, pitch about the gimbal's x, roll about the stylus axis. The URDF gives the range
  widths; where the zeros sit is assumed (docs/simulation.md).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import Pose

# sawSensablePhantom omni.urdf: upper arm 0.134 m; lower arm 0.080 (elbow→yaw) + 0.0525 (yaw→pitch).
UPPER_ARM_M = 0.134
LOWER_ARM_M = 0.080 + 0.0525
# URDF: waist joint 0.090 m above the base, shoulder 0.035 m above the waist joint.
SHOULDER_HEIGHT_M = 0.090 + 0.035
# URDF: the elbow joint origin is rotated −1.5 rad about x relative to the upper arm.
ELBOW_OFFSET_RAD = -1.5
# URDF limits (rad). Gimbal: the URDF ranges' widths, centred on our zero (assumed).
JOINT_LIMITS_RAD = np.array([
    [-0.98, 0.98],            # waist
    [0.0, 1.75],              # shoulder
    [-0.81, 1.25],            # elbow (relative to the upper arm)
    [-(8.83 - 3.92) / 2, (8.83 - 3.92) / 2],   # gimbal yaw, width 4.91
    [-0.5, 1.75],             # gimbal pitch, width 2.25 (URDF values, zero assumed at the dock)
    [-2.58, 2.58],            # gimbal roll
])
# Assumed docked arm angles: lower arm tilted back and down into the inkwell at the front of the
# base, chosen so the dock sits near the rear and 46 mm above the lowest reach, as the measured
# ranges below say.
HOME_JOINTS_RAD = np.array([0.0, 0.25, -0.80, 0.0, 0.0, 0.0])
# Measured gimbal-centre ranges of a real Touch (a driver's comment, physical-facts.md), in mm in
# that driver's frame, and the inkwell position in the same frame. Link lengths and joint limits
# alone overstate the height and depth the casing and cables allow, so these bound the reach too.
MEASURED_RANGE_MM = np.array([[-215.0, 215.0], [-112.0, 203.0], [-123.0, 95.0]])
MEASURED_INKWELL_MM = np.array([0.0, -65.51, -88.11])
# The docked gimbal centre in {D} (m): {D} is the OpenHaptics frame, whose origin is not the inkwell.
INKWELL_M = MEASURED_INKWELL_MM / 1000.0
# The same box in {D} (metres).
REACH_BOX_M = MEASURED_RANGE_MM / 1000.0
# The box users press in: the Touch's usable (force-feedback) workspace, 160 W × 120 H × 70 D mm
# (spec sheet, research), centred on the OpenHaptics origin (assumed: OpenHaptics' usable-workspace
# box is reported about its origin; unverified). Press positions are drawn inside it.
USABLE_BOX_M = np.array([[-0.080, 0.080], [-0.060, 0.060], [-0.035, 0.035]])

PUBLISHED_WORKSPACE_MM = np.array([431.0, 348.0, 165.0])  # W × H × D, paper §2.4


def _arm_point(shoulder: np.ndarray, elbow: np.ndarray) -> np.ndarray:
    """Gimbal centre in the arm plane relative to the shoulder: (forward, up) components (m)."""
    phi = shoulder + elbow + ELBOW_OFFSET_RAD  # lower-arm angle above the horizontal
    fwd = UPPER_ARM_M * np.cos(shoulder) + LOWER_ARM_M * np.cos(phi)
    up = UPPER_ARM_M * np.sin(shoulder) + LOWER_ARM_M * np.sin(phi)
    return np.stack([fwd, up], axis=-1)


_HOME_FWD_UP = _arm_point(np.array(HOME_JOINTS_RAD[1]), np.array(HOME_JOINTS_RAD[2]))
# Gimbal centre at the dock, relative to the shoulder, in {D} axes.
_HOME_FROM_SHOULDER = np.array([0.0, _HOME_FWD_UP[1], _HOME_FWD_UP[0]])
# Assumed: the table top lies 20 mm below the lowest gimbal-centre reach ({D}, m).
TABLE_Y_M = float(REACH_BOX_M[1, 0]) - 0.020
_HOME_PHI = HOME_JOINTS_RAD[1] + HOME_JOINTS_RAD[2] + ELBOW_OFFSET_RAD


# Our gimbal yaw zero in the URDF's yaw range (the middle of 3.92…8.83 rad, assumed).
_URDF_YAW_AT_ZERO = (3.92 + 8.83) / 2


def to_openhaptics_joints(joints_rad) -> np.ndarray:
    """Our joint vector(s) → OpenHaptics ``HD_CURRENT_JOINT_ANGLES`` + ``HD_CURRENT_GIMBAL_ANGLES``
    (rad), through the URDF ↔ OpenHaptics mapping of ``omni_state.cpp`` (physical-facts.md):
    waist = −j0, shoulder = j1, elbow = j2 − j1, yaw = −g0 + π, pitch = −g1 − 3π/4, roll = −g2 − π.
    Where our gimbal zeros sit in the URDF's ranges is assumed, so the gimbal values are too."""
    q = np.asarray(joints_rad, dtype=float)
    w, s, e, y, p, r = np.moveaxis(q, -1, 0)
    return np.stack([-w, s, e + s, np.pi - (y + _URDF_YAW_AT_ZERO), -p - 0.75 * np.pi, -r - np.pi], axis=-1)


def from_openhaptics_joints(oh_rad) -> np.ndarray:
    """Inverse of to_openhaptics_joints."""
    j = np.asarray(oh_rad, dtype=float)
    j0, j1, j2, g0, g1, g2 = np.moveaxis(j, -1, 0)
    yaw = np.pi - g0 - _URDF_YAW_AT_ZERO
    def wrap(a):
        return (a + np.pi) % (2 * np.pi) - np.pi

    return np.stack([-j0, j1, j2 - j1, wrap(yaw), -g1 - 0.75 * np.pi, wrap(-g2 - np.pi)], axis=-1)


def _wrap(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)


class TouchKinematics:
    """The Touch's kinematic chain; see the module docstring for the joint conventions."""

    def __init__(self) -> None:
        self.limits_rad = JOINT_LIMITS_RAD.copy()
        self.home_joints_rad = HOME_JOINTS_RAD.copy()

    # -- forward ---------------------------------------------------------------------------
    def positions(self, joints_rad: np.ndarray) -> np.ndarray:
        """Gimbal-centre positions in {D} (m), ``(N, 3)`` for joints ``(N, ≥3)``."""
        q = np.atleast_2d(np.asarray(joints_rad, dtype=float))
        fu = _arm_point(q[:, 1], q[:, 2])
        fwd, up = fu[:, 0], fu[:, 1]
        # Waist about +y: a positive angle swings the arm toward +x.
        p = np.stack([np.sin(q[:, 0]) * fwd, up, np.cos(q[:, 0]) * fwd], axis=-1)
        return p - _HOME_FROM_SHOULDER + INKWELL_M

    def rotations(self, joints_rad: np.ndarray) -> Rotation:
        """Stylus orientations R_D_P for joints ``(N, 6)``."""
        q = np.atleast_2d(np.asarray(joints_rad, dtype=float))
        phi = q[:, 1] + q[:, 2] + ELBOW_OFFSET_RAD
        waist = Rotation.from_rotvec(np.outer(q[:, 0], [0.0, 1.0, 0.0]))
        # The yaw axis follows the lower arm; tilting the arm forward (phi up) tips it about −x.
        tilt = Rotation.from_rotvec(np.outer(-(phi - _HOME_PHI), [1.0, 0.0, 0.0]))
        gimbal = Rotation.from_euler("YXZ", q[:, 3:6])
        return waist * tilt * gimbal

    def rotation_matrices(self, joints_rad: np.ndarray) -> np.ndarray:
        """``rotations`` as (N, 3, 3) matrices R_D_P, for many joint vectors at once: the same chain
        waist · tilt · gimbal (gimbal = intrinsic YXZ), its five axis rotations made by one batched
        ``Rotation.from_rotvec`` and composed as matrices (composing N scipy Rotations costs ~1 µs
        each; a 1 kHz device samples hundreds at a time)."""
        q = np.atleast_2d(np.asarray(joints_rad, dtype=float))
        n = len(q)
        phi = q[:, 1] + q[:, 2] + ELBOW_OFFSET_RAD
        angles = np.stack([q[:, 0], -(phi - _HOME_PHI), q[:, 3], q[:, 4], q[:, 5]])      # (5, N)
        axes = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
        m = Rotation.from_rotvec((angles[:, :, None] * axes[:, None, :]).reshape(5 * n, 3)).as_matrix().reshape(5, n, 3, 3)
        return m[0] @ m[1] @ m[2] @ m[3] @ m[4]

    def forward(self, joints_rad) -> Pose:
        """T_D_P (metres) for one joint vector ``(6,)``."""
        q = np.asarray(joints_rad, dtype=float).reshape(6)
        return Pose(self.rotations(q)[0], self.positions(q)[0])

    # -- inverse ---------------------------------------------------------------------------
    def inverse(self, T_D_P: Pose) -> np.ndarray | None:
        """Joint vector ``(6,)`` reaching T_D_P within the limits, or None if it is unreachable."""
        p = np.asarray(T_D_P.translation, dtype=float) - INKWELL_M + _HOME_FROM_SHOULDER
        waist = float(np.arctan2(p[0], p[2]))
        fwd = float(np.hypot(p[0], p[2]))
        up = float(p[1])
        d2 = fwd * fwd + up * up
        c = (d2 - UPPER_ARM_M**2 - LOWER_ARM_M**2) / (2 * UPPER_ARM_M * LOWER_ARM_M)
        if abs(c) > 1.0 or not self.in_reach_box(T_D_P.translation[None, :])[0]:
            return None
        for rel in (np.arccos(c), -np.arccos(c)):  # phi − shoulder, both elbow branches
            shoulder = np.arctan2(up, fwd) - np.arctan2(LOWER_ARM_M * np.sin(rel), UPPER_ARM_M + LOWER_ARM_M * np.cos(rel))
            elbow = rel - ELBOW_OFFSET_RAD
            q = np.array([waist, shoulder, elbow, 0.0, 0.0, 0.0])
            if not self._within(q[:3], self.limits_rad[:3]):
                continue
            arm = self.rotations(q)[0]
            a, b, c = (arm.inv() * T_D_P.rotation).as_euler("YXZ")
            # Euler angles have two branches; the pitch range exceeds ±π/2, so try both.
            for g in ((a, b, c), (_wrap(a + np.pi), _wrap(np.pi - b), _wrap(c + np.pi))):
                q[3:] = g
                if self._within(q, self.limits_rad):
                    return q.copy()
        return None

    @staticmethod
    def _within(q: np.ndarray, limits: np.ndarray) -> bool:
        return bool(np.all(q >= limits[:, 0] - 1e-9) and np.all(q <= limits[:, 1] + 1e-9))

    # -- sampling --------------------------------------------------------------------------
    @staticmethod
    def in_usable_box(positions_D: np.ndarray) -> np.ndarray:
        """Boolean ``(N,)``: gimbal-centre positions (m, {D}) inside the usable workspace box."""
        p = np.atleast_2d(positions_D)
        return np.all((p >= USABLE_BOX_M[:, 0]) & (p <= USABLE_BOX_M[:, 1]), axis=1)

    @staticmethod
    def in_reach_box(positions_D: np.ndarray) -> np.ndarray:
        """Boolean ``(N,)``: gimbal-centre positions (m, {D}) inside the measured reach box."""
        p = np.atleast_2d(positions_D)
        return np.all((p >= REACH_BOX_M[:, 0]) & (p <= REACH_BOX_M[:, 1]), axis=1)

    def reachable(self, joints_rad: np.ndarray) -> np.ndarray:
        """Boolean ``(N,)``: within the joint limits and inside the measured reach box."""
        q = np.atleast_2d(np.asarray(joints_rad, dtype=float))
        n = q.shape[1]
        lim = self.limits_rad[:n]
        ok = np.all((q >= lim[:, 0] - 1e-9) & (q <= lim[:, 1] + 1e-9), axis=1)
        return ok & self.in_reach_box(self.positions(q))

    def sample_joints(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``(n, 6)`` joint vectors uniform within the limits, the gimbal centre in the reach box."""
        out = np.empty((0, 6))
        lo, hi = self.limits_rad[:, 0], self.limits_rad[:, 1]
        while len(out) < n:
            q = rng.uniform(lo, hi, size=(max(2 * (n - len(out)), 64), 6))
            out = np.vstack([out, q[self.reachable(q)]])
        return out[:n]

    def workspace_extent(self, n_samples: int = 200_000, rng: np.random.Generator | None = None) -> np.ndarray:
        """Workspace size (mm) as W × H × D, measured like a spec sheet's box.

        W: the x extent of everything reachable. H: the y extent. D: the z extent through the
        middle of the workspace (the column within 1 cm of x = 0 at mid-height), because the
        reachable set curves around the waist and its full z extent is no usable depth.
        """
        rng = np.random.default_rng(0) if rng is None else rng
        p = self.positions(self.sample_joints(rng, n_samples))
        w = np.ptp(p[:, 0])
        h = np.ptp(p[:, 1])
        mid_y = 0.5 * (p[:, 1].min() + p[:, 1].max())
        column = (np.abs(p[:, 0]) < 0.01) & (np.abs(p[:, 1] - mid_y) < 0.01)
        d = np.ptp(p[column, 2]) if column.sum() > 1 else 0.0
        return 1000.0 * np.array([w, h, d])
