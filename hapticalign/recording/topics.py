"""The recorded topics: one definition per topic of its schema, its encoding and decoding, and
whether it belongs to the pre-roll (docs/recording.md lists them).

The daemon, collect mode, replay, the dataset builder (``models/network/mcap_source.py``) and the
benches write and read sessions only through these, so a field means the same thing everywhere:

- ``/stylus/state``: T_D_P of one device sample ({D} OpenHaptics axes, metres; quaternion x, y,
  z, w), ``device_time_ns`` on the device's clock, ``host_time_ns`` the host's read time
  (CLOCK_MONOTONIC ns);
- ``/stylus/button``: one button edge; ``press_time_ns`` is the edge's device time mapped to the
  host clock (the time a capture is taken at), ``host_time_ns`` its read time;
- ``/xr/*`` and ``/sim/truth``: a pose in internal {W} (metres), ``source_time_ns`` on the
  sender's clock, ``host_time_ns`` its arrival.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import StylusState, WorldSample
from hapticalign.recording.foxglove_scene import MARKERS_TOPIC, SCENE_UPDATE


# topic -> the title of its schema in hapticalign/schemas (or a Foxglove well-known schema)
TOPICS = {
    "/stylus/state": "hapticalign.StylusState",
    "/stylus/button": "hapticalign.ButtonEvent",
    "/device/connection": "hapticalign.ConnectionEvent",
    "/xr/hmd": "hapticalign.XrSample",
    "/xr/fingertip": "hapticalign.XrSample",
    "/xr/ground_truth": "hapticalign.XrSample",
    "/sim/truth": "hapticalign.XrSample",
    "/xr/malformed": "hapticalign.Malformed",
    "/capture": "hapticalign.Capture",
    "/network/input": "hapticalign.NetworkInput",
    "/base_pose": "hapticalign.BasePose",
    "/status": "hapticalign.Status",
    "/command": "hapticalign.CommandRecord",
    MARKERS_TOPIC: SCENE_UPDATE,
}
# The raw streams: kept for ``recording.pre_roll_s`` before a session starts, so its first press
# finds the samples before it in the file too.
PREROLL_TOPICS = frozenset({"/stylus/state", "/stylus/button", "/device/connection", "/xr/hmd", "/xr/fingertip",
                            "/xr/ground_truth", "/sim/truth", "/xr/malformed"})
XR_TOPICS = ("/xr/hmd", "/xr/fingertip", "/xr/ground_truth", "/sim/truth")


# ----------------------------------------------------------------------------- /stylus/state

def state_quat(s: StylusState) -> tuple:
    """R_D_P as (x, y, z, w) floats; a decoded state keeps it once computed."""
    q = getattr(s, "quat_xyzw", None)
    return q if q is not None else tuple(s.orientation.as_quat().tolist())


def state_json(s: StylusState) -> dict:
    """The ``/stylus/state`` message (schema hapticalign.StylusState)."""
    out = {
        "device_time_ns": int(s.device_time_ns),
        "host_time_ns": int(s.host_time_ns),
        "position": np.asarray(s.position, dtype=float).tolist(),
        "orientation": list(state_quat(s)),
        "buttons": int(s.buttons),
        "flags": int(s.flags),
        "sequence": int(s.sequence),
    }
    if s.joints_rad is not None:
        out["joints_rad"] = np.asarray(s.joints_rad, dtype=float).tolist()
    return out


_STATE_FMT = ('{"device_time_ns":%d,"host_time_ns":%d,"position":[%r,%r,%r],"orientation":[%r,%r,%r,%r],'
              '"buttons":%d,"flags":%d,"sequence":%d')
_JOINTS6_FMT = ',"joints_rad":[%r,%r,%r,%r,%r,%r]}'


def _floats(v) -> list:
    return v.tolist() if type(v) is np.ndarray and v.dtype == np.float64 else np.asarray(v, dtype=float).tolist()


def state_record(s: StylusState):
    """``state_json(s)`` already encoded: the bytes the recorder's compact json.dumps gives, built by
    one %-format (json.dumps was the largest cost of recording 1 kHz states). Anything not finite
    goes back as the dict, for the recorder to refuse with its usual error."""
    pos = _floats(s.position)
    q = state_quat(s)
    j = s.joints_rad
    jl = None if j is None else _floats(j)
    if len(pos) != 3 or len(q) != 4:
        return state_json(s)
    # a NaN or inf anywhere makes the sum NaN or inf (so may a huge finite value: the slow path then)
    total = pos[0] + pos[1] + pos[2] + q[0] + q[1] + q[2] + q[3] + (sum(jl) if jl else 0.0)
    if not math.isfinite(total):
        return state_json(s)
    text = _STATE_FMT % (s.device_time_ns, s.host_time_ns, pos[0], pos[1], pos[2], q[0], q[1], q[2], q[3],
                         s.buttons, s.flags, s.sequence)
    if jl is None:
        return (text + "}").encode()
    if len(jl) == 6:
        return (text + _JOINTS6_FMT % tuple(jl)).encode()
    return (text + ',"joints_rad":[' + ",".join(map(repr, jl)) + "]}").encode()


def state_from_json(m: dict) -> StylusState:
    """A recorded ``/stylus/state`` message back to a StylusState."""
    joints = m.get("joints_rad")
    return StylusState(
        device_time_ns=int(m["device_time_ns"]), host_time_ns=int(m["host_time_ns"]),
        position=np.asarray(m["position"], dtype=float), orientation=Rotation.from_quat(np.asarray(m["orientation"], dtype=float)),
        buttons=int(m.get("buttons", 0)), flags=int(m.get("flags", 0)), sequence=int(m.get("sequence", 0)),
        joints_rad=None if joints is None else np.asarray(joints, dtype=float))


# ----------------------------------------------------------------------------- events

def button_json(ev, press_time_ns: int) -> dict:
    """The ``/stylus/button`` message of a button edge ``ev`` (button, pressed, device/host ns)."""
    return {"button": int(ev.button), "pressed": bool(ev.pressed), "device_time_ns": int(ev.device_time_ns),
            "host_time_ns": int(ev.host_time_ns), "press_time_ns": int(press_time_ns)}


def connection_json(connected: bool, url: str, reason: str, host_time_ns: int) -> dict:
    """The ``/device/connection`` message."""
    return {"connected": bool(connected), "url": str(url), "reason": str(reason), "host_time_ns": int(host_time_ns)}


# ----------------------------------------------------------------------------- /xr/*

def sample_json(ws: WorldSample) -> dict:
    """The ``/xr/*`` message of a sample in internal {W} (schema hapticalign.XrSample)."""
    return ws.to_json()


def sample_from_json(m: dict) -> WorldSample:
    """A recorded ``/xr/*`` message (internal {W}) back to a WorldSample."""
    ori = m.get("orientation")
    return WorldSample(
        source_time_ns=int(m["source_time_ns"]), host_time_ns=int(m["host_time_ns"]),
        position=np.asarray(m["position"], dtype=float),
        orientation=None if ori is None else Rotation.from_quat(np.asarray(ori, dtype=float)),
        tracked=bool(m.get("tracked", True)), confidence=None if m.get("confidence") is None else float(m["confidence"]),
        seq=m.get("seq"), world_id=m.get("world_id"))
