"""SessionRecorder + recording.reader: written to memory (or a temp file) and read back with mcap's readers."""
import hashlib
import io
import json
import threading
import time

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from scipy.spatial.transform import Rotation

from support.frames import quat_matrix
from hapticalign.core import Pose
from hapticalign.recording import foxglove
from hapticalign.recording.writer import SESSION_METADATA_NAME, SessionRecorder
from hapticalign.recording.reader import read_recording
from hapticalign.errors import RecordingError
from support.paths import TESTS

META = {"station": "bench-1", "config": {"method": "geometric", "lag_ms": 40}, "model_sha256": "ab" * 32}


def recorder(buf=None, **kw):
    return SessionRecorder(io.BytesIO() if buf is None else buf, dict(META), **kw)


def test_round_trip_in_memory_with_schemas_sequences_and_metadata():
    buf = io.BytesIO()
    with recorder(buf) as rec:
        for i in range(50):
            rec.write("/stylus", {"seq": i, "position": np.array([0.1, 0.0, -0.05]), "buttons": np.int64(1)},
                      1_000_000 + i * 1_000_000, schema="hapticalign.StylusState")
        rec.write("/status", {"state": "capturing"}, 2_000_000, schema="hapticalign.Status", publish_time_ns=1_999_000)
    out = read_recording(buf.getvalue())
    assert out.complete and out.warnings == []
    assert out.library.startswith("hapticalign/")
    assert out.topics["/stylus"].schema == "hapticalign.StylusState"
    assert out.topics["/stylus"].message_encoding == "json"
    assert out.count("/stylus") == 50 and out.count("/status") == 1
    stylus = list(out.messages("/stylus"))
    assert [m.message["seq"] for m in stylus] == list(range(50))
    assert [m.sequence for m in stylus] == list(range(50))
    assert stylus[0].message["position"] == [0.1, 0.0, -0.05] and stylus[0].message["buttons"] == 1
    status = next(out.messages("/status"))
    assert (status.log_time_ns, status.publish_time_ns) == (2_000_000, 1_999_000)
    # log-time order across topics
    times = [m.log_time_ns for m in out.messages()]
    assert times == sorted(times)
    session = out.session
    assert session["station"] == "bench-1" and session["config"] == META["config"]
    assert session["model_sha256"] == META["model_sha256"]
    assert {"software_version", "host", "started_unix_ns"} <= set(session)


def test_the_mcap_library_reader_sees_jsonschema_schemas_and_json_channels():
    buf = io.BytesIO()
    with recorder(buf) as rec:
        rec.write("/press", {"index": 0, "accepted": True}, 10, schema="hapticalign.Press")
    reader = make_reader(io.BytesIO(buf.getvalue()))
    summary = reader.get_summary()
    (channel,) = summary.channels.values()
    schema = summary.schemas[channel.schema_id]
    assert (channel.topic, channel.message_encoding) == ("/press", "json")
    assert (schema.name, schema.encoding) == ("hapticalign.Press", "jsonschema")
    assert json.loads(schema.data)["title"] == "hapticalign.Press"
    assert summary.statistics.message_count == 1
    assert [m.name for m in reader.iter_metadata()] == [SESSION_METADATA_NAME]


def test_schema_change_on_a_topic_is_refused_and_nothing_recorded_is_lost():
    buf = io.BytesIO()
    rec = recorder(buf)
    rec.write("/hmd", {"t_ns": 1}, 1, schema="hapticalign.HmdSample")
    with pytest.raises(RecordingError, match=r"'/hmd'.*hapticalign.HmdSample.*hapticalign.Other"):
        rec.write("/hmd", {"t_ns": 2}, 2, schema="hapticalign.Other")
    inline = {"title": "hapticalign.HmdSample", "type": "object", "required": ["t_ns"]}
    with pytest.raises(RecordingError, match="refusing"):
        rec.write("/hmd", {"t_ns": 3}, 3, schema=inline)  # same name, other definition
    rec.write("/hmd", {"t_ns": 4}, 4, schema="hapticalign.HmdSample")
    rec.close()
    out = read_recording(buf.getvalue())
    assert [m.message["t_ns"] for m in out.messages("/hmd")] == [1, 4]


