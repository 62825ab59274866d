"""Incoming zenoh payloads: size cap, strict JSON, schemas, finite values, convention -> internal."""
import json

import jsonschema
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from support.frames import CASE_IDS, CASES, quat_angle_deg, quat_matrix
from hapticalign.drivers.decoded_state import rotation_cm
from hapticalign import conventions
from hapticalign.core import Estimate, Pose
from hapticalign.daemon.wire import payloads
from hapticalign.daemon.wire.payloads import PayloadError, parse_fingertip, parse_hmd

CAP = 4096


def fing(obj, conv="openxr"):
    return parse_fingertip(json.dumps(obj).encode(), convention=conv, host_time_ns=7, max_bytes=CAP)


def test_hmd_openxr_and_unity_to_internal():
    # 1 m straight ahead: -z in OpenXR, +z in Unity, +x internally.
    for conv, pos in (("openxr", [0, 0, -1]), ("unity", [0, 0, 1])):
        s = parse_hmd(json.dumps({"t_ns": 5, "position": pos, "orientation": [0, 0, 0, 1]}).encode(),
                      convention=conv, host_time_ns=9, max_bytes=CAP)
        assert np.allclose(s.position, [1, 0, 0]) and s.source_time_ns == 5 and s.host_time_ns == 9
        # The identity view looks along its -z: forward, internal +x; its +y is up, internal +z.
        np.testing.assert_allclose(s.orientation.apply([0, 0, -1]), [1, 0, 0], atol=1e-12)
        np.testing.assert_allclose(s.orientation.apply([0, 1, 0]), [0, 0, 1], atol=1e-12)


@pytest.mark.parametrize("conv", ["openxr", "unity"])
@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_a_fingertip_joint_comes_in_as_the_worked_example(case, conv):
    """The daemon's fast path on an index-tip joint pose typed in from the frame contract."""
    ext, want = case["fingertip"][conv], case["fingertip"]["internal"]
    s = fing({"t_ns": 1, "position": ext["position_m"], "orientation": ext["quat_xyzw"], "tracked": True,
              "joint": "XR_HAND_JOINT_INDEX_TIP_EXT", "hand": "right", "radius_m": 0.0095}, conv=conv)
    np.testing.assert_allclose(s.position, want["position_m"], atol=1e-9)
    assert quat_angle_deg(s.quat_xyzw, want["quat_xyzw"]) < 1e-4


def test_optional_joint_fields_are_checked():
    base = {"t_ns": 1, "position": [0, 0, -0.5], "tracked": True}
    for good in ({"joint": 10}, {"joint": "IndexTip"}, {"hand": "left"}, {"radius_m": 0.01}):
        fing({**base, **good})
    for bad in ({"joint": 9}, {"joint": "thumb_tip"}, {"hand": "both"}, {"radius_m": -0.01}, {"radius_m": "8mm"}):
        with pytest.raises(PayloadError) as e:
            fing({**base, **bad})
        assert e.value.reason == "schema", bad


def test_fingertip_fields():
    q = Rotation.from_euler("z", 30, degrees=True).as_quat().tolist()
    s = fing({"t_ns": 1, "position": [0.1, 0.2, -0.3], "orientation": q, "tracked": True, "confidence": 0.8, "seq": 4})
    # OpenXR (x right, y up, -z forward) -> internal (forward, left, up) = (-z, -x, y), by hand
    assert np.allclose(s.position, [0.3, -0.1, 0.2])
    assert s.tracked and s.confidence == 0.8 and s.seq == 4 and s.orientation is not None
    # an untracked sample may leave the position out
    s = fing({"t_ns": 2, "tracked": False})
    assert not s.tracked


