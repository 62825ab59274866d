"""The v1 frame protocol: test vectors, SI conversion, and the decoder's resynchronisation.

Expected bytes are built here with ``struct.pack`` from the layout tables in docs/protocol.md,
never with the encoder under test (the vector file is written by that encoder, so it is checked
against these bytes too).
"""
import json
import struct
import zlib
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hapticalign.core import Pose, StylusState
from hapticalign.drivers import protocol as p
from hapticalign.errors import FrameError
from support.paths import REPO

ROOT = REPO
VECTORS = json.loads((ROOT / "docs" / "protocol-vectors.json").read_text())["vectors"]
BY_KIND = {k: [v for v in VECTORS if v["kind"] == k] for k in ("frame", "hid", "stream")}


def spec_payload(f: dict) -> bytes:
    """docs/protocol.md "Payload, version 1", written out: content, buttons, status, reserved (u8 x4),
    sequence u32, device time i64, position f32 x3 (mm), rotation f32 x9 column-major, then the
    joint and gimbal angle groups (f32 x3 each, rad) the content bits announce; little-endian."""
    content = (1 if "joints_rad" in f else 0) | (2 if "gimbal_rad" in f else 0)
    out = struct.pack("<BBBBIq", content, f["buttons"], f["status"], 0, f["sequence"], f["device_time_ns"])
    out += struct.pack("<3f", *f["position_mm"]) + struct.pack("<9f", *f["rotation_cm"])
    for key in ("joints_rad", "gimbal_rad"):
        if key in f:
            out += struct.pack("<3f", *f[key])
    return out


def spec_body(f: dict, version: int = 1) -> bytes:
    """Version, length and payload: what the CRC covers."""
    payload = spec_payload(f)
    return struct.pack("<BB", version, len(payload)) + payload


def spec_frame(f: dict, version: int = 1) -> bytes:
    """Stream frame: sync A5 5A, body, CRC-32/ISO-HDLC (zlib.crc32) over the body, u32 little-endian."""
    body = spec_body(f, version)
    return b"\xa5\x5a" + body + struct.pack("<I", zlib.crc32(body))


def spec_hid_report(f: dict) -> bytes:
    """HID input report: id 0x01, the frame without its sync, zero-padded to 96 bytes."""
    body = spec_body(f)
    rep = b"\x01" + body + struct.pack("<I", zlib.crc32(body))
    return rep + bytes(96 - len(rep))


HOME = {"sequence": 0, "device_time_ns": 0, "position_mm": [0.0, -65.51, -88.11],
        "rotation_cm": [1, 0, 0, 0, 1, 0, 0, 0, 1], "buttons": 0, "status": 3}


def test_the_crc_is_the_documented_one():
    assert zlib.crc32(b"123456789") == 0xCBF43926  # the check value docs/protocol.md quotes


def test_hand_built_frames_have_the_documented_sizes():
    assert len(spec_frame(HOME)) == 72
    assert len(spec_frame({**HOME, "joints_rad": [0, 0, 0]})) == 84
    assert len(spec_frame({**HOME, "joints_rad": [0, 0, 0], "gimbal_rad": [0, 0, 0]})) == 96


@pytest.mark.parametrize("vec", [v for v in VECTORS if "fields" in v], ids=lambda v: v["name"])
def test_each_valid_vector_is_the_documented_layout_and_the_encoder_writes_it(vec):
    want = spec_hid_report(vec["fields"]) if vec["kind"] == "hid" else spec_frame(vec["fields"])
    assert bytes.fromhex(vec["hex"]) == want
    fr = p.Frame.from_json(vec["fields"])
    assert (p.encode_hid_report(fr) if vec["kind"] == "hid" else p.encode_frame(fr)) == want


