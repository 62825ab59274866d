"""Incoming zenoh payloads: size cap, strict JSON, schema check, finite values, world convention -> internal.

Every rejection is a PayloadError (an InputError) carrying ``reason``, one of REASONS, so the daemon
can count malformed input per reason and per key in its status without stopping.
Outgoing messages are built here too so the schemas and the converters sit in one place.
"""
from __future__ import annotations

import json
import math
from functools import lru_cache

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign import conventions, schemas
from hapticalign.core import ABSURD_WORLD_M, QUAT_NORM_TOLERANCE, Estimate, Pose, WorldSample, as_quaternion, as_vector3
from hapticalign.errors import InputError

# clock: stamped ahead of the stream's clock, late: behind it by more than any useful delay (both
# daemon/core/clock_guard.py; late is also what a transport stall of over a second looks like); range: a position
# no workspace has (daemon/wire/plausible.py); rate: beyond the per-key budget (daemon/wire/ingest.py).
REASONS = ("too_large", "not_json", "non_finite", "schema", "value", "clock", "late", "range", "rate")
INT64_MAX = 2**63 - 1
JSON_ENCODING = "application/json"


class PayloadError(InputError):
    """An incoming payload that was not used; ``reason`` is one of REASONS."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


def schema(name: str) -> dict:
    """The published JSON Schema ``hapticalign/schemas/<name>.json`` as a dict."""
    return schemas.load(name)


@lru_cache(maxsize=None)
def _validator(name: str):
    import jsonschema

    cls = jsonschema.validators.validator_for(schema(name))
    return cls(schema(name))


def _reject_constant(token: str):
    raise PayloadError("non_finite", f"{token} is not a number JSON allows")


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise PayloadError("non_finite", f"number {text[:40]} overflows to infinity")
    return value


def decode(payload: bytes, schema_name: str, *, max_bytes: int) -> dict:
    """Size cap, strict JSON (no NaN / Infinity), then the named schema; PayloadError otherwise."""
    if len(payload) > max_bytes:
        raise PayloadError("too_large", f"payload of {len(payload)} bytes exceeds the {max_bytes}-byte cap")
    try:
        text = bytes(payload).decode("utf-8")
        obj = json.loads(text, parse_constant=_reject_constant, parse_float=_finite_float)
    except PayloadError:
        raise
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise PayloadError("not_json", f"not JSON: {exc}") from None
    except (ValueError, OverflowError, MemoryError) as exc:
        # int() of a number with more digits than sys.get_int_max_str_digits() (4300): a ValueError
        # that is no JSONDecodeError. Anything else json cannot decode is refused the same way.
        raise PayloadError("not_json", f"not JSON this daemon decodes: {str(exc)[:160]}") from None
    fast = _FAST_CHECKS.get(schema_name)
    if fast is not None and fast(obj):
        return obj
    errors = sorted(_validator(schema_name).iter_errors(obj), key=lambda e: list(e.absolute_path))
    if errors:
        e = errors[0]
        where = "/".join(str(p) for p in e.absolute_path) or "(top level)"
        raise PayloadError("schema", f"does not match schema {schema_name}: at {where}: {e.message[:200]}")
    return obj


# Hand-written equivalents of the hmd and fingertip JSON Schemas (which stay the contract and the
# documentation): jsonschema costs ~100 µs per sample, these a few µs. They only say "valid";
# anything else goes through jsonschema, so a rejection carries jsonschema's own message.
# tests/daemon/wire/test_daemon_payloads_fast.py holds them to the schemas on good and bad payloads.
def _is_number(v) -> bool:
    return type(v) is int or type(v) is float          # JSON numbers; a bool is not one


def _is_integer(v) -> bool:
    return type(v) is int or (type(v) is float and v.is_integer())


def _numbers(v, n: int) -> bool:
    return type(v) is list and len(v) == n and all(type(x) is int or type(x) is float for x in v)


def _stamp(v) -> bool:
    """An integer in [0, INT64_MAX] (``t_ns``, ``seq``)."""
    return _is_integer(v) and 0 <= v <= INT64_MAX


def _optional_common(o: dict) -> bool:
    seq = o.get("seq")
    if seq is not None or "seq" in o:
        if not _stamp(seq):
            return False
    return "sim" not in o or type(o["sim"]) is bool


_HMD_KEYS = frozenset(("t_ns", "position", "orientation", "seq", "sim", "world_id"))
_FINGERTIP_KEYS = frozenset(("t_ns", "position", "orientation", "tracked", "confidence", "seq", "sim",
                             "radius_m", "hand", "joint"))
_HANDS = frozenset(("left", "right"))
INDEX_TIP_JOINT_NAMES = frozenset(("index_tip", "XR_HAND_JOINT_INDEX_TIP_EXT", "IndexTip"))
INDEX_TIP_JOINT_ID = 10  # XR_HAND_JOINT_INDEX_TIP_EXT in XrHandJointEXT (XR_EXT_hand_tracking)


def _hmd_valid(o) -> bool:
    """True only where schemas/hmd.json accepts ``o``."""
    return (type(o) is dict and _HMD_KEYS.issuperset(o) and "t_ns" in o and "position" in o and "orientation" in o
            and _stamp(o["t_ns"]) and _numbers(o["position"], 3) and _numbers(o["orientation"], 4)
            and _optional_common(o) and ("world_id" not in o or (type(o["world_id"]) is str and 1 <= len(o["world_id"]) <= 200)))


def _fingertip_valid(o) -> bool:
    """True only where schemas/fingertip.json accepts ``o``."""
    if not (type(o) is dict and _FINGERTIP_KEYS.issuperset(o) and "t_ns" in o and "tracked" in o
            and _stamp(o["t_ns"]) and type(o["tracked"]) is bool and _optional_common(o)):
        return False
    if "position" in o:
        if not _numbers(o["position"], 3):
            return False
    elif o["tracked"]:
        return False
    if "orientation" in o and not _numbers(o["orientation"], 4):
        return False
    if "confidence" in o:
        c = o["confidence"]
        if not (_is_number(c) and 0 <= c <= 1):
            return False
    if "radius_m" in o and not (_is_number(o["radius_m"]) and 0 <= o["radius_m"] <= 0.05):
        return False
    if "hand" in o and o["hand"] not in _HANDS:
        return False
    if "joint" in o:
        j = o["joint"]
        if not ((type(j) is str and j in INDEX_TIP_JOINT_NAMES) or (type(j) is int and j == INDEX_TIP_JOINT_ID)):
            return False
    return True


_FAST_CHECKS = {"hmd": _hmd_valid, "fingertip": _fingertip_valid}


def _plain_numbers(value, n: int) -> bool:
    """A list of ``n`` JSON numbers (no bool) that fit a float: the fast paths' precondition."""
    if type(value) is not list or len(value) != n:
        return False
    for v in value:
        if type(v) is float:
            continue
        if type(v) is not int or not -2**1023 < v < 2**1023:
            return False
    return True


