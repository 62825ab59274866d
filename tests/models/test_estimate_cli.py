"""``hapticalign estimate``: the JSON Lines contract (order, error lines, exit codes, conventions)."""
import io
import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from support.estimators import make_session
from support.frames import (CASE_IDS, CASES, app_session, hand_written_openxr_session, internal_from_app,
                            mirrored_to_unity, quat_angle_deg)
from hapticalign.cli import main
from hapticalign.core import Pose
from hapticalign.stylus import NOMINAL_FINGERTIP_OFFSET_P


def session_json(presses, world, *, with_fingertip_orientation=True):
    return app_session(presses, world, with_fingertip_orientation=with_fingertip_orientation)


def run_cli(argv, stdin_text, monkeypatch, capsys):
    monkeypatch.setattr(sys, "stdin", io.StringIO(stdin_text))
    rc = main(["estimate", *argv])
    cap = capsys.readouterr()
    lines = [json.loads(line) for line in cap.out.splitlines()]
    return rc, lines, cap.err


@pytest.fixture
def sessions():
    rng = np.random.default_rng(0)
    return [make_session(rng, n) for n in (6, 9, 7)]


def assert_pose_close(line, truth: Pose, world):
    p, r = internal_from_app(line["position"], line["orientation"], world)
    assert np.linalg.norm(p - truth.translation) < 1e-4
    assert np.degrees((truth.rotation.inv() * Rotation.from_matrix(r)).magnitude()) < 0.01


def test_one_line_out_per_line_in_with_errors_in_place(sessions, monkeypatch, capsys):
    good = [json.dumps(session_json(p, "openxr")) for p, _, _ in sessions]
    short = json.dumps({"presses": session_json(sessions[0][0], "openxr")["presses"][:4]})
    bad_q = session_json(sessions[1][0], "openxr")
    bad_q["presses"][2]["pen_orientation"] = [0, 0, 0, 0]
    text = "\n".join([good[0], "{not json", short, good[1], "", json.dumps(bad_q), "[1, 2]", good[2]]) + "\n"
    rc, lines, _ = run_cli([], text, monkeypatch, capsys)
    assert rc == 1
    assert len(lines) == 8
    assert [("error" in x) for x in lines] == [False, True, True, False, True, True, True, False]
    assert "not valid JSON" in lines[1]["error"]
    assert "too few presses: 4" in lines[2]["error"]
    assert "empty line" in lines[4]["error"]
    assert "press 3.pen_orientation" in lines[5]["error"]
    assert "presses" in lines[6]["error"]
    for line, (_, truth, _) in zip([lines[0], lines[3], lines[7]], sessions):
        assert_pose_close(line, truth, "openxr")
        assert line["method"] == "geometric"
        assert len(line["position_std_m"]) == 3 and len(line["rotation_std_deg"]) == 3
        assert line["outliers"] == [] and isinstance(line["warnings"], list)
        assert np.array(line["covariance"]).shape == (6, 6)


def test_exit_zero_when_every_line_got_a_pose(sessions, monkeypatch, capsys):
    text = "".join(json.dumps(session_json(p, "openxr")) + "\n" for p, _, _ in sessions)
    rc, lines, _ = run_cli(["--method", "deterministic", "-"], text, monkeypatch, capsys)
    assert rc == 0 and len(lines) == 3
    for line, (_, truth, _) in zip(lines, sessions):
        assert line["method"] == "deterministic"
        assert_pose_close(line, truth, "openxr")


def test_unity_and_openxr_inputs_give_the_same_physical_pose(monkeypatch, capsys):
    from hapticalign.models.estimators import FingertipNoiseModel

    rng = np.random.default_rng(9)
    presses, _, _ = make_session(rng, 8, noise=FingertipNoiseModel())
    for method in ("geometric", "deterministic"):
        out = {}
        for world in ("openxr", "unity"):
            rc, lines, _ = run_cli(["--world", world, "--method", method], json.dumps(session_json(presses, world)) + "\n", monkeypatch, capsys)
            assert rc == 0
            out[world] = lines[0]
        p_o, r_o = internal_from_app(out["openxr"]["position"], out["openxr"]["orientation"], "openxr")
        p_u, r_u = internal_from_app(out["unity"]["position"], out["unity"]["orientation"], "unity")
        np.testing.assert_allclose(p_o, p_u, atol=1e-8)
        np.testing.assert_allclose(r_o, r_u, atol=1e-8)
        # Unity is OpenXR's mirror on both sides: quaternion (-x, -y, z, w).
        qo, qu = out["openxr"]["orientation"], out["unity"]["orientation"]
        assert quat_angle_deg([-qo[0], -qo[1], qo[2], qo[3]], qu) < 1e-6
        # Both conventions label right, up and forward/back as x, y, z: the same σ per axis.
        np.testing.assert_allclose(out["openxr"]["position_std_m"], out["unity"]["position_std_m"], rtol=1e-6)
        np.testing.assert_allclose(out["openxr"]["rotation_std_deg"], out["unity"]["rotation_std_deg"], rtol=1e-6)
        # Unity's mirror is a z flip of OpenXR: the device's z coordinate flips sign.
        np.testing.assert_allclose(np.array(out["unity"]["position"]) * [1, 1, -1], out["openxr"]["position"], atol=1e-9)


