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


def sample_quat(ws: WorldSample) -> tuple:
    """An XR sample's orientation R_W_· as (x, y, z, w); the identity when none was sent."""
    q = getattr(ws, "quat_xyzw", None)
    if q is None and ws.orientation is not None:
        q = tuple(ws.orientation.as_quat().tolist())
    return q if q is not None else (0.0, 0.0, 0.0, 1.0)


class LazyPose:
    """A stylus state's T_D_P or an XR sample's pose in {W} as the recorder's pose writer reads it
    (``translation`` m, ``quat_xyzw``), worked out only when written: on the writer thread, where
    ``fill_quats`` / ``fill_world_quats`` have given the whole drained batch its quaternions in one
    scipy call. Nothing of it runs on the device reader thread or in the stream parsing."""

    __slots__ = ("_source", "_quat")

    def __init__(self, source, quat):
        self._source, self._quat = source, quat

    @property
    def translation(self) -> np.ndarray:
        return np.asarray(self._source.position, dtype=float)

    @property
    def quat_xyzw(self) -> tuple:
        return self._quat(self._source)