@pytest.mark.parametrize("raw, reason", [
    (b"not json at all", "not_json"),
    (b"\xff\xfe\x00", "not_json"),
    (b'{"t_ns": 1, "tracked": true', "not_json"),
    (b'[1, 2, 3]', "schema"),
    (b'{"t_ns": 1, "tracked": true}', "schema"),                      # tracked needs a position
    (b'{"t_ns": "1", "position": [0, 0, 0], "tracked": true}', "schema"),
    (b'{"t_ns": 1, "position": [0, 0], "tracked": true}', "schema"),
    (b'{"t_ns": 1, "position": [0, 0, 0], "tracked": true, "extra": 1}', "schema"),
    (b'{"t_ns": 1, "position": [0, 0, 0], "tracked": true, "confidence": 2}', "schema"),
    (b'{"t_ns": 1, "position": [NaN, 0, 0], "tracked": true}', "non_finite"),
    (b'{"t_ns": 1, "position": [Infinity, 0, 0], "tracked": true}', "non_finite"),
    (b'{"t_ns": 1, "position": [1e999, 0, 0], "tracked": true}', "non_finite"),
    (b'{"t_ns": 1, "position": [0, 0, 500], "tracked": true}', "value"),   # mm sent as m
    (b'{"t_ns": 1, "position": [0, 0, 0], "orientation": [0, 0, 0, 2], "tracked": true}', "value"),
    (b'{"t_ns": 1, "position": [1' + b"0" * 400 + b', 0, 0], "tracked": true}', "value"),   # beyond any float
    (b'{"t_ns": 1, "position": [0, 0, 0], "orientation": [0, 0, 0, 1' + b"0" * 400 + b'], "tracked": true}', "value"),
    (b'{"t_ns": 1, "position": [0, 0, 0], "tracked": true, "pad": "' + b"x" * CAP + b'"}', "too_large"),
])
def test_malformed_rejected_with_reason(raw, reason):
    with pytest.raises(PayloadError) as e:
        parse_fingertip(raw, convention="openxr", host_time_ns=0, max_bytes=CAP)
    assert e.value.reason == reason
    assert str(e.value)


def test_deeply_nested_json_is_not_json_not_a_crash():
    raw = b"[" * 100000 + b"]" * 100000
    with pytest.raises(PayloadError) as e:
        parse_hmd(raw, convention="openxr", host_time_ns=0, max_bytes=10**6)
    assert e.value.reason in ("not_json", "schema")


def test_outgoing_messages_match_their_schemas_and_round_trip():
    truth = Pose(Rotation.from_euler("xyz", [5, -10, 170], degrees=True), np.array([0.4, 0.05, -0.3]))
    est = Estimate(pose=truth, method="geometric", position_std_m=np.array([0.001, 0.002, 0.003]),
                   rotation_std_deg=np.array([0.1, 0.2, 0.3]), residuals_m=np.array([0.001, np.nan, 0.002]), outliers=[1])
    for conv in ("openxr", "unity"):
        msg = payloads.base_pose_message(est, convention=conv, station="s", session_id="x", n_presses=7, final=True,
                                         t_ns=1, unix_time_ns=2, model_sha256=None)
        jsonschema.validate(msg, payloads.schema("base_pose"))
        assert msg["residuals_m"][1] is None
        back = payloads.pose_from_message(json.loads(payloads.encode(msg)), convention=conv)
        assert np.allclose(back.as_matrix(), truth.as_matrix(), atol=1e-12)
        st = payloads.stylus_message(truth, convention=conv, host_time_ns=3, device_time_ns=4, buttons=1)
        jsonschema.validate(st, payloads.schema("stylus"))
    with pytest.raises(ValueError):
        payloads.encode({"x": float("nan")})


@pytest.mark.parametrize("conv", ["openxr", "unity"])
@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_published_messages_are_the_worked_examples(case, conv):
    """base_pose and stylus messages, literally: the hand-worked pose in the app's convention."""
    base = case["base_pose"]["internal"]
    T_W_D = Pose.from_quat(base["position_m"], base["quat_xyzw"])
    est = Estimate(pose=T_W_D, method="geometric", position_std_m=np.full(3, 0.001), rotation_std_deg=np.full(3, 0.1))
    msg = payloads.base_pose_message(est, convention=conv, station="s", session_id="x", n_presses=7, final=True,
                                     t_ns=1, unix_time_ns=2, model_sha256=None)
    want = case["base_pose"][conv]
    np.testing.assert_allclose(msg["position"], want["position_m"], atol=1e-9)
    assert quat_angle_deg(msg["orientation"], want["quat_xyzw"]) < 1e-4 and msg["frame_contract"] == 2
    pen = case["stylus"]["T_D_P"]
    T_D_P = Pose.from_quat(pen["position_m"], pen["quat_xyzw"])
    want = case["stylus"][conv]
    for st in (payloads.stylus_message(T_W_D @ T_D_P, convention=conv, host_time_ns=3, device_time_ns=4, buttons=1),
               json.loads(payloads.encode(payloads.StylusProjector(T_W_D, conv).project(
                   pen["position_m"], pen["quat_xyzw"], host_time_ns=3, device_time_ns=4, buttons=1))),
               payloads.StylusProjector(T_W_D, conv).project_matrix(      # the wire-matrix fast path
                   pen["position_m"], quat_matrix(pen["quat_xyzw"]), host_time_ns=3, device_time_ns=4, buttons=1)):
        np.testing.assert_allclose(st["position"], want["position_m"], atol=1e-9)
        assert quat_angle_deg(st["orientation"], want["quat_xyzw"]) < 1e-4 and st["frame_contract"] == 2


