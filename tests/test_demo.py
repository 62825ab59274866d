"""`hapticalign demo` end to end: scene and daemon as separate processes over a real pty and zenoh on
loopback, this test's process reading the result; the session MCAP read back with the mcap reader."""
import json
import subprocess
import sys

import pytest

from hapticalign.daemon.demo import format_summary
from hapticalign.daemon.recording_reader import read_recording
from physics import accepted_presses, assert_pose_explains_presses


def _demo(*args, timeout=90):
    return subprocess.run([sys.executable, "-m", "hapticalign", "demo", *args],
                          capture_output=True, text=True, timeout=timeout)


def test_demo_calibrates_end_to_end_and_records_the_session(tmp_path):
    proc = _demo("--json", "--seed", "3", "--record-dir", str(tmp_path), "--station", "test-demo")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    r = json.loads(proc.stdout, parse_constant=lambda c: pytest.fail(f"--json printed {c}, not JSON"))
    assert r["ok"] and r["elapsed_s"] < 60
    assert {"truth", "estimate", "mcap"} <= set(r)
    est = r["estimate"]
    # 8 scripted presses; on a starved machine the pty can drop a whole press, and the user's
    # button-2 tap then finishes the session with the presses that arrived (at least 6)
    assert est["received_over_zenoh"] and 6 <= est["n_presses"] <= 8 and est["method"] == "geometric"
    # low-noise scene: the configured method lands near the truth (figures measured ~3-7 mm, ~1 deg)
    assert est["position_error_mm"] < 20 and est["rotation_error_deg"] < 5, est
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