def test_hand_built_frame_decodes_to_its_fields_in_si():
    f = {"sequence": 77, "device_time_ns": -5, "position_mm": [100.0, -20.0, 3.5],
         "rotation_cm": [0, 1, 0, -1, 0, 0, 0, 0, 1],  # 90 deg about +z: the pen's x axis along device +y
         "buttons": 2, "status": 1, "gimbal_rad": [0.5, -0.25, 1.0]}
    fr = p.decode_frame(spec_frame(f))
    s = fr.to_state(42)
    assert (s.sequence, s.device_time_ns, s.host_time_ns, s.buttons) == (77, -5, 42, 2)
    np.testing.assert_allclose(s.position, [0.1, -0.02, 0.0035], rtol=1e-6)
    np.testing.assert_allclose(s.orientation.apply([1, 0, 0]), [0, 1, 0], atol=1e-7)
    np.testing.assert_allclose(s.orientation.as_quat(), [0, 0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-7)
    assert np.all(np.isnan(s.joints_rad[:3]))
    np.testing.assert_allclose(s.joints_rad[3:], [0.5, -0.25, 1.0])
    assert p.decode_hid_report(spec_hid_report(f)).sequence == 77


@pytest.mark.parametrize("name, make, error", [
    ("crc", lambda: spec_frame(HOME)[:-1] + bytes([spec_frame(HOME)[-1] ^ 1]), "CRC mismatch"),
    ("version", lambda: spec_frame(HOME, version=2), "unsupported protocol version 2"),
    ("mirror", lambda: spec_frame({**HOME, "rotation_cm": [1, 0, 0, 0, 1, 0, 0, 0, -1]}), "orthonormal"),
    ("far", lambda: spec_frame({**HOME, "position_mm": [2000.0, 0, 0]}), "workspace"),
    ("hid_id", lambda: b"\x02" + spec_hid_report(HOME)[1:], "report id"),
])
def test_hand_built_bad_frames_raise_naming_the_fault(name, make, error):
    decode = p.decode_hid_report if name.startswith("hid") else p.decode_frame
    with pytest.raises(FrameError, match=error):
        decode(make())


def test_vector_file_is_what_the_generator_writes():
    r = subprocess.run([sys.executable, "-m", "hapticalign.drivers.vectors", "--check", str(ROOT / "docs/protocol-vectors.json")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


@pytest.mark.parametrize("vec", [v for v in VECTORS if "fields" in v], ids=lambda v: v["name"])
def test_valid_vectors_decode_to_their_fields_and_encode_back(vec):
    data = bytes.fromhex(vec["hex"])
    decode = p.decode_hid_report if vec["kind"] == "hid" else p.decode_frame
    frame = decode(data)
    assert frame.to_json() == vec["fields"]
    want = p.Frame.from_json(vec["fields"])
    assert (p.encode_hid_report(want) if vec["kind"] == "hid" else p.encode_frame(want)) == data


@pytest.mark.parametrize("vec", [v for v in VECTORS if "error" in v], ids=lambda v: v["name"])
def test_error_vectors_raise_frame_error_naming_the_fault(vec):
    decode = p.decode_hid_report if vec["kind"] == "hid" else p.decode_frame
    with pytest.raises(FrameError, match=vec["error"]):
        decode(bytes.fromhex(vec["hex"]))


def test_stream_vector_resyncs_to_every_intact_frame_fed_whole_or_byte_by_byte():
    vec = BY_KIND["stream"][0]
    data = bytes.fromhex(vec["hex"])
    whole = p.StreamDecoder()
    assert [f.sequence for f in whole.feed(data)] == vec["sequences"]
    assert whole.crc_failures >= 1 and whole.resyncs >= 1
    dec = p.StreamDecoder()
    got = []
    for i in range(len(data)):
        got += [f.sequence for f in dec.feed(data[i:i + 1])]
    assert got == vec["sequences"]


def test_column_major_millimetres_become_si_pose_in_device_frame():
    vec = next(v for v in VECTORS if v["name"] == "button1_rotated")
    state = p.decode_frame(bytes.fromhex(vec["hex"])).to_state(123)
    assert isinstance(state, StylusState)
    np.testing.assert_allclose(state.position, [0.0125, 0.03025, -0.004])
    # +90 deg about +y: the pen's z axis (third column) points along device +x
    np.testing.assert_allclose(state.orientation.apply([0, 0, 1]), [1, 0, 0], atol=1e-6)
    np.testing.assert_allclose(state.orientation.as_quat(), Rotation.from_euler("y", 90, degrees=True).as_quat(), atol=1e-6)
    assert state.buttons == p.BUTTON_1 and state.host_time_ns == 123 and state.device_time_ns == 1_000_000
    assert state.joints_rad is None


def test_joints_and_gimbal_become_six_angles_with_nan_for_a_missing_group():
    g = next(v for v in VECTORS if v["name"] == "gimbal_only")
    s = p.decode_frame(bytes.fromhex(g["hex"])).to_state(0)
    assert s.joints_rad.shape == (6,) and np.all(np.isnan(s.joints_rad[:3]))
    np.testing.assert_allclose(s.joints_rad[3:], [3.92, 1.75, -2.58], rtol=1e-6)


def test_pose_round_trip_through_the_wire_is_float32_exact_enough():
    rng = np.random.default_rng(1)
    for _ in range(50):
        pose = Pose(Rotation.random(random_state=rng), rng.uniform(-0.2, 0.2, 3))
        fr = p.frame_from_pose(7, 99, pose, 3, p.STATUS_CALIBRATED, rng.uniform(-2, 2, 6))
        s = p.decode_frame(p.encode_frame(fr)).to_state(0)
        np.testing.assert_allclose(s.position, pose.translation, atol=1e-7)  # 0.1 um
        assert np.degrees((s.orientation.inv() * pose.rotation).magnitude()) < 1e-4


def test_decoded_state_behaves_like_a_stylus_state():
    import dataclasses
    fr = p.frame_from_pose(1, 2, Pose(Rotation.from_euler("x", 10, degrees=True), [0.1, 0, 0]))
    s = fr.to_state(3)
    s2 = dataclasses.replace(s, host_time_ns=9)
    assert s2.host_time_ns == 9 and s2.sequence == 1
    np.testing.assert_allclose(s2.orientation.as_quat(), s.orientation.as_quat())
    np.testing.assert_allclose(s.T_D_P.translation, [0.1, 0, 0])


def test_random_bytes_raise_nothing_and_yield_no_frames():
    rng = np.random.default_rng(11)
    dec = p.StreamDecoder()
    frames = 0
    for _ in range(16):
        frames += len(dec.feed(rng.bytes(65536)))  # 1 MB here; 10 MB in `hapticalign bench drivers`
    assert frames == 0
    assert dec.bytes_skipped > 1_000_000 - p.MAX_FRAME_SIZE


def test_every_intact_frame_survives_random_bytes_around_it():
    rng = np.random.default_rng(5)
    sent, stream = [], bytearray()
    for i in range(500):
        stream += rng.bytes(int(rng.integers(0, 120)))
        if rng.random() < 0.3:  # a lone sync byte or a false header right before a real frame
            stream += b"\xa5" if rng.random() < 0.5 else b"\xa5\x5a\x01\x40"
        fr = p.frame_from_pose(i, i, Pose(Rotation.random(random_state=rng), rng.uniform(-0.1, 0.1, 3)))
        stream += p.encode_frame(fr)
        sent.append(i)
    dec = p.StreamDecoder()
    got, i = [], 0
    while i < len(stream):
        k = int(rng.integers(1, 200))
        got += [f.sequence for f in dec.feed(bytes(stream[i:i + k]))]
        i += k
    assert got == sent


def test_crc_valid_frames_of_another_version_are_counted_and_skipped():
    vec = next(v for v in VECTORS if v["name"] == "unsupported_version")
    ok = bytes.fromhex(next(v for v in VECTORS if v["name"] == "home_inkwell")["hex"])
    dec = p.StreamDecoder()
    frames = dec.feed(bytes.fromhex(vec["hex"]) + ok)
    assert [f.sequence for f in frames] == [0]
    assert dec.unsupported_version == 1 and "version 2" in dec.last_error


def test_hid_report_has_documented_id_and_size():
    fr = p.frame_from_pose(1, 2, Pose.identity())
    rep = p.encode_hid_report(fr)
    assert len(rep) == p.HID_REPORT_SIZE == 96 and rep[0] == p.HID_REPORT_ID == 1
    assert p.decode_hid_report(list(rep)).sequence == 1  # hidapi hands back a list of ints
