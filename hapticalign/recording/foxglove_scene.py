"""``foxglove.SceneUpdate`` markers of a session's presses, for Foxglove's 3D panel (JSON encoding).

One entity per accepted press, in the world frame ({W}, internal axes, m): a sphere at the
fingertip the headset saw, and once there is an estimate T_W_D, a sphere where the estimate puts
the stylus (T_W_D · p_D_P, the stylus origin {P}) with a line from the fingertip to it, labelled
with the estimator's residual for that press (mm; "outlier" when it was left out). The fingertip
rests on the stylus button, so the line's length is the button-to-{P} lever arm plus the
misfit; the label is the misfit the estimator itself reports.

Field layout from Foxglove's published schemas (foxglove-sdk ``schemas/jsonschema``, npm
``@foxglove/schemas``), which list every field as required: every field is written, unused
primitive lists empty. tests/core/test_foxglove.py holds these messages to the official schema.
"""
from __future__ import annotations

import math

from hapticalign.recording.foxglove import _quaternion, _TIME, _vector3, time_from_ns

SCENE_UPDATE = "foxglove.SceneUpdate"
MARKERS_TOPIC = "/markers/presses"
_IDENTITY = {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
FINGERTIP_COLOR = {"r": 0.1, "g": 0.8, "b": 0.2, "a": 1.0}
STYLUS_COLOR = {"r": 0.2, "g": 0.4, "b": 1.0, "a": 1.0}
LINE_COLOR = {"r": 1.0, "g": 0.6, "b": 0.0, "a": 1.0}
OUTLIER_COLOR = {"r": 0.9, "g": 0.1, "b": 0.1, "a": 1.0}
SPHERE_M = 0.006
LINE_LIST = 2       # foxglove.LineType: individual segments 0-1, 2-3, ...

_COLOR = {"title": "foxglove.Color", "type": "object", "properties": {c: {"type": "number"} for c in "rgba"},
          "required": list("rgba")}
_POSE = {"title": "foxglove.Pose", "type": "object",
         "properties": {"position": _vector3("Point denoting position in 3D space"),
                        "orientation": _quaternion("Quaternion denoting orientation in 3D space")},
         "required": ["position", "orientation"]}
_DURATION = {"title": "duration", "type": "object",
             "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}
_ANY_LIST = {"type": "array"}
# The fields we write (a subset of foxglove.SceneUpdate's; unused primitive lists are always empty)
SCENE_UPDATE_SCHEMA: dict = {
    "title": SCENE_UPDATE,
    "description": "An update to the entities displayed in a 3D scene",
    "type": "object",
    "properties": {
        "deletions": _ANY_LIST,
        "entities": {"type": "array", "items": {
            "title": "foxglove.SceneEntity", "type": "object",
            "properties": {
                "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"}, "lifetime": _DURATION,
                "frame_locked": {"type": "boolean"}, "metadata": _ANY_LIST, "arrows": _ANY_LIST, "cubes": _ANY_LIST,
                "spheres": {"type": "array", "items": {"title": "foxglove.SpherePrimitive", "type": "object", "properties": {
                    "pose": _POSE, "size": _vector3("Size (diameter) of the sphere along each axis"), "color": _COLOR}}},
                "cylinders": _ANY_LIST,
                "lines": {"type": "array", "items": {"title": "foxglove.LinePrimitive", "type": "object", "properties": {
                    "type": {"type": "integer"}, "pose": _POSE, "thickness": {"type": "number"},
                    "scale_invariant": {"type": "boolean"}, "points": {"type": "array", "items": _vector3("point")},
                    "color": _COLOR, "colors": _ANY_LIST, "indices": _ANY_LIST}}},
                "triangles": _ANY_LIST,
                "texts": {"type": "array", "items": {"title": "foxglove.TextPrimitive", "type": "object", "properties": {
                    "pose": _POSE, "billboard": {"type": "boolean"}, "font_size": {"type": "number"},
                    "scale_invariant": {"type": "boolean"}, "color": _COLOR, "text": {"type": "string"}}}},
                "models": _ANY_LIST,
            }}},
    },
    "required": ["deletions", "entities"],
}


def _point(p) -> dict:
    x, y, z = (float(v) for v in p)
    return {"x": x, "y": y, "z": z}


def _sphere(p, color) -> dict:
    return {"pose": {"position": _point(p), "orientation": dict(_IDENTITY["orientation"])},
            "size": {"x": SPHERE_M, "y": SPHERE_M, "z": SPHERE_M}, "color": color}


def press_markers(presses, *, frame_id: str, time_ns: int, T_W_D=None, residuals_m=None) -> dict:
    """The SceneUpdate for ``presses`` (core.Press, accepted, in order) at ``time_ns`` (Unix-epoch ns, the
    file's clock); with ``T_W_D`` (core.Pose, internal {W}) also where the estimate puts each stylus,
    and ``residuals_m`` (per press, None / NaN for an outlier) as labels."""
    stamp = time_from_ns(time_ns)
    entities = []
    for i, press in enumerate(presses):
        tip = press.fingertip_position
        entity = {"timestamp": stamp, "frame_id": frame_id, "id": f"press/{i + 1}", "lifetime": {"sec": 0, "nsec": 0},
                  "frame_locked": False, "metadata": [], "arrows": [], "cubes": [], "spheres": [_sphere(tip, FINGERTIP_COLOR)],
                  "cylinders": [], "lines": [], "triangles": [], "texts": [], "models": []}
        if T_W_D is not None:
            stylus = T_W_D.rotation.apply(press.pen_position) + T_W_D.translation
            r = None if residuals_m is None or i >= len(residuals_m) else residuals_m[i]
            outlier = r is None or not math.isfinite(float(r))
            label = f"{i + 1}: outlier" if outlier else f"{i + 1}: {float(r) * 1000:.1f} mm"
            entity["spheres"].append(_sphere(stylus, STYLUS_COLOR))
            entity["lines"].append({"type": LINE_LIST, "pose": _IDENTITY, "thickness": 0.002, "scale_invariant": False,
                                    "points": [_point(tip), _point(stylus)],
                                    "color": OUTLIER_COLOR if outlier else LINE_COLOR, "colors": [], "indices": []})
            entity["texts"].append({"pose": {"position": _point(tip), "orientation": _IDENTITY["orientation"]},
                                    "billboard": True, "font_size": 14.0, "scale_invariant": True,
                                    "color": OUTLIER_COLOR if outlier else LINE_COLOR, "text": label})
        entities.append(entity)
    return {"deletions": [], "entities": entities}
