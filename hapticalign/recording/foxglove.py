"""Foxglove well-known schemas, JSON encoding: ``foxglove.PoseInFrame`` and ``foxglove.FrameTransform``.

A channel whose schema carries one of these exact names (schema encoding ``jsonschema``, message
encoding ``json``) is drawn by Foxglove's 3D panel, so a recorded session opens with the device,
the stylus and the headset in one view. The field layout follows the schemas published in
foxglove/foxglove-sdk (``schemas/jsonschema``); optional fields we never write are left out.

Times are Foxglove ``time`` objects ``{"sec", "nsec"}`` built from int64 nanoseconds; positions
in metres and quaternions (x, y, z, w) in the parent frame, as everywhere in this package. A pose
here is a Pose or anything with its ``translation`` and ``quat_xyzw``.
"""
from __future__ import annotations

import json
import math
from functools import lru_cache

from hapticalign.core import Pose
from hapticalign.errors import RecordingError

POSE_IN_FRAME = "foxglove.PoseInFrame"
FRAME_TRANSFORM = "foxglove.FrameTransform"
# The /tf-style channel Foxglove builds its transform tree from.
TF_TOPIC = "/tf"

_TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}


def _vector3(description: str) -> dict:
    return {
        "title": "foxglove.Vector3",
        "description": description,
        "type": "object",
        "properties": {axis: {"type": "number"} for axis in "xyz"},
        "required": ["x", "y", "z"],
    }


def _quaternion(description: str) -> dict:
    return {
        "title": "foxglove.Quaternion",
        "description": description,
        "type": "object",
        "properties": {axis: {"type": "number"} for axis in "xyzw"},
        "required": ["x", "y", "z", "w"],
    }


POSE_IN_FRAME_SCHEMA: dict = {
    "title": POSE_IN_FRAME,
    "description": "A timestamped pose for an object or reference frame in 3D space",
    "type": "object",
    "properties": {
        "timestamp": {**_TIME, "description": "Timestamp of pose"},
        "frame_id": {"type": "string", "description": "Frame of reference for pose position and orientation"},
        "pose": {
            "title": "foxglove.Pose",
            "description": "Pose in 3D space",
            "type": "object",
            "properties": {
                "position": _vector3("Point denoting position in 3D space"),
                "orientation": _quaternion("Quaternion denoting orientation in 3D space"),
            },
            "required": ["position", "orientation"],
        },
    },
    "required": ["timestamp", "frame_id", "pose"],
}

FRAME_TRANSFORM_SCHEMA: dict = {
    "title": FRAME_TRANSFORM,
    "description": "A transform between two reference frames in 3D space (pose of the child frame in the parent frame)",
    "type": "object",
    "properties": {
        "timestamp": {**_TIME, "description": "Timestamp of transform"},
        "parent_frame_id": {"type": "string", "description": "Name of the parent frame"},
        "child_frame_id": {"type": "string", "description": "Name of the child frame"},
        "translation": _vector3("Position of the child frame's origin in the parent frame"),
        "rotation": _quaternion("Orientation of the child frame in the parent frame"),
    },
    "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"],
}

SCHEMAS: dict[str, dict] = {POSE_IN_FRAME: POSE_IN_FRAME_SCHEMA, FRAME_TRANSFORM: FRAME_TRANSFORM_SCHEMA}