def test_deterministic_without_fingertip_orientation_is_an_error_line(sessions, monkeypatch, capsys):
    presses = sessions[0][0]
    text = json.dumps(session_json(presses, "openxr", with_fingertip_orientation=False)) + "\n"
    rc, lines, _ = run_cli(["--method", "deterministic"], text, monkeypatch, capsys)
    assert rc == 1 and "press 1.fingertip_orientation: missing" in lines[0]["error"]
    rc, lines, _ = run_cli([], text, monkeypatch, capsys)
    assert rc == 0 and "position" in lines[0]


def test_ids_are_echoed_and_nan_never_reaches_the_output(sessions, monkeypatch, capsys):
    obj = session_json(sessions[1][0], "openxr")
    obj["id"] = "s-17"
    obj["presses"][3]["fingertip_position"] = [5.0, 5.0, 5.0]  # gross: dropped as an outlier
    rc, lines, _ = run_cli([], json.dumps(obj) + "\n", monkeypatch, capsys)
    assert rc == 0
    assert lines[0]["id"] == "s-17"
    assert lines[0]["outliers"] == [3] and lines[0]["residuals_m"][3] is None
    obj["presses"][0]["hmd_position"] = [float("nan"), 0, 0]
    rc, lines, _ = run_cli([], json.dumps(obj) + "\n", monkeypatch, capsys)
    assert rc == 1 and lines[0]["id"] == "s-17" and "press 1.hmd_position" in lines[0]["error"]


@pytest.mark.parametrize(
    "argv,message",
    [
        (["--method", "nope"], "unknown estimation method 'nope'"),
        (["--world", "ros"], "unknown --world 'ros'"),
        (["--world", "internal"], "unknown --world 'internal'"),
        (["--model", "m.onnx"], "takes no --model"),
        (["/nonexistent/sessions.jsonl"], "cannot read /nonexistent/sessions.jsonl"),
    ],
)
def test_usage_errors_exit_2_without_output(argv, message, monkeypatch, capsys):
    rc, lines, err = run_cli(argv, "", monkeypatch, capsys)
    assert rc == 2 and lines == [] and message in err


def test_console_script_reads_a_file(tmp_path, sessions):
    path = tmp_path / "in.jsonl"
    path.write_text(json.dumps(session_json(sessions[0][0], "unity")) + "\n" + "garbage\n")
    res = subprocess.run(
        [sys.executable, "-m", "hapticalign", "estimate", "--world", "unity", str(path)], capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 1, res.stderr
    lines = [json.loads(x) for x in res.stdout.splitlines()]
    assert len(lines) == 2 and "position" in lines[0] and "error" in lines[1]
    assert "Traceback" not in res.stderr
    assert_pose_close(lines[0], sessions[0][1], "unity")
    bad = subprocess.run([sys.executable, "-m", "hapticalign", "estimate", "--bogus"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2


def test_bytes_that_are_not_utf8_spoil_only_their_line(sessions):
    good = json.dumps(session_json(sessions[0][0], "openxr")).encode()
    res = subprocess.run(
        [sys.executable, "-m", "hapticalign", "estimate"], input=b'{"presses": [\xff\xfe]}\n' + good + b"\n",
        capture_output=True, timeout=60,
    )
    lines = [json.loads(x) for x in res.stdout.decode().splitlines()]
    assert res.returncode == 1 and len(lines) == 2
    assert "error" in lines[0] and "position" in lines[1]


@pytest.mark.parametrize("method", ["geometric", "deterministic"])
@pytest.mark.parametrize("world", ["openxr", "unity"])
@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_hand_written_sessions_give_the_hand_worked_pose(case, world, method, monkeypatch, capsys):
    """Presses built from the physical chain alone, in OpenXR and by the mirror in Unity, come back
    as the worked example's base_pose within 1 mm / 0.5 deg, in the caller's convention."""
    session = hand_written_openxr_session(case["base_pose"]["openxr"], NOMINAL_FINGERTIP_OFFSET_P)
    if world == "unity":
        session = mirrored_to_unity(session)
    rc, lines, err = run_cli(["--world", world, "--method", method], json.dumps(session) + "\n", monkeypatch, capsys)
    assert rc == 0, (err, lines)
    want = case["base_pose"][world]
    assert np.linalg.norm(np.subtract(lines[0]["position"], want["position_m"])) < 1e-3
    assert quat_angle_deg(lines[0]["orientation"], want["quat_xyzw"]) < 0.5
    assert lines[0]["frame_contract"] == 2
