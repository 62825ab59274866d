"""/stylus/state records: the orientation is scipy's quaternion of the wire matrix, a hand-worked
frame records as the schema says, and a non-finite state is refused while the next is recorded."""
import io
import json
import math
import struct
import zlib

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hapticalign.drivers.decoded_state import rotation_cm
from hapticalign.core import Pose, StylusState
from hapticalign.recording import topics
from hapticalign.recording.writer import SessionRecorder, encode_json
from hapticalign.recording.reader import read_recording
from hapticalign.drivers import protocol as p
from hapticalign.errors import RecordingError


def _states():
    rng = np.random.default_rng(5)
    for k, rot in enumerate(Rotation.random(300, random_state=rng)):
        joints = None if k % 3 == 0 else rng.uniform(-2, 2, 6)
        pose = Pose(rot, rng.uniform(-0.2, 0.2, 3))
        frame = p.frame_from_pose(k * 7919, 1_000_000 * k - 5, pose, buttons=k % 4, joints_rad=joints)
        yield p.decode_frame(p.encode_frame(frame)).to_state(10**12 + k)
    # states that did not come off the wire: a plain StylusState and one with numpy scalars
    yield StylusState(3, 4, np.array([0.1, -0.0, 1e-5]), Rotation.from_euler("z", 90, degrees=True), 1, 2, 3)
    yield StylusState(np.int64(5), np.int64(6), [np.float64(0.25), 0.5, 0.75], Rotation.identity(), np.int64(2), 0, 9,
                      np.linspace(0, 1, 6))


def test_recorded_orientation_is_scipys_quaternion_of_the_wire_matrix():
    for s in list(_states())[:50]:
        m = np.array(rotation_cm(s)).reshape(3, 3, order="F")
        expected = Rotation.from_matrix(m, assume_valid=True).as_quat().tolist()
        assert topics.state_json(s)["orientation"] == expected


def test_a_hand_worked_state_records_these_numbers():
    """The record's fields against numbers worked by hand, from bytes built without the encoder
    (docs/protocol.md: the wire's column-major rotation, mm -> m): 90° about z is the matrix
    [[0, -1, 0], [1, 0, 0], [0, 0, 1]], quaternion (0, 0, sin 45°, cos 45°); translation (100, -50, 25) mm is (0.1, -0.05, 0.025) m."""
    # the frame built from docs/protocol.md's layout (as tests/drivers/test_protocol.py does): content 0,
    # buttons 1, status 3, reserved, sequence 7, device time 123 µs, position mm, rotation column-major
    payload = struct.pack("<BBBBIq", 0, 1, 3, 0, 7, 123_000) + struct.pack("<3f", 100.0, -50.0, 25.0)
    payload += struct.pack("<9f", 0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    body = struct.pack("<BB", 1, len(payload)) + payload
    st = p.decode_frame(b"\xa5\x5a" + body + struct.pack("<I", zlib.crc32(body))).to_state(10**12)
    rec = json.loads(encode_json(topics.state_json(st), "/stylus/state"))
    np.testing.assert_allclose(rec["position"], [0.1, -0.05, 0.025], atol=1e-12)
    h = math.sqrt(0.5)
    assert np.allclose(rec["orientation"], [0, 0, h, h], atol=1e-12) or np.allclose(rec["orientation"], [0, 0, -h, -h], atol=1e-12)
    assert rec["device_time_ns"] == 123_000 and rec["host_time_ns"] == 10**12 and rec["buttons"] == 1


def test_a_state_with_nan_joints_is_refused_by_the_recorder_and_the_next_one_recorded():
    arm_only = p.decode_frame(p.encode_frame(p.Frame(1, 10, (1.0, 2.0, 3.0), (1, 0, 0, 0, 1, 0, 0, 0, 1),
                                                     joints_rad=(0.1, 0.2, 0.3)))).to_state(20)
    assert math.isnan(arm_only.joints_rad[3])
    msg = topics.state_json(arm_only)
    buf = io.BytesIO()
    rec = SessionRecorder(buf, {}, flush_interval_s=10)
    with pytest.raises(RecordingError, match="'/stylus/state'.*NaN"):
        rec.write("/stylus/state", msg, 1, schema="hapticalign.StylusState")
    good = next(_states())
    rec.write("/stylus/state", topics.state_json(good), 2, schema="hapticalign.StylusState")
    rec.close()
    (m,) = read_recording(buf.getvalue()).messages("/stylus/state")
    assert m.message == topics.state_json(good)


def test_a_hand_worked_state_records_as_these_bytes():
    """A decoded wire frame (90 deg about device +z: the pen's x axis along device +y; 12.5, -25, 50 mm)
    becomes this record, written out here from the StylusState schema: metres, quaternion x, y, z, w."""
    frame = p.Frame(42, -7, (12.5, -25.0, 50.0), (0, 1, 0, -1, 0, 0, 0, 0, 1), buttons=1, status=2)  # status -> flags
    s = p.decode_frame(p.encode_frame(frame)).to_state(1_000)
    h = math.sqrt(0.5)
    want = ('{"device_time_ns":-7,"host_time_ns":1000,"position":[0.0125,-0.025,0.05],'
            f'"orientation":[0.0,0.0,{h!r},{h!r}],"buttons":1,"flags":2,"sequence":42}}')
    g = json.loads(encode_json(topics.state_json(s), "/stylus/state"))
    w = json.loads(want)
    assert {k: v for k, v in g.items() if k not in ("position", "orientation")} == \
        {k: v for k, v in w.items() if k not in ("position", "orientation")}
    assert g["position"] == pytest.approx(w["position"], abs=1e-12)
    assert g["orientation"] == pytest.approx(w["orientation"], abs=1e-12)
