"""`hapticalign demo` end to end: scene and daemon as separate processes over a real pty and zenoh on
loopback, this test's process reading the result; the session MCAP read back with the mcap reader."""
import json
import subprocess
import sys

import numpy as np
import pytest
from mcap.reader import make_reader
from scipy.spatial.transform import Rotation

from hapticalign.demo.summary import format_summary
from hapticalign.recording.reader import read_recording
from support.physics import accepted_presses, assert_pose_explains_presses

# The axis map written out (frame contract, docs/conventions.md): internal x forward, y left, z up;
# OpenXR x right, y up, -z forward. p_internal = M p_openxr; a world pose's rotation R_W_D changes
# only on its world side: R_internal = M R_openxr ({D} keeps its OpenHaptics axes).
M = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
SEED = 3


def true_T_W_D():
    """The demo scene's true device pose, from the simulated world itself (the scene builds this
    Scenario from ``--seed 3``, desk placement, 8 presses, low noise): R (internal), p (m)."""
    from hapticalign.sim_devices.physical.noise import NoiseProfile
    from hapticalign.sim_devices.physical.scenario import Scenario

    truth = Scenario(SEED, placement="desk", n_presses=8, noise=NoiseProfile.low()).truth
    return truth.rotation, np.asarray(truth.translation)


def _final_message(mcap_path) -> dict:
    """The final /base_pose message exactly as the daemon published it, read with the mcap reader."""
    with open(mcap_path, "rb") as f:
        msgs = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=["/base_pose"])]
    final = [m for m in msgs if m.get("final")]
    assert final, "no final /base_pose in the recording"
    assert final[-1]["convention"] == "openxr"
    return final[-1]


def published_final_pose(mcap_path):
    """The final /base_pose's pose (OpenXR): rotation, position (m)."""
    final = _final_message(mcap_path)
    return Rotation.from_quat(final["orientation"]), np.asarray(final["position"])


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("demo")
    # --restart: one demo run serves the restart test too (the restart comes after everything else)
    # the low profile (1 mm white jitter): the checks below hold the pose to millimetres
    proc = _demo("--json", "--seed", str(SEED), "--noise", "low", "--record-dir", str(tmp), "--station", "test-demo",
                 "--restart")
    return proc, tmp


def _demo(*args, timeout=90):
    return subprocess.run([sys.executable, "-m", "hapticalign", "demo", *args],
                          capture_output=True, text=True, timeout=timeout)


def test_demo_calibrates_end_to_end_and_records_the_session(demo_run):
    proc, tmp_path = demo_run
    assert proc.returncode == 0, proc.stdout + proc.stderr
    r = json.loads(proc.stdout, parse_constant=lambda c: pytest.fail(f"--json printed {c}, not JSON"))
    assert r["ok"] and r["elapsed_s"] < 60 and r["noise"] == "low"
    assert {"truth", "estimate", "mcap", "oracle"} <= set(r)
    # the oracle (a rigid fit with the true fingertip offset) on 1 mm jitter: about a millimetre
    assert r["oracle"]["position_error_mm"] < 3.0 and r["oracle"]["rotation_error_deg"] < 2.0
    est = r["estimate"]
    # 8 scripted presses; on a starved machine the pty can drop a whole press, and the user's
    # button-2 tap then finishes the session with the presses that arrived (at least 6)
    assert est["received_over_zenoh"] and 6 <= est["n_presses"] <= 8 and est["method"] == "geometric"
    # low-noise scene (figures measured 3.7-6.9 mm, ~1 deg): the position the daemon published,
    # mapped here, lands within 10 mm of the simulated world's truth; the demo's own figure agrees
    R_true, p_true = true_T_W_D()
    _, p_pub = published_final_pose(r["mcap"])
    err_mm = np.linalg.norm(M @ p_pub - p_true) * 1e3
    assert err_mm < 10, (err_mm, est)
    assert abs(err_mm - est["position_error_mm"]) < 0.05
    # the presses in the recording are the ones the daemon estimated from: same method, same answer
    again = r["methods"]["geometric"]
    assert abs(again["position_error_mm"] - est["position_error_mm"]) < 0.05
    assert r["methods"]["deterministic"]["ok"]
    accepted = [p for p in r["presses"] if p["accepted"]]
    assert len(accepted) == est["n_presses"] and all("residual_mm" in p for p in accepted)

    rec = read_recording(r["mcap"])
    assert rec.complete and r["mcap"].startswith(str(tmp_path))
    assert rec.session["station"] == "test-demo"
    assert rec.count("/capture") == len(r["presses"]) and rec.count("/base_pose") >= 1
    assert rec.topics["/tf"].schema == "foxglove.FrameTransform"
    # physics: the published pose, as an XR app reads it, explains the presses it came from
    final = [m.message for m in rec.messages("/base_pose") if m.message["final"]][-1]
    assert final["convention"] == "openxr" and final["frame_contract"] == 2
    assert_pose_explains_presses(final, accepted_presses(rec), median_mm=15.0, max_mm=30.0)
    # the 1 kHz stylus stream is recorded from the pre-roll to the end, each state once; frames the
    # pty dropped while the daemon was busy are the driver's to count (device stats), not a recorder
    # loss, and log times are the driver's host stamps (their order is the driver's business)
    seqs = sorted(m.message["sequence"] for m in rec.messages("/stylus/state"))
    assert len(seqs) > 5000 and len(set(seqs)) == len(seqs)
    assert len(seqs) >= 0.8 * (seqs[-1] - seqs[0] + 1)
    assert rec.count("/xr/hmd") > 300 and rec.count("/xr/fingertip") > 150

    links = r["links"]
    assert links["hmd_published"] > 300 and links["touch_frames_written"] > 5000

    text = format_summary(r)
    assert "truth" in text and "estimate" in text and r["mcap"] in text and "OK in" in text