def test_every_schema_is_a_valid_json_schema():
    from importlib import resources

    names = [p.name[:-5] for p in resources.files("hapticalign.schemas").iterdir() if p.name.endswith(".json")]
    assert {"hmd", "fingertip", "base_pose", "status", "stylus", "command"} <= set(names)
    titles = set()
    for n in names:
        s = payloads.schema(n)
        jsonschema.validators.validator_for(s).check_schema(s)
        assert s["title"] not in titles, f"schema title {s['title']} used twice"
        titles.add(s["title"])


@pytest.mark.parametrize("conv", ["openxr", "unity", "internal"])
def test_stylus_projector_matches_the_general_conversion(conv):
    cal = Pose(Rotation.from_euler("xyz", [3, -8, 171], degrees=True), np.array([0.45, 0.02, -0.31]))
    proj = payloads.StylusProjector(cal, conv)
    for k in range(5):
        T_D_P = Pose(Rotation.from_euler("xyz", [20 * k, -10, 7 * k], degrees=True), np.array([0.01 * k, 0.05, -0.02]))
        fast = proj(T_D_P, host_time_ns=1, device_time_ns=2, buttons=3)
        ref = payloads.stylus_message(cal @ T_D_P, convention=conv, host_time_ns=1, device_time_ns=2, buttons=3)
        assert np.allclose(fast["position"], ref["position"], atol=1e-12)
        q1, q2 = np.array(fast["orientation"]), np.array(ref["orientation"])
        assert min(np.abs(q1 - q2).max(), np.abs(q1 + q2).max()) < 1e-9
        jsonschema.validate(fast, payloads.schema("stylus"))


@pytest.mark.parametrize("conv", ["openxr", "unity", "internal"])
def test_incoming_rotation_matches_the_conventions_module(conv):
    for r in Rotation.random(10, random_state=3):
        q = r.as_quat().tolist()
        s = parse_hmd(json.dumps({"t_ns": 1, "position": [0.1, 0.2, 0.3], "orientation": q}).encode(),
                      convention=conv, host_time_ns=0, max_bytes=CAP)
        ref = conventions.orientation_to_internal(Rotation.from_quat(q), conv)
        assert (s.orientation.inv() * ref).magnitude() < 1e-9


@pytest.mark.parametrize("conv", ["openxr", "unity", "internal"])
def test_stylus_projector_from_a_decoded_states_wire_quaternion_and_matrix(conv):
    # the daemon's path: position and the wire quaternion of a decoded state
    from hapticalign.drivers import protocol

    cal = Pose(Rotation.from_euler("xyz", [-12, 33, -95], degrees=True), np.array([-0.2, 0.4, 1.1]))
    proj = payloads.StylusProjector(cal, conv)
    for k, rot in enumerate(Rotation.random(200, random_state=4)):
        T_D_P = Pose(rot, np.array([0.1, -0.05, 0.02]) * (k % 7 - 3))
        s = protocol.decode_frame(protocol.encode_frame(protocol.frame_from_pose(k, 9, T_D_P))).to_state(1)
        fast = proj.project(s.position, s.quat_xyzw, host_time_ns=1, device_time_ns=2, buttons=3)
        wire = proj.project_matrix(s.position, np.array(rotation_cm(s)).reshape(3, 3, order="F"), host_time_ns=1,
                                   device_time_ns=2, buttons=3)
        ref = payloads.stylus_message(cal @ s.T_D_P, convention=conv, host_time_ns=1, device_time_ns=2, buttons=3)
        assert fast.keys() == ref.keys() == wire.keys() and fast["convention"] == conv
        qw = np.array(wire["orientation"])
        assert np.allclose(wire["position"], ref["position"], atol=1e-12)
        assert min(np.abs(qw - np.array(ref["orientation"])).max(), np.abs(qw + np.array(ref["orientation"])).max()) < 1e-6
        assert np.allclose(fast["position"], ref["position"], atol=1e-12)
        q1, q2 = np.array(fast["orientation"]), np.array(ref["orientation"])
        assert min(np.abs(q1 - q2).max(), np.abs(q1 + q2).max()) < 1e-9
        assert all(type(v) is float for v in fast["position"] + fast["orientation"])
    jsonschema.validate(fast, payloads.schema("stylus"))


def test_a_stylus_message_with_a_nan_is_refused_not_published():
    cal = Pose(Rotation.from_euler("xyz", [5, 6, 7], degrees=True), np.array([0.3, 0.2, -0.1]))
    msg = payloads.StylusProjector(cal, "openxr").project([0.01, -0.2, 1e-7], [0, 0, 0, 1], host_time_ns=1,
                                                           device_time_ns=2, buttons=0)
    with pytest.raises(ValueError):
        payloads.encode(dict(msg, position=[0.0, float("nan"), 0.0]))
