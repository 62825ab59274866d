"""Foxglove, live and recorded, against Foxglove's own software and schemas: one simulated
calibration with ``[foxglove] listen`` on, watched by a client speaking the Foxglove WebSocket
protocol (subprotocol foxglove.sdk.v1, the SDK's name for foxglove.websocket.v1, with the ``websockets`` library); its MCAP read back
with the mcap library; the layout built by foxglove-sdk's layout builder; the markers and poses
checked against the official JSON schemas (npm @foxglove/schemas, tests/fixtures/foxglove)."""
import json
import re
import struct
import sys
import threading
import time
import uuid

import jsonschema
import numpy as np
import pytest
import zenoh
from mcap.reader import make_reader

from support.daemon_process import DaemonProcess
from support.physics import base_pose_internal
from hapticalign.zenoh_config import build_config, free_tcp_port, loopback_endpoint
from hapticalign.sim_devices.physical import NoiseProfile
from hapticalign.sim_devices.physical.scenario import Scenario
from hapticalign.sim_devices.scene import Scene
from support.paths import REPO

pytest.importorskip("foxglove")
pytestmark = pytest.mark.timeout(150)
ROOT = REPO
OFFICIAL = ROOT / "tests" / "fixtures" / "foxglove"
LAYOUT = ROOT / "clients" / "foxglove" / "hapticalign-layout.json"
# foxglove-sdk's server speaks the Foxglove WebSocket protocol under its newer name foxglove.sdk.v1
# (the same protocol as foxglove.websocket.v1, renamed; older servers and apps use the old name)
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


class FoxgloveWsClient:
    """A Foxglove WebSocket protocol (v1) client: subscribes to every advertised channel; files each
    message (binary op 0x01: u32 subscription id, u64 log time ns, payload) by topic."""

    def __init__(self, url, timeout=20.0):
        from websockets.sync.client import connect

        end = time.monotonic() + timeout
        while True:
            try:
                self.ws = connect(url, subprotocols=SUBPROTOCOLS, max_size=None).__enter__()
                break
            except OSError:
                if time.monotonic() > end:
                    raise
                time.sleep(0.2)
        self.subprotocol = self.ws.subprotocol
        self.server_info = None
        self.channels = {}          # id -> advertised channel
        self.subs = {}              # subscription id -> channel id
        self.messages = {}          # topic -> [(log_time_ns, payload bytes)]
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        from websockets.exceptions import ConnectionClosed

        try:
            for frame in self.ws:
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg["op"] == "serverInfo":
                        self.server_info = msg
                    elif msg["op"] == "advertise":
                        new = []
                        for ch in msg["channels"]:
                            self.channels[ch["id"]] = ch
                            sid = len(self.subs) + 1
                            self.subs[sid] = ch["id"]
                            new.append({"id": sid, "channelId": ch["id"]})
                        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                elif frame[0] == 0x01:
                    sid, log_time = struct.unpack_from("<IQ", frame, 1)
                    topic = self.channels[self.subs[sid]]["topic"]
                    with self._lock:
                        self.messages.setdefault(topic, []).append((log_time, bytes(frame[13:])))
        except ConnectionClosed:
            pass

    def decoded(self, topic):
        with self._lock:
            return [(t, json.loads(p)) for t, p in self.messages.get(topic, [])]

    def close(self):
        self.ws.close()
        self._thread.join(timeout=2)