def test_demo_exits_non_zero_and_says_why_when_a_part_fails(tmp_path):
    proc = _demo("--seed", "3", "--record-dir", str(tmp_path), "--station", "test-demo-fail", "--method", "nosuch",
                 timeout=60)
    assert proc.returncode == 1
    assert "FAILED" in proc.stdout and "daemon exited early" in proc.stdout
    assert "nosuch" in proc.stdout  # the daemon's own error is shown


def test_demo_publishes_the_true_orientation_by_the_frame_contract(demo_run):
    proc, _ = demo_run
    assert proc.returncode == 0, proc.stdout + proc.stderr
    r = json.loads(proc.stdout)
    R_pub, _ = published_final_pose(r["mcap"])
    R_true, _ = true_T_W_D()
    err = M_rot() * R_pub * R_true.inv()
    err_deg = np.degrees(err.magnitude())
    # Within 3σ per {W} axis of the σ the daemon published with the pose (its calibrated claim, as
    # test_golden holds the golden estimates), and within 3° in all. One seed is one draw: seed 3
    # gave 1.8-2.5° in runs at 22:44-23:25 UTC (σ ≈ 1.6, 1.5, 1.3° per axis); over 12-24 low-noise
    # desk sessions captured the daemon's way the rotation error is 1.26-1.30° RMS (docs/demo.md).
    final = _final_message(r["mcap"])
    dtheta = np.abs(M.T @ np.degrees(err.as_rotvec()))          # back onto the published (OpenXR) axes
    assert np.all(dtheta <= 3 * np.asarray(final["rotation_std_deg"])), (dtheta, final["rotation_std_deg"])
    assert err_deg < 3.0, err_deg
    assert abs(err_deg - r["estimate"]["rotation_error_deg"]) < 0.05
    # physics: the desk is level (1-2 deg tilt), so the device's +y (up) is the OpenXR world's +y (up)
    up = R_pub.apply([0.0, 1.0, 0.0])
    assert np.degrees(np.arccos(np.clip(up[1], -1, 1))) < 5, up


def M_rot():
    return Rotation.from_matrix(M)


def test_demo_restart_publishes_the_stored_calibration_again(demo_run):
    proc, _ = demo_run
    assert proc.returncode == 0, proc.stdout + proc.stderr
    r = json.loads(proc.stdout)
    x = r["restart"]
    # the daemon started again on the same state dir: the pose just made (to 1e-9), restored: true
    assert x["ok"] and x["same_pose"] and x["session_id"] == r["estimate"]["session_id"] and x["age_s"] > 0
    # the demo's app keeps an anchor: the pose is bound to it, and the same id brings it back
    assert x["daemon_exit"] == 0 and x["world_id"] == "demo-anchor"
    # physics: that pose is the calibration's, near the scene's true placement (low noise)
    assert r["estimate"]["position_error_mm"] < 20 and r["estimate"]["rotation_error_deg"] < 5
    assert "restart   the stored calibration came back" in format_summary(r)


def test_demo_recording_says_the_apps_world(demo_run):
    # the recording Foxglove opens: every HMD sample carries the app's anchor, and the final pose is
    # bound to that world (the simulated headset sends it; the daemon binds the calibration to it)
    proc, _ = demo_run
    assert proc.returncode == 0, proc.stdout + proc.stderr
    r = json.loads(proc.stdout)
    with open(r["mcap"], "rb") as f:
        hmd = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=["/xr/hmd"])]
    assert hmd and {m.get("world_id") for m in hmd} == {"demo-anchor"}
    final = _final_message(r["mcap"])
    assert final["world_id"] == "demo-anchor" and final["stale"] is False and final["restored"] is False


def test_a_starved_device_is_named_with_how_much_and_what_to_do():
    """The demo's diagnosis from the scene's own counters, written out here: 30 % of the Touch's
    ticks skipped, or a fifth of the headset's samples lost, is starvation; 1 % is not."""
    from hapticalign.demo.run import starvation

    calm = {"touch": {"ticks": 10_000, "ticks_skipped": 100, "max_late_ms": 3.0},
            "headset": {"hmd": 600, "fingertip": 300, "dropped_late": 9}}
    assert starvation(calm) is None and starvation(None) is None
    touch = starvation({**calm, "touch": {"ticks": 10_000, "ticks_skipped": 3_000, "max_late_ms": 412.5}})
    assert "simulated Touch skipped 3000 of 10000 ticks (30 %, up to 412.5 ms late)" in touch
    assert "headset" not in touch and "stop the other work" in touch and "load" in touch
    xr = starvation({**calm, "headset": {"hmd": 600, "fingertip": 200, "dropped_late": 200}})
    assert "simulated headset lost 200 of 1000 samples (20 %)" in xr and "Touch" not in xr


def test_one_default_noise_profile_for_the_demo_and_every_simulated_device():
    """`demo`, `sim scene`, `sim xr`, `sim touch` and `sim sessions` all default to the measured
    `field` profile, and each takes every profile by name (their --help, as a user reads it)."""
    for cmd in (["demo"], ["sim", "scene"], ["sim", "xr"], ["sim", "touch", "--pty"], ["sim", "sessions"]):
        out = subprocess.run([sys.executable, "-m", "hapticalign", *cmd, "--help"], capture_output=True, text=True,
                             timeout=60).stdout
        assert "--noise" in out, cmd
        words = " ".join(out.split())
        assert "field" in words and "legacy" in words and "low" in words, (cmd, words)
        assert "default field" in words or "field (default" in words or "default: field" in words, (cmd, words)