def _world_position(value, name: str, convention: str) -> np.ndarray:
    """``value`` (3 JSON numbers, m, in ``convention``) in internal {W}. The checks of ``as_vector3``
    in plain Python for the common case; anything doubtful goes through it, for its message."""
    if _plain_numbers(value, 3):
        x, y, z = float(value[0]), float(value[1]), float(value[2])
        n2 = x * x + y * y + z * z     # a product overflows to inf, where ** 2 would raise
        if math.isfinite(n2) and n2 <= ABSURD_WORLD_M * ABSURD_WORLD_M:
            return conventions.position_to_internal(value, convention)
    return conventions.position_to_internal(as_vector3(value, name, limit_m=ABSURD_WORLD_M), convention)


# The OpenXR axis map M as a Rotation: the world side of both external conventions.
_OPENXR_WORLD = Rotation.from_matrix(conventions.axis_map("openxr"))


def _to_internal(r: Rotation, convention: str) -> Rotation:
    """Orientation(s) of a physical frame given in ``convention`` -> internal {W}: M R B (one or
    many at once), as rotation products: OpenXR M·R; Unity M_openxr·(S R S), where S R S is the
    quaternion (−x, −y, z, w). The same map as ``conventions.orientation_to_internal``, 3x cheaper."""
    if convention == "internal":
        return r
    if convention == "unity":
        r = Rotation.from_quat(r.as_quat() * np.array([-1.0, -1.0, 1.0, 1.0]))
    elif convention != "openxr":
        conventions.axis_map(convention)   # InputError naming the unknown convention
    return _OPENXR_WORLD * r


def _checked_quaternion(value, name: str) -> tuple:
    """``value`` (4 JSON numbers, x, y, z, w) once it is known to be a unit quaternion; the checks
    of ``as_quaternion`` without building a Rotation, which waits until someone needs it. Anything
    doubtful goes through ``as_quaternion`` itself, so a rejection carries its message."""
    if _plain_numbers(value, 4):
        q = tuple(float(v) for v in value)
        n2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]
        if math.isfinite(n2) and abs(math.sqrt(n2) - 1.0) <= QUAT_NORM_TOLERANCE:
            return q
    return tuple(as_quaternion(value, name).as_quat().tolist())