def time_from_ns(time_ns: int) -> dict:
    """Foxglove ``time`` from int64 nanoseconds (must be ≥ 0: Foxglove's ``sec`` is unsigned)."""
    t = int(time_ns)
    if t < 0:
        raise RecordingError(f"timestamp {t} ns is negative; Foxglove times start at 0")
    return {"sec": t // 1_000_000_000, "nsec": t % 1_000_000_000}


def _xyz(values) -> dict:
    x, y, z = (float(v) for v in values)
    return {"x": x, "y": y, "z": z}


def _xyzw(values) -> dict:
    x, y, z, w = (float(v) for v in values)
    return {"x": x, "y": y, "z": z, "w": w}


def _check_finite(pose: Pose, what: str) -> None:
    values = list(pose.translation) + list(pose.quat_xyzw)
    if not all(math.isfinite(float(v)) for v in values):
        raise RecordingError(f"{what}: pose contains NaN or inf: {values}")


def pose_in_frame(pose: Pose, *, frame_id: str, time_ns: int) -> dict:
    """``foxglove.PoseInFrame`` for ``pose`` = T_frame_child (m, quaternion x, y, z, w)."""
    _check_finite(pose, f"PoseInFrame in {frame_id!r}")
    return {
        "timestamp": time_from_ns(time_ns),
        "frame_id": str(frame_id),
        "pose": {"position": _xyz(pose.translation), "orientation": _xyzw(pose.quat_xyzw)},
    }


def frame_transform(pose: Pose, *, parent_frame: str, child_frame: str, time_ns: int) -> dict:
    """``foxglove.FrameTransform`` for ``pose`` = T_parent_child (m, quaternion x, y, z, w)."""
    _check_finite(pose, f"FrameTransform {parent_frame!r} -> {child_frame!r}")
    return {
        "timestamp": time_from_ns(time_ns),
        "parent_frame_id": str(parent_frame),
        "child_frame_id": str(child_frame),
        "translation": _xyz(pose.translation),
        "rotation": _xyzw(pose.quat_xyzw),
    }


def pose_from_message(message: dict) -> Pose:
    """The Pose inside a decoded PoseInFrame or FrameTransform message (for readers and tests)."""
    if "pose" in message:
        p, q = message["pose"]["position"], message["pose"]["orientation"]
    else:
        p, q = message["translation"], message["rotation"]
    return Pose.from_quat([p["x"], p["y"], p["z"]], [q["x"], q["y"], q["z"], q["w"]])


_PIF_FMT = ('{"timestamp":{"sec":%d,"nsec":%d},"frame_id":%s,"pose":{"position":{"x":%r,"y":%r,"z":%r},'
            '"orientation":{"x":%r,"y":%r,"z":%r,"w":%r}}}')
_TF_FMT = ('{"timestamp":{"sec":%d,"nsec":%d},"parent_frame_id":%s,"child_frame_id":%s,'
           '"translation":{"x":%r,"y":%r,"z":%r},"rotation":{"x":%r,"y":%r,"z":%r,"w":%r}}')


@lru_cache(maxsize=256)
def _json_str(name: str) -> str:
    return json.dumps(str(name))


def _pose_values(pose, what: str) -> tuple:
    x, y, z = (float(v) for v in pose.translation)
    qx, qy, qz, qw = (float(v) for v in pose.quat_xyzw)
    if not math.isfinite(x + y + z + qx + qy + qz + qw) and not all(map(math.isfinite, (x, y, z, qx, qy, qz, qw))):
        raise RecordingError(f"{what}: pose contains NaN or inf: {[x, y, z, qx, qy, qz, qw]}")
    return x, y, z, qx, qy, qz, qw


def pose_messages_json(pose, *, parent_frame: str, child_frame: str, time_ns: int) -> tuple[bytes, bytes]:
    """``pose_in_frame`` (in ``parent_frame``) and ``frame_transform`` of one pose, already encoded:
    the same bytes as compact ``json.dumps`` of those dicts, from one %-format each (poses are
    recorded at 140 Hz, and json.dumps of the nested dicts was most of their cost)."""
    t = time_from_ns(time_ns)
    v = _pose_values(pose, f"PoseInFrame in {parent_frame!r}")
    sec, nsec = t["sec"], t["nsec"]
    parent = _json_str(parent_frame)
    in_frame = _PIF_FMT % (sec, nsec, parent, *v)
    transform = _TF_FMT % (sec, nsec, parent, _json_str(child_frame), *v)
    return in_frame.encode(), transform.encode()
