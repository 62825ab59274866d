"""`hapticalign demo --checks N --bump-at-check K` end to end (``hapticalign.demo.checks``): the
simulated user's check presses after the calibration, the Touch moved 3 cm before check K, the
daemon's drift watch and refined poses read back from its check recordings, and `hapticalign
replay` of the record directory reproducing them. Physics from the simulated world itself (the
Scenario the scene builds from the same seed: its true T_W_D and the user's true fingertip offset)."""
import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hapticalign import cli
from hapticalign.demo.summary import format_summary
from hapticalign.recording.reader import read_recording

SEED, CHECKS, BUMP_AT = 3, 8, 5
SESSION_PRESSES = 8


def _world():
    """The scene's world for ``--seed 3`` (desk, low noise): true R_W_D, t_W_D (internal {W}) and the
    user's fingertip offset in {P}; the same whatever the number of presses scripted."""
    from hapticalign.sim_devices.physical.noise import NoiseProfile
    from hapticalign.sim_devices.physical.scenario import Scenario

    sc = Scenario(SEED, placement="desk", n_presses=SESSION_PRESSES + CHECKS, noise=NoiseProfile.low())
    return sc.truth.rotation, np.asarray(sc.truth.translation), np.asarray(sc.user.fingertip_offset_P)


@pytest.fixture(scope="module")
def demo_checks(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("demo-checks")
    proc = subprocess.run([sys.executable, "-m", "hapticalign", "demo", "--json", "--seed", str(SEED), "--noise", "low",
                           "--record-dir", str(tmp), "--station", "test-demo-checks", "--checks", str(CHECKS),
                           "--bump-at-check", str(BUMP_AT)], capture_output=True, text=True, timeout=180)
    return proc, tmp


def _check_captures(record_dir):
    caps = {}
    for p in (record_dir / "checks").glob("*.mcap"):
        for m in read_recording(p).messages("/capture"):
            if m.message.get("check"):
                caps.setdefault(m.message["device_time_ns"], m.message)
    return sorted(caps.values(), key=lambda c: c["host_time_ns"])


def test_the_demo_shows_each_check_and_the_alarm_after_the_move(demo_checks):
    proc, tmp = demo_checks
    assert proc.returncode == 0, proc.stdout + proc.stderr
    r = json.loads(proc.stdout)
    c = r["checks"]
    assert c["files"] >= BUMP_AT and len(c["presses"]) == c["files"]
    # physics: where the true pose puts each check press's fingertip, and where the headset saw it
    R, t, o = _world()
    caps = [x for x in _check_captures(tmp) if x["accepted"] and x.get("press")]
    miss = []
    for x in caps:
        p = x["press"]
        f_true = t + R.apply(np.asarray(p["pen_position"]) + Rotation.from_quat(p["pen_orientation"]).apply(o))
        miss.append(np.linalg.norm(np.asarray(p["fingertip_position"]) - f_true) * 1e3)
    miss = np.array(miss)
    first_moved = next(x["index"] for x, m in zip(caps, miss) if m > 20.0)
    assert np.all(miss[:[x["index"] for x in caps].index(first_moved)] < 15.0), np.round(miss, 1)
    # the move comes before scripted press 8 + K - 1: check K, or K - 1 had a session press been rejected
    assert first_moved in (BUMP_AT - 1, BUMP_AT), (first_moved, np.round(miss, 1))
    alarm = c["alarm_at_check"]
    assert alarm is not None and 0 <= alarm - first_moved <= 3, (alarm, first_moved)
    # nothing refined after the alarm; the pose at it folds in only checks from before the move
    assert all(x["after_check"] <= alarm for x in c["refined"])
    assert c["refined_by_checks"] <= first_moved - 1
    text = format_summary(r)
    assert f"drift alarm at check {alarm}" in text and "check 1 " in text and "let in" in text
    assert f"the Touch moved before check {BUMP_AT}" in text


def test_replay_of_the_demos_record_directory_reproduces_it(demo_checks, capsys):
    proc, tmp = demo_checks
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rc = cli.main(["replay", str(tmp), "--json"])
    j = json.loads(capsys.readouterr().out)
    assert rc == 0 and j["ok"], [s["problems"] for s in j["sessions"]]
    calibrated = [s for s in j["sessions"] if "checks" in s]
    assert len(calibrated) == 1
    checks = calibrated[0]["checks"]
    assert checks["alarm"]["at_check"] == json.loads(proc.stdout)["checks"]["alarm_at_check"]
    assert all(p["match"] for p in checks["presses"])


def test_bad_check_options_are_refused_before_anything_starts(capsys):
    assert cli.main(["demo", "--bump-at-check", "3"]) == 1
    assert "--bump-at-check: 3 is not one of the 0 check presses" in capsys.readouterr().out
    assert cli.main(["demo", "--checks", "-1", "--json"]) == 1
    assert "--checks: -1" in json.loads(capsys.readouterr().out)["error"]