class ParsedWorldSample(WorldSample):
    """A WorldSample whose ``orientation`` Rotation is built from the quaternion as received on first
    access (``_to_internal``, M R B): scipy Rotations cost more than the rest of
    parsing together, and most samples are only buffered and recorded (``fill_world_quats``
    converts a recorded batch in one call). Behaves as a WorldSample everywhere. Measured
    (``timeit`` of ``parse_hmd``, 2026-12-19 23:33 UTC, load 4.8): 18.7 µs a sample lazy, 71 µs with
    the Rotation built at once; at the per-key budget of a flood (1,000/s on each of two keys) that
    is 4 % of a core against 14 %."""

    def __init__(self, source_time_ns, host_time_ns, position, received_quat=None, convention="internal",
                 tracked=True, confidence=None, seq=None, world_id=None) -> None:
        self.__dict__.update(source_time_ns=source_time_ns, host_time_ns=host_time_ns, position=position,
                             _orientation=None, _received_quat=received_quat, _convention=convention,
                             tracked=tracked, confidence=confidence, seq=seq, world_id=world_id)

    @property
    def orientation(self) -> Rotation | None:
        r = self._orientation
        if r is None and self._received_quat is not None:
            r = _to_internal(Rotation.from_quat(self._received_quat), self._convention)
            self.__dict__["_orientation"] = r
        return r

    @property
    def quat_xyzw(self) -> tuple | None:
        """The internal orientation as (x, y, z, w) Python floats (``orientation.as_quat()``), kept once computed."""
        q = self.__dict__.get("_quat")
        if q is None and self._received_quat is not None:
            q = tuple(self.orientation.as_quat().tolist())
            self.__dict__["_quat"] = q
        return q


def fill_world_quats(samples) -> None:
    """Give many parsed samples their ``quat_xyzw`` with one scipy conversion per convention (the
    recorder's path); the numbers are each sample's own ``orientation.as_quat()``."""
    todo: dict[str, list] = {}
    for s in samples:
        if type(s) is ParsedWorldSample and s._received_quat is not None and "_quat" not in s.__dict__ \
                and s._orientation is None:
            todo.setdefault(s._convention, []).append(s)
    for convention, group in todo.items():
        quats = _to_internal(Rotation.from_quat([s._received_quat for s in group]), convention).as_quat().tolist()
        for s, q in zip(group, quats):
            s.__dict__["_quat"] = tuple(q)


def parse_hmd(payload: bytes, *, convention: str, host_time_ns: int, max_bytes: int, schema_name: str = "hmd") -> WorldSample:
    """``<prefix>/xr/hmd`` -> WorldSample in internal {W}."""
    obj = decode(payload, schema_name, max_bytes=max_bytes)
    try:
        return ParsedWorldSample(
            int(obj["t_ns"]), int(host_time_ns), _world_position(obj["position"], "position", convention),
            _checked_quaternion(obj["orientation"], "orientation"), convention, seq=obj.get("seq"),
            world_id=obj.get("world_id"))
    except PayloadError:
        raise
    except InputError as exc:
        raise PayloadError("value", str(exc)) from None


def parse_fingertip(payload: bytes, *, convention: str, host_time_ns: int, max_bytes: int) -> WorldSample:
    """``<prefix>/xr/fingertip`` -> WorldSample in internal {W}; position is checked even when untracked."""
    obj = decode(payload, "fingertip", max_bytes=max_bytes)
    try:
        ori = obj.get("orientation")
        return ParsedWorldSample(
            int(obj["t_ns"]), int(host_time_ns),
            np.zeros(3) if "position" not in obj else _world_position(obj["position"], "position", convention),
            None if ori is None else _checked_quaternion(ori, "orientation"), convention,
            tracked=bool(obj["tracked"]), confidence=None if obj.get("confidence") is None else float(obj["confidence"]),
            seq=obj.get("seq"))
    except PayloadError:
        raise
    except InputError as exc:
        raise PayloadError("value", str(exc)) from None


def parse_command(payload: bytes | None, *, max_bytes: int) -> dict:
    """Optional payload of a ``cmd/*`` query; empty means {}."""
    if not payload:
        return {}
    return decode(payload, "command", max_bytes=max_bytes)