def test_a_schema_redefined_after_writes_is_refused_on_its_topic():
    # writes by name skip re-serialising the schema once checked; a redefinition must still be caught
    buf = io.BytesIO()
    rec = recorder(buf)
    rec.register_schema("hapticalign.T", {"title": "hapticalign.T", "type": "object"})
    for i in range(3):
        rec.write("/t", {"i": i}, i + 1, schema="hapticalign.T")
    rec.register_schema("hapticalign.T", {"title": "hapticalign.T", "type": "object", "required": ["i"]})
    with pytest.raises(RecordingError, match="refusing"):
        rec.write("/t", {"i": 3}, 4, schema="hapticalign.T")
    with pytest.raises(RecordingError, match=r"'/t'.*hapticalign.T.*hapticalign.Other"):
        rec.write("/t", {"i": 4}, 5, schema="hapticalign.Other")
    rec.close()
    out = read_recording(buf.getvalue())
    assert [m.message["i"] for m in out.messages("/t")] == [0, 1, 2]


def test_inline_schema_is_registered_under_its_title():
    buf = io.BytesIO()
    schema = {"title": "hapticalign.Test", "type": "object", "properties": {"x": {"type": "number"}}}
    with recorder(buf) as rec:
        rec.write("/t", {"x": 1.5}, 1, schema=schema)
        with pytest.raises(RecordingError, match="title"):
            rec.write("/u", {"x": 1.5}, 1, schema={"type": "object"})
    reader = make_reader(io.BytesIO(buf.getvalue()))
    (s,) = reader.get_summary().schemas.values()
    assert json.loads(s.data) == schema


def test_write_pose_emits_valid_foxglove_pose_in_frame_and_frame_transform():
    buf = io.BytesIO()
    T_W_D = Pose(Rotation.from_euler("zyx", [30, -10, 5], degrees=True), [0.42, -0.1, 0.75])
    with recorder(buf) as rec:
        rec.write_pose("/base_pose", T_W_D, parent_frame="world", child_frame="device", time_ns=3_500_000_123)
        with pytest.raises(RecordingError, match="transform channel"):
            rec.write_pose("/tf", T_W_D, parent_frame="world", child_frame="device", time_ns=1)
    out = read_recording(buf.getvalue())
    assert out.topics["/base_pose"].schema == "foxglove.PoseInFrame"
    assert out.topics["/tf"].schema == "foxglove.FrameTransform"
    pif = next(out.messages("/base_pose")).message
    tf = next(out.messages("/tf")).message
    # Foxglove's own schemas (tests/fixtures/foxglove, from npm @foxglove/schemas), not our copy
    jsonschema.validate(pif, official_schema("PoseInFrame"))
    jsonschema.validate(tf, official_schema("FrameTransform"))
    assert pif["timestamp"] == {"sec": 3, "nsec": 500_000_123} and pif["frame_id"] == "world"
    assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("world", "device")
    for msg in (pif, tf):
        back = foxglove.pose_from_message(msg)
        np.testing.assert_allclose(back.as_matrix(), T_W_D.as_matrix(), atol=1e-12)
    # the numbers in the messages, read as Foxglove's schemas define them (Vector3 x/y/z, Quaternion
    # x/y/z/w) and turned into a matrix by the textbook formula, not by our decoder: from_euler
    # "zyx" (extrinsic) of (30, -10, 5)° is Rx(5°) Ry(-10°) Rz(30°)
    def rot(axis, deg):
        c, s_ = np.cos(np.radians(deg)), np.sin(np.radians(deg))
        i, j = [(1, 2), (2, 0), (0, 1)][axis]
        m = np.eye(3)
        m[i, i] = m[j, j] = c
        m[i, j], m[j, i] = -s_, s_
        return m

    want = rot(0, 5) @ rot(1, -10) @ rot(2, 30)
    for p_, q_ in ((pif["pose"]["position"], pif["pose"]["orientation"]), (tf["translation"], tf["rotation"])):
        assert [p_["x"], p_["y"], p_["z"]] == [0.42, -0.1, 0.75]
        np.testing.assert_allclose(quat_matrix([q_["x"], q_["y"], q_["z"], q_["w"]]), want, atol=1e-12)
    # the schema stored in the file is the one we validate against
    reader = make_reader(io.BytesIO(buf.getvalue()))
    stored = {s.name: json.loads(s.data) for s in reader.get_summary().schemas.values()}
    assert stored["foxglove.PoseInFrame"] == foxglove.POSE_IN_FRAME_SCHEMA
    # and our copy constrains exactly what Foxglove's does (only its prose may be older)
    for name, ours in (("PoseInFrame", stored["foxglove.PoseInFrame"]), ("FrameTransform", foxglove.FRAME_TRANSFORM_SCHEMA)):
        assert _constraints(ours) == _constraints(official_schema(name)), name


