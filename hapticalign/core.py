"""Shared types every part imports: poses, presses, stylus states, estimates.

Frames (paper §2.1): {W} world, {H} HMD, {F} fingertip, {P} stylus/pen, {D} device base (the
frame the Touch reports the stylus pose in), {Q} QR code. ``T_a_b`` is the pose of frame b in
frame a: ``T_a_b.apply(p_b) == p_a``.

Internal convention: SI units (metres, seconds, radians unless a name says ``_deg``), right-handed
frames, quaternions as (x, y, z, w), timestamps as int64 nanoseconds. {W} internal is right-handed
z-up, x forward, y left (ROS REP-103); {D} keeps the OpenHaptics axes (x right, y up, z toward the
user, origin at the OpenHaptics origin: a docked stylus reads about (0, −65.5, −88.1) mm) in metres. Conversions from millimetres, Unity or OpenXR happen at the
edges only (``hapticalign.conventions``, the drivers).
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.errors import InputError

# Anything farther than this from the world origin (m) is not a tabletop haptic setup; it is a unit
# error (millimetres passed as metres) or garbage.
ABSURD_WORLD_M = 100.0
# The Touch's reach from its inkwell is well under a metre.
ABSURD_DEVICE_M = 1.5
# Quaternions further than this from unit norm are rejected rather than silently normalised.
QUAT_NORM_TOLERANCE = 1e-3
# Fewest presses that determine a 6-DOF pose (paper §2.2).
MIN_PRESSES = 6


def _numbers_only(value, name: str, expected: str) -> None:
    """JSON strings and booleans are not numbers, even where numpy would coerce them."""
    if isinstance(value, (str, bytes, bool)):
        raise InputError(f"{name}: expected {expected}, got {value!r}")
    if isinstance(value, (list, tuple)):
        for item in value:
            if isinstance(item, bool) or not isinstance(item, numbers.Real):
                raise InputError(f"{name}: expected {expected}, got {value!r}")


def as_vector3(value, name: str, *, limit_m: float | None = None) -> np.ndarray:
    """Validate a 3-vector (finite, right length, not absurd) and return it as float64."""
    _numbers_only(value, name, "3 numbers")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):   # OverflowError: a JSON integer beyond any float
        raise InputError(f"{name}: expected 3 numbers, got {value!r}") from None
    if arr.shape != (3,):
        raise InputError(f"{name}: expected 3 numbers, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: contains NaN or inf: {arr.tolist()}")
    if limit_m is not None and float(np.linalg.norm(arr)) > limit_m:
        raise InputError(
            f"{name}: {np.linalg.norm(arr):.3g} m from the origin is absurd (limit {limit_m} m); "
            "millimetres given as metres?"
        )
    return arr


def as_quaternion(value, name: str) -> Rotation:
    """Validate a unit quaternion (x, y, z, w) and return it as a Rotation."""
    _numbers_only(value, name, "4 numbers (x, y, z, w)")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):   # OverflowError: a JSON integer beyond any float
        raise InputError(f"{name}: expected 4 numbers (x, y, z, w), got {value!r}") from None
    if arr.shape != (4,):
        raise InputError(f"{name}: expected 4 numbers (x, y, z, w), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: contains NaN or inf: {arr.tolist()}")
    norm = float(np.linalg.norm(arr))
    if abs(norm - 1.0) > QUAT_NORM_TOLERANCE:
        raise InputError(f"{name}: quaternion norm {norm:.6g} is not 1 (x, y, z, w expected)")
    return Rotation.from_quat(arr)


@dataclass(frozen=True)
class Pose:
    """A rigid transform ``T_a_b``: pose of frame b in frame a (translation in metres)."""

    rotation: Rotation
    translation: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "translation", np.asarray(self.translation, dtype=float).reshape(3))

    @classmethod
    def identity(cls) -> "Pose":
        return cls(Rotation.identity(), np.zeros(3))

    @classmethod
    def from_quat(cls, translation: Sequence[float], quat_xyzw: Sequence[float]) -> "Pose":
        return cls(Rotation.from_quat(np.asarray(quat_xyzw, dtype=float)), np.asarray(translation, dtype=float))

    @classmethod
    def from_matrix(cls, matrix: np.ndarray) -> "Pose":
        m = np.asarray(matrix, dtype=float)
        return cls(Rotation.from_matrix(m[:3, :3]), m[:3, 3])

    @property
    def quat_xyzw(self) -> np.ndarray:
        return self.rotation.as_quat()

    def as_matrix(self) -> np.ndarray:
        m = np.eye(4)
        m[:3, :3] = self.rotation.as_matrix()
        m[:3, 3] = self.translation
        return m

    def apply(self, points_b: np.ndarray) -> np.ndarray:
        """Map points given in frame b into frame a (``(3,)`` or ``(N, 3)``)."""
        return self.rotation.apply(points_b) + self.translation

    def inverse(self) -> "Pose":
        inv = self.rotation.inv()
        return Pose(inv, -inv.apply(self.translation))

    def __matmul__(self, other: "Pose") -> "Pose":
        """``T_a_b @ T_b_c == T_a_c``."""
        return Pose(self.rotation * other.rotation, self.rotation.apply(other.translation) + self.translation)

    def to_json(self) -> dict:
        return {"position": self.translation.tolist(), "orientation": self.quat_xyzw.tolist()}


def pose_error(estimate: Pose, truth: Pose) -> tuple[np.ndarray, float]:
    """Position error vector (m, estimate − truth, in the parent frame) and geodesic angle (deg)."""
    dpos = estimate.translation - truth.translation
    angle = float(np.degrees((truth.rotation.inv() * estimate.rotation).magnitude()))
    return dpos, angle


@dataclass(frozen=True)
class Press:
    """One button press: what the headset and the device saw at that instant.

    ``hmd_position`` and ``fingertip_position`` are in {W} (m); ``fingertip_orientation`` is
    R_W_F when the hand tracker gives it (None otherwise); ``pen_position`` / ``pen_orientation``
    are the stylus pose T_D_P (m, quaternion x, y, z, w). Times are int64 ns: ``device_time_ns``
    from the device clock, ``host_time_ns`` from the host's monotonic clock (0 when unknown).
    """

    hmd_position: np.ndarray
    fingertip_position: np.ndarray
    pen_position: np.ndarray
    pen_orientation: Rotation
    fingertip_orientation: Rotation | None = None
    device_time_ns: int = 0
    host_time_ns: int = 0

    @property
    def T_D_P(self) -> Pose:
        return Pose(self.pen_orientation, self.pen_position)

    def to_json(self) -> dict:
        out = {
            "hmd_position": np.asarray(self.hmd_position).tolist(),
            "fingertip_position": np.asarray(self.fingertip_position).tolist(),
            "pen_position": np.asarray(self.pen_position).tolist(),
            "pen_orientation": self.pen_orientation.as_quat().tolist(),
        }
        if self.fingertip_orientation is not None:
            out["fingertip_orientation"] = self.fingertip_orientation.as_quat().tolist()
        return out


PRESS_FIELDS = ("hmd_position", "fingertip_position", "pen_position", "pen_orientation")


def press_from_json(obj, index: int) -> Press:
    """Build a validated Press from a JSON-like dict (internal convention); errors name the press and field."""
    where = f"press {index}"
    if not isinstance(obj, dict):
        raise InputError(f"{where}: expected an object, got {type(obj).__name__}")
    missing = [k for k in PRESS_FIELDS if k not in obj]
    if missing:
        raise InputError(f"{where}: missing field(s) {', '.join(missing)}")
    fo = obj.get("fingertip_orientation")
    return Press(
        hmd_position=as_vector3(obj["hmd_position"], f"{where}.hmd_position", limit_m=ABSURD_WORLD_M),
        fingertip_position=as_vector3(obj["fingertip_position"], f"{where}.fingertip_position", limit_m=ABSURD_WORLD_M),
        pen_position=as_vector3(obj["pen_position"], f"{where}.pen_position", limit_m=ABSURD_DEVICE_M),
        pen_orientation=as_quaternion(obj["pen_orientation"], f"{where}.pen_orientation"),
        fingertip_orientation=None if fo is None else as_quaternion(fo, f"{where}.fingertip_orientation"),
    )


def check_presses(presses: Sequence[Press], minimum: int = MIN_PRESSES) -> None:
    """Raise InputError unless there are enough presses with finite values."""
    if len(presses) < minimum:
        raise InputError(f"too few presses: {len(presses)} given, at least {minimum} needed")
    for i, p in enumerate(presses):
        for name in ("hmd_position", "fingertip_position", "pen_position"):
            v = np.asarray(getattr(p, name), dtype=float)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise InputError(f"press {i + 1}.{name}: not 3 finite numbers: {v.tolist()}")


@dataclass(frozen=True)
class StylusState:
    """The stylus at one device sample: T_D_P in metres / quaternion (x, y, z, w).

    ``buttons`` is a bitmask (bit 0 = button 1 / grey, bit 1 = button 2 / white). ``joints_rad``
    (3 arm + 3 gimbal, OpenHaptics order) is None when the device does not send them.
    """

    device_time_ns: int
    host_time_ns: int
    position: np.ndarray
    orientation: Rotation
    buttons: int = 0
    flags: int = 0
    sequence: int = 0
    joints_rad: np.ndarray | None = None

    @property
    def T_D_P(self) -> Pose:
        return Pose(self.orientation, self.position)


@dataclass(frozen=True)
class WorldSample:
    """One HMD or fingertip sample in internal {W} (m); times int64 ns.

    ``source_time_ns`` is the sender's ``t_ns`` on its own clock; ``host_time_ns`` is host
    CLOCK_MONOTONIC on arrival. ``orientation`` is R_W_H / R_W_F (None when not sent).
    """

    source_time_ns: int
    host_time_ns: int
    position: np.ndarray
    orientation: Rotation | None
    tracked: bool = True
    confidence: float | None = None
    seq: int | None = None
    world_id: str | None = None   # HMD only: the XR app's world (anchor or session id), when sent

    def to_json(self) -> dict:
        """The recorded ``/xr/*`` message (schema hapticalign.XrSample)."""
        out = {
            "source_time_ns": int(self.source_time_ns),
            "host_time_ns": int(self.host_time_ns),
            "position": self.position.tolist(),
            "tracked": bool(self.tracked),
        }
        q = getattr(self, "quat_xyzw", None)
        if q is not None:
            out["orientation"] = list(q)
        elif self.orientation is not None:
            out["orientation"] = self.orientation.as_quat().tolist()
        if self.confidence is not None:
            out["confidence"] = float(self.confidence)
        if self.seq is not None:
            out["seq"] = int(self.seq)
        if self.world_id is not None:
            out["world_id"] = str(self.world_id)
        return out


@dataclass
class Estimate:
    """An estimated T_W_D with its uncertainty, as every estimator returns it.

    ``covariance`` is 6×6 over (δθ_x, δθ_y, δθ_z [rad, left-multiplied rotation error in {W}],
    δt_x, δt_y, δt_z [m]); ``position_std_m`` and ``rotation_std_deg`` are its marginal σ per axis
    of {W}. ``residuals_m`` has one entry per press (NaN where it was dropped as an outlier).
    """

    pose: Pose
    method: str
    position_std_m: np.ndarray
    rotation_std_deg: np.ndarray
    covariance: np.ndarray | None = None
    residuals_m: np.ndarray | None = None
    outliers: list[int] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    extras: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        def clean(x):
            return None if x is None or (isinstance(x, float) and math.isnan(x)) else x

        out = {
            **self.pose.to_json(),
            "method": self.method,
            "position_std_m": np.asarray(self.position_std_m, dtype=float).tolist(),
            "rotation_std_deg": np.asarray(self.rotation_std_deg, dtype=float).tolist(),
            "outliers": [int(i) for i in self.outliers],
            "warnings": list(self.warnings),
        }
        if self.residuals_m is not None:
            out["residuals_m"] = [clean(float(r)) for r in np.asarray(self.residuals_m, dtype=float)]
        out.update(self.extras)
        return out


@dataclass
class CollectionSamples:
    """A collection session (paper §2.3) as periodic samples, N of them, as the devices report them:
    what the dataset builder needs, whether simulated or read from a recording.

    ``time_ns`` int64; ``hmd_W`` (N, 3) m and ``hmd_quat_W`` (N, 4) R_W_H; ``fingertip_W`` (N, 3) m
    and ``fingertip_quat_W`` (N, 4) R_W_F, NaN where ``tracked`` is False; ``pen_position_D``
    (N, 3) m and ``pen_quat_D`` (N, 4): T_D_P. ``truth`` is T_W_D, ``truth_qr`` T_W_D as the QR code
    measured it (the label a lab has).
    """

    time_ns: np.ndarray
    hmd_W: np.ndarray
    hmd_quat_W: np.ndarray
    fingertip_W: np.ndarray
    fingertip_quat_W: np.ndarray
    pen_position_D: np.ndarray
    pen_quat_D: np.ndarray
    tracked: np.ndarray
    truth: Pose
    truth_qr: Pose

    def __len__(self) -> int:
        return len(self.time_ns)