def encode(obj: dict) -> bytes:
    """Outgoing JSON: compact, and NaN refused (the schemas promise finite numbers or null)."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode("utf-8")


def _clean_list(values) -> list:
    return [None if not math.isfinite(float(v)) else float(v) for v in np.asarray(values, dtype=float).ravel()]


def base_pose_message(est: Estimate, *, convention: str, station: str, session_id: str, n_presses: int, final: bool,
                      t_ns: int, unix_time_ns: int, model_sha256: str | None) -> dict:
    """The ``<prefix>/base_pose`` message (schema base_pose) for an internal-{W} Estimate."""
    pose = conventions.world_pose_from_internal(est.pose, convention)
    msg = {
        "t_ns": int(t_ns),
        "unix_time_ns": int(unix_time_ns),
        "station": station,
        "session_id": session_id,
        "convention": convention,
        "frame_contract": conventions.FRAME_CONTRACT_VERSION,
        "position": pose.translation.tolist(),
        "orientation": pose.quat_xyzw.tolist(),
        "position_std_m": _clean_list(conventions.axis_std_from_internal(est.position_std_m, convention)),
        "rotation_std_deg": _clean_list(conventions.axis_std_from_internal(est.rotation_std_deg, convention)),
        "method": est.method,
        "model_sha256": model_sha256,
        "n_presses": int(n_presses),
        "outliers": [int(i) for i in est.outliers],
        "warnings": [str(w) for w in est.warnings],
        "final": bool(final),
    }
    if est.residuals_m is not None:
        msg["residuals_m"] = _clean_list(est.residuals_m)
    return msg


def stylus_message(T_W_P: Pose, *, convention: str, host_time_ns: int, device_time_ns: int, buttons: int) -> dict:
    """The ``<prefix>/stylus`` message (schema stylus)."""
    pose = conventions.world_pose_from_internal(T_W_P, convention)
    return {
        "t_ns": int(host_time_ns),
        "device_time_ns": int(device_time_ns),
        "convention": convention,
        "frame_contract": conventions.FRAME_CONTRACT_VERSION,
        "position": pose.translation.tolist(),
        "orientation": pose.quat_xyzw.tolist(),
        "buttons": int(buttons),
    }


class StylusProjector:
    """T_W_P = T_W_D @ T_D_P in an external world convention, with the constant parts done once.

    Only the world side converts (docs/conventions.md): R_ext = Mᵀ R_W_D R_D_P Bᵀ and
    p_ext = Mᵀ (R_W_D p_D_P + t_W_D), with B the convention's body map (I, or Unity's z mirror).
    For a fixed calibration A = Mᵀ R_W_D and Mᵀ t_W_D are fixed, so a stylus sample costs two 3×3
    products and one scipy conversion of the (proper) result to a quaternion; a decoded state's
    wire matrix goes in as it is (``project_matrix``).
    """

    def __init__(self, T_W_D: Pose, convention: str):
        self.convention = convention
        m = conventions.axis_map(convention)
        self._A = m.T @ T_W_D.rotation.as_matrix()
        self._B = np.array(conventions.body_map(convention), dtype=float).T
        self._c = m.T @ T_W_D.translation

    def __call__(self, T_D_P: Pose, *, host_time_ns: int, device_time_ns: int, buttons: int) -> dict:
        return self.project_matrix(T_D_P.translation, T_D_P.rotation.as_matrix(), host_time_ns=host_time_ns,
                                   device_time_ns=device_time_ns, buttons=buttons)

    def project(self, position, quat_xyzw, *, host_time_ns: int, device_time_ns: int, buttons: int) -> dict:
        """The ``<prefix>/stylus`` message for T_D_P given as position (m) and quaternion (x, y, z, w) in {D}."""
        return self.project_matrix(position, Rotation.from_quat(quat_xyzw).as_matrix(), host_time_ns=host_time_ns,
                                   device_time_ns=device_time_ns, buttons=buttons)

    def project_matrix(self, position, R_D_P, *, host_time_ns: int, device_time_ns: int, buttons: int) -> dict:
        """The same for T_D_P given as position (m) and R_D_P as a 3×3 rotation matrix."""
        rot = Rotation.from_matrix(self._A @ np.asarray(R_D_P, dtype=float) @ self._B, assume_valid=True)
        pos = self._A @ np.asarray(position, dtype=float) + self._c
        return {"t_ns": int(host_time_ns), "device_time_ns": int(device_time_ns), "convention": self.convention,
                "frame_contract": conventions.FRAME_CONTRACT_VERSION, "position": pos.tolist(), "orientation": rot.as_quat().tolist(), "buttons": int(buttons)}


def pose_from_message(msg: dict, *, convention: str) -> Pose:
    """Back from a base_pose / stylus / hmd-shaped message to an internal-{W} Pose (for clients and tests)."""
    return conventions.world_pose_to_internal(Pose.from_quat(msg["position"], msg["orientation"]), convention)