FOXGLOVE_SCHEMAS = TESTS / "fixtures" / "foxglove"
# sha256 of the files as copied from @foxglove/schemas 2.1.0 (see fixtures/foxglove/README.md)
FOXGLOVE_SHA256 = {
    "PoseInFrame": "608bb6dfe9fc59cd285b71756304b9ed27a412f9612031d88e81b9821d213d42",
    "FrameTransform": "2e69a6dede05bd8f860ac8492cb482c01ced5038281b7e8909648dab2f203c7a",
}


def official_schema(name: str) -> dict:
    data = (FOXGLOVE_SCHEMAS / f"{name}.json").read_bytes()
    assert hashlib.sha256(data).hexdigest() == FOXGLOVE_SHA256[name], f"{name}.json is not the pinned Foxglove file"
    return json.loads(data)


def _constraints(schema):
    """The schema without its prose (description, $comment): what it accepts."""
    if isinstance(schema, dict):
        return {k: _constraints(v) for k, v in schema.items() if k not in ("description", "$comment")}
    if isinstance(schema, list):
        return [_constraints(v) for v in schema]
    return schema


def test_the_official_foxglove_schemas_refuse_what_foxglove_refuses():
    """They are real constraints: a negative nsec or a missing quaternion component fails them."""
    good = {"timestamp": {"sec": 1, "nsec": 2}, "frame_id": "world",
            "pose": {"position": {"x": 0, "y": 0, "z": 0}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}}
    jsonschema.validate(good, official_schema("PoseInFrame"))
    for bad in ({**good, "timestamp": {"sec": 1, "nsec": -1}},
                {**good, "pose": {**good["pose"], "orientation": {"x": 0, "y": 0, "z": 0}}}):
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(bad, official_schema("PoseInFrame"))


def test_nan_or_unserialisable_message_is_refused_by_name_and_session_goes_on():
    buf = io.BytesIO()
    rec = recorder(buf)
    rec.write("/est", {"sigma": 0.001}, 1, schema="hapticalign.Estimate")
    with pytest.raises(RecordingError, match=r"'/est'.*NaN"):
        rec.write("/est", {"sigma": float("nan")}, 2, schema="hapticalign.Estimate")
    with pytest.raises(RecordingError, match="object is not JSON serialisable"):
        rec.write("/est", {"x": object()}, 3, schema="hapticalign.Estimate")
    with pytest.raises(RecordingError, match="NaN"):
        rec.write_pose("/p", Pose.from_quat([np.nan, 0, 0], [0, 0, 0, 1]), parent_frame="w", child_frame="d", time_ns=4)
    for bad in (1.5, -1, "7", True):
        with pytest.raises(RecordingError, match="log_time_ns"):
            rec.write("/est", {}, bad, schema="hapticalign.Estimate")
    rec.write("/est", {"sigma": 0.002}, 5, schema="hapticalign.Estimate")
    rec.close()
    out = read_recording(buf.getvalue())
    assert [m.message["sigma"] for m in out.messages("/est")] == [0.001, 0.002]
    assert "/p" not in out.topics


def test_close_is_idempotent_and_writes_after_close_fail_clearly():
    rec = recorder()
    rec.write("/a", {}, 1, schema="x")
    rec.close()
    rec.close()
    assert rec.closed
    with pytest.raises(RecordingError, match="closed"):
        rec.write("/a", {}, 2, schema="x")