def _status(session, prefix):
    replies = list(session.get(f"{prefix}/status", timeout=1.0))
    return json.loads(replies[0].ok.payload.to_bytes()) if replies and replies[0].ok is not None else None


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """One calibration (8 presses) with the live view on: what the Foxglove client got, the MCAP, the truth."""
    tmp = tmp_path_factory.mktemp("foxglove")
    sc = Scenario(9, n_presses=8, noise=NoiseProfile.low(), move_s=(0.5, 0.8))
    port, ep, link = free_tcp_port(), loopback_endpoint(), tmp / "touch"
    station = "f" + uuid.uuid4().hex[:8]
    prefix = f"hapticalign/{station}"
    daemon = DaemonProcess(tmp, device=str(link), endpoint=ep, station=station,
                           toml=f'[session]\nfinish_count = 8\n[foxglove]\nlisten = "127.0.0.1:{port}"\n')
    zs = zenoh.open(build_config(connect=[ep]))
    scene = Scene(sc, zs, prefix=prefix, link=str(link), publish_truth=True, touch_rate_hz=250.0).start()
    fox = None
    try:
        fox = FoxgloveWsClient(f"ws://127.0.0.1:{port}")
        end = time.monotonic() + 20
        while time.monotonic() < end:
            assert daemon.proc.poll() is None, daemon.log_text()[-3000:]
            st = _status(zs, prefix)
            if st and st["device"]["connected"] and st["streams"]["hmd"]["received"] > 5:
                break
            time.sleep(0.1)
        t_release = time.time_ns()
        scene.release()
        end = time.monotonic() + sc.duration_s + 15
        while time.monotonic() < end and not any(m["final"] for _, m in fox.decoded("/base_pose")):
            time.sleep(0.1)
        time.sleep(0.5)
        t_end = time.time_ns()
    finally:
        if fox is not None:
            fox.close()
        scene.stop()
        code = daemon.terminate()
        zs.close()
    assert code == 0, daemon.log_text()[-3000:]
    files = list((tmp / "records").glob("*.mcap"))
    assert len(files) == 1, daemon.log_text()[-3000:]
    return {"sc": sc, "fox": fox, "mcap": files[0], "t_release": t_release, "t_end": t_end}