def test_bad_constructor_arguments_name_the_problem(tmp_path):
    with pytest.raises(RecordingError, match="flush_interval_s"):
        SessionRecorder(io.BytesIO(), {}, flush_interval_s=0)
    with pytest.raises(RecordingError, match="compression"):
        SessionRecorder(io.BytesIO(), {}, compression="bz2")
    with pytest.raises(RecordingError, match="metadata"):
        SessionRecorder(io.BytesIO(), ["not", "a", "dict"])
    existing = tmp_path / "s.mcap"
    existing.write_bytes(b"precious")
    with pytest.raises(RecordingError, match="already exists"):
        SessionRecorder(existing, {})
    assert existing.read_bytes() == b"precious"


def test_concurrent_writers_lose_nothing():
    buf = io.BytesIO()
    rec = recorder(buf, flush_interval_s=0.05)

    def work(k):
        for i in range(400):
            rec.write(f"/t{k}", {"i": i}, k * 1_000_000 + i, schema="hapticalign.T")

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    rec.close()
    out = read_recording(buf.getvalue())
    for k in range(4):
        assert [m.message["i"] for m in out.messages(f"/t{k}")] == list(range(400))


@pytest.mark.parametrize("chunked", [True, False])
def test_timer_pushes_data_to_the_file_while_the_session_is_still_open(tmp_path, chunked):
    path = tmp_path / "open.mcap"
    rec = SessionRecorder(path, dict(META), flush_interval_s=0.2, chunked=chunked)
    try:
        for i in range(5):
            rec.write("/stylus", {"seq": i}, i + 1, schema="hapticalign.StylusState")
        deadline = time.monotonic() + 3.0
        while rec.stats()["flushes"] == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        snap = read_recording(path.read_bytes())  # the writer has not finished: no summary yet
        assert not snap.complete and "truncated" in snap.warnings[0]
        assert [m.message["seq"] for m in snap.messages("/stylus")] == list(range(5))
        assert snap.session["station"] == "bench-1"
        with pytest.raises(RecordingError, match="truncated"):
            read_recording(path, allow_truncated=False)
    finally:
        rec.close()
    done = read_recording(path)
    assert done.complete and done.count("/stylus") == 5
    assert rec.stats()["chunked"] is chunked


# --- the reader on bad files ---------------------------------------------------------------------


def _good_file() -> bytes:
    buf = io.BytesIO()
    with recorder(buf) as rec:
        for i in range(200):
            rec.write("/stylus", {"seq": i, "pad": "x" * 40}, i + 1, schema="hapticalign.StylusState")
    return buf.getvalue()


def test_reader_refuses_foreign_files(tmp_path):
    p = tmp_path / "session.mcap"
    p.write_text(json.dumps({"hello": "world"}))
    with pytest.raises(RecordingError, match="not an MCAP file"):
        read_recording(p)
    p.write_bytes(b"")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        read_recording(p)
    with pytest.raises(RecordingError, match="no such recording"):
        read_recording(tmp_path / "missing.mcap")
    # a valid MCAP written by something else
    other = io.BytesIO()
    w = Writer(other)
    w.start(profile="ros2", library="someone-else")
    w.finish()
    with pytest.raises(RecordingError, match="not a hapticalign session.*someone-else"):
        read_recording(other.getvalue())
    assert read_recording(other.getvalue(), require_session=False).complete


def test_reader_reports_a_damaged_chunk():
    data = bytearray(_good_file())
    reader = make_reader(io.BytesIO(bytes(data)))
    chunk = reader.get_summary().chunk_indexes[0]
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2
    data[middle] ^= 0xFF
    with pytest.raises(RecordingError, match="corrupt"):
        read_recording(bytes(data))


def test_reader_reports_a_damaged_record_length():
    data = bytearray(_good_file())
    reader = make_reader(io.BytesIO(bytes(data)))
    chunk = reader.get_summary().chunk_indexes[0]
    data[chunk.chunk_start_offset + 1 : chunk.chunk_start_offset + 9] = (2**40).to_bytes(8, "little")
    with pytest.raises(RecordingError, match=r"corrupt record at byte \d+: length"):
        read_recording(bytes(data))


def test_reader_recovers_what_a_truncated_file_holds():
    data = _good_file()
    reader = make_reader(io.BytesIO(data))
    summary = reader.get_summary()
    chunk = summary.chunk_indexes[0]
    # cut inside the summary: every message is still in the data section
    cut = read_recording(data[: len(data) - 20])
    assert not cut.complete and cut.count("/stylus") == 200
    # cut inside the only chunk: metadata survives, the messages of that chunk are gone
    cut = read_recording(data[: chunk.chunk_start_offset + 30])
    assert not cut.complete and cut.count("/stylus") == 0 and cut.session["station"] == "bench-1"
    assert "truncated" in cut.warnings[0]
    with pytest.raises(RecordingError, match="before the MCAP header"):
        read_recording(data[:12])


def test_a_full_disk_at_close_is_a_recording_error_not_a_bare_oserror(tmp_path, monkeypatch):
    rec = SessionRecorder(tmp_path / "s.mcap", {"station": "t"})
    rec.write("/status", {"state": "idle"}, 1, schema={"title": "status", "type": "object"})
    real_close = rec._stream.close

    def full_disk_close():
        real_close()
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(rec._stream, "close", full_disk_close)
    with pytest.raises(RecordingError, match="could not close the recording.*No space left"):
        rec.close()
    rec.close()  # idempotent after the failure


def test_pre_encoded_pose_messages_are_the_compact_json_of_the_foxglove_dicts():
    from hapticalign.recording.writer import encode_json

    rng = np.random.default_rng(2)
    names = [("world", "stylus"), ("device", "fingertip"), ('we"ird', "främé\\x")]
    for k, rot in enumerate(Rotation.random(200, random_state=rng)):
        pose = Pose(rot, rng.normal(size=3) * 10.0 ** rng.integers(-6, 3))
        parent, child = names[k % 3]
        t = int(rng.integers(0, 2**62))
        in_frame, transform = foxglove.pose_messages_json(pose, parent_frame=parent, child_frame=child, time_ns=t)
        assert in_frame == encode_json(foxglove.pose_in_frame(pose, frame_id=parent, time_ns=t), "x")
        assert transform == encode_json(
            foxglove.frame_transform(pose, parent_frame=parent, child_frame=child, time_ns=t), "x")
    bad = Pose(Rotation.identity(), [0.0, float("nan"), 0.0])
    with pytest.raises(RecordingError, match="NaN or inf"):
        foxglove.pose_messages_json(bad, parent_frame="world", child_frame="x", time_ns=1)
    with pytest.raises(RecordingError, match="negative"):
        foxglove.pose_messages_json(Pose.identity(), parent_frame="world", child_frame="x", time_ns=-1)


def test_pre_encoded_pose_messages_of_a_hand_worked_pose():
    """90 deg about +z at (1, -2, 0.5) m, 1.5 s + 1 ns: the Foxglove Time and pose fields, written out."""
    pose = Pose(Rotation.from_euler("z", 90, degrees=True), [1.0, -2.0, 0.5])
    in_frame, transform = foxglove.pose_messages_json(pose, parent_frame="world", child_frame="stylus",
                                                      time_ns=1_500_000_001)
    h = 0.5 ** 0.5
    stamp = {"sec": 1, "nsec": 500_000_001}
    want_pif = {"timestamp": stamp, "frame_id": "world",
                "pose": {"position": {"x": 1.0, "y": -2.0, "z": 0.5}, "orientation": {"x": 0.0, "y": 0.0, "z": h, "w": h}}}
    want_tf = {"timestamp": stamp, "parent_frame_id": "world", "child_frame_id": "stylus",
               "translation": {"x": 1.0, "y": -2.0, "z": 0.5}, "rotation": {"x": 0.0, "y": 0.0, "z": h, "w": h}}
    for got, want in ((json.loads(in_frame), want_pif), (json.loads(transform), want_tf)):
        assert _close(got, want)


def _close(got, want, tol=1e-12) -> bool:
    """Nested dicts equal, floats within tol (pytest.approx does not nest into dicts of dicts)."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and set(got) == set(want), (got, want)
        return all(_close(got[k], want[k], tol) for k in want)
    if isinstance(want, float):
        assert abs(got - want) <= tol, (got, want)
        return True
    assert got == want, (got, want)
    return True