def _recorded(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {s.name: json.loads(s.data) for s in summary.schemas.values()}
        channels = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        messages = [(ch.topic, m.log_time, json.loads(m.data)) for _, ch, m in reader.iter_messages()]
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return schemas, channels, messages, meta


def test_live_server_advertises_the_recorded_channels_and_streams_the_calibration(calibrated):
    fox, sc = calibrated["fox"], calibrated["sc"]
    assert fox.subprotocol in SUBPROTOCOLS and fox.server_info["name"].startswith("hapticalign ")
    _, channels, recorded, _ = _recorded(calibrated["mcap"])
    advertised = {ch["topic"]: ch for ch in fox.channels.values()}
    # a viewer connected before the session got every estimate and marker, the first ones included
    for topic in ("/base_pose", "/markers/presses", "/capture"):
        assert len(fox.messages.get(topic, [])) == sum(1 for t, _, _ in recorded if t == topic), topic
    # every channel of the file, with the same schema names, JSON with JSON Schemas (the daemon's
    # topics are advertised from the start, some, e.g. /network/input, only used by some sessions)
    assert set(channels) <= set(advertised), set(channels) - set(advertised)
    for topic, ch in advertised.items():
        assert ch["encoding"] == "json" and ch["schemaEncoding"] == "jsonschema"
        assert topic not in channels or ch["schemaName"] == channels[topic], topic
    for topic in ("/base_pose", "/markers/presses", "/tf", "/pose/base", "/pose/stylus", "/stylus/state", "/capture", "/status"):
        assert fox.messages.get(topic), topic
    finals = [m for _, m in fox.decoded("/base_pose") if m["final"]]
    assert finals, "no final base pose came over the live view"
    # physical invariant: the pose shown live is the true device pose, within 5 mm / 1 deg
    t_est, R_est = base_pose_internal(finals[0])       # the frame contract as the tests write it
    assert np.linalg.norm(t_est - sc.truth.translation) < 0.005
    assert np.degrees(np.arccos(np.clip((np.trace(R_est.T @ sc.truth.rotation.as_matrix()) - 1) / 2, -1, 1))) < 2.0   # as test_daemon_integration: the usable press box (issue 19)
    # log times in Unix-epoch ns, inside the run
    times = [t for msgs in fox.messages.values() for t, _ in msgs]
    assert calibrated["t_release"] - 10e9 < min(times) and max(times) < calibrated["t_end"] + 1e9
    # a press marker per accepted press, the last with a residual line for each
    last = fox.decoded("/markers/presses")[-1][1]
    assert len(last["entities"]) == finals[0]["n_presses"] >= 6 and all(len(e["lines"]) == 1 for e in last["entities"])
    # physical invariant: each line joins the fingertip to the stylus origin, a hand's lever arm apart (< 15 cm)
    for e in last["entities"]:
        a, b = ([p["x"], p["y"], p["z"]] for p in e["lines"][0]["points"])
        assert 0.0 < np.linalg.norm(np.subtract(a, b)) < 0.15, e["id"]


def test_recording_log_times_are_unix_epoch_payload_stamps_stay_monotonic_and_replay_still_works(calibrated):
    from hapticalign.recording.reader import read_recording
    from hapticalign.daemon.replay.session import replay_file

    _, _, messages, meta = _recorded(calibrated["mcap"])
    offset = int(meta["hapticalign.session"]["log_time_offset_ns"])
    assert abs(offset - (time.time_ns() - time.monotonic_ns())) < 1e9   # Unix minus this host's monotonic
    log_times = [t for _, t, _ in messages]
    assert calibrated["t_release"] - 10e9 < min(log_times) and max(log_times) < calibrated["t_end"] + 1e9
    states = [(t, m) for topic, t, m in messages if topic == "/stylus/state"]
    # the payload keeps host CLOCK_MONOTONIC; log time less the offset is on that clock again (within
    # the batching of the device reader: well under a second, where a clock mix-up is decades)
    for t, m in states[:: max(1, len(states) // 50)]:
        assert abs(t - offset - m["host_time_ns"]) < 1_000_000_000, (t - offset, m["host_time_ns"])
    # the reader gives the recorder's clock back, so replay reproduces the session as before
    rec = read_recording(calibrated["mcap"])
    first = next(rec.messages("/stylus/state"))
    assert abs(first.log_time_ns - first.message["host_time_ns"]) < 1_000_000_000
    rep = replay_file(calibrated["mcap"])
    assert rep.ok, rep.to_json()


def _layout_topics(node, out):
    if isinstance(node, dict):
        for k, v in node.items():
            if k == "topics" and isinstance(v, dict):
                out.update(v)
            elif k == "value" and isinstance(v, str):
                out.add(re.match(r"(/[^.\[]+)", v).group(1))
            else:
                _layout_topics(v, out)
    elif isinstance(node, list):
        for v in node:
            _layout_topics(v, out)
    return out


def test_shipped_layout_is_foxglove_sdks_and_its_topics_exist_in_a_recorded_session(calibrated):
    sys.path.insert(0, str(LAYOUT.parent))
    try:
        import make_layout
    finally:
        sys.path.pop(0)
    shipped = json.loads(LAYOUT.read_text())
    assert shipped == make_layout.build(), "stale: .venv/bin/python clients/foxglove/make_layout.py"
    _, channels, messages, _ = _recorded(calibrated["mcap"])
    topics = _layout_topics(shipped, set())
    assert {"/markers/presses", "/pose/base", "/pose/stylus", "/pose/fingertip", "/base_pose"} <= topics
    assert topics <= set(channels), topics - set(channels)
    panels = json.dumps(shipped)
    assert '"panelType": "ThreeDee"' in panels and panels.count('"panelType": "Plot"') == 2
    final = [m for topic, _, m in messages if topic == "/base_pose"][-1]
    assert len(final["residuals_m"]) == final["n_presses"] and len(final["position_std_m"]) == 3   # the plotted fields


def _property_names(schema, path=""):
    """Every property path a schema names (through objects and array items)."""
    out = set()
    for name, sub in (schema.get("properties") or {}).items():
        out.add(path + name)
        out |= _property_names(sub, path + name + ".")
    if isinstance(schema.get("items"), dict):
        out |= _property_names(schema["items"], path + "[].")
    return out


# sha256 of SceneUpdate.json as copied from @foxglove/schemas 2.1.0 (the others: tests/core/test_recorder.py)
SCENE_UPDATE_SHA256 = "bc563208a8b4bb2eaecd17713405ef2d9ba87264ac73ae375ba5ab30368c8991"


def test_recorded_foxglove_messages_and_schemas_match_the_official_schemas(calibrated):
    import hashlib

    assert hashlib.sha256((OFFICIAL / "SceneUpdate.json").read_bytes()).hexdigest() == SCENE_UPDATE_SHA256
    schemas, channels, messages, _ = _recorded(calibrated["mcap"])
    used = {name for name in channels.values() if name.startswith("foxglove.")}
    assert used == {"foxglove.PoseInFrame", "foxglove.FrameTransform", "foxglove.SceneUpdate"}
    for name in used:
        official = json.loads((OFFICIAL / f"{name.split('.')[1]}.json").read_text())
        assert official["title"] == name == schemas[name]["title"]
        ours = _property_names(schemas[name])
        assert ours <= _property_names(official), (name, ours - _property_names(official))
        validator = jsonschema.Draft202012Validator(official)
        checked = 0
        for topic, _, m in messages:
            if channels[topic] == name:
                errors = list(validator.iter_errors(m))
                assert not errors, (topic, errors[0].message, list(errors[0].absolute_path))
                checked += 1
        assert checked > 0, name
