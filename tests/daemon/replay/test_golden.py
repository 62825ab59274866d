"""Golden regression suite: every checked-in session replayed and diffed against its expected output.

Sessions and expected outputs live in tests/sessions/ (see tests/sessions/README.md). A session
without an expected file fails; so does any change in a decision, reason, detail, estimate or σ.
Intended changes: ``hapticalign replay --regenerate tests/sessions`` and review the diff.
"""
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from scipy.spatial.transform import Rotation

from hapticalign.daemon.replay import golden
from support.physics import accepted_presses, assert_pose_explains_presses
from hapticalign.daemon.wire.config import DaemonConfig
from hapticalign.daemon.replay.session import load_session, replay
from support.paths import TESTS

SESSIONS = TESTS / "sessions"
NAMES = ("clean", "moving", "untracked", "gross", "too_few", "clustered")
SESSION_FILES = golden.sessions(SESSIONS)


def test_the_golden_set_is_complete_and_small():
    names = {p.name[: -len(".mcap")] for p in SESSION_FILES}
    assert set(NAMES) <= names, f"golden sessions missing: {set(NAMES) - names}"
    for p in SESSION_FILES:
        assert p.stat().st_size < 1024 * 1024, f"{p.name} is {p.stat().st_size} bytes; keep golden sessions under 1 MB"


@pytest.mark.parametrize("session", SESSION_FILES, ids=lambda p: p.name)
def test_golden_session_replays_to_its_expected_output(session):
    problems = golden.check_session(session)
    assert not problems, "\n".join(problems[:40])


def test_a_missing_expected_file_is_a_failure(tmp_path):
    (tmp_path / "clean.mcap").write_bytes((SESSIONS / "clean.mcap").read_bytes())
    problems = golden.check_dir(tmp_path)["clean.mcap"]
    assert len(problems) == 1 and "missing expected output" in problems[0] and "--regenerate" in problems[0]


def test_what_each_golden_session_covers():
    """The expected outputs say what the sessions were recorded to show (guards the set itself)."""
    def load(name):
        return json.loads((SESSIONS / f"{name}.expected.json").read_text())

    reasons = {n: [p["reason"] for p in load(n)["presses"] if not p["accepted"]] for n in NAMES}
    assert reasons["clean"] == [] and load("clean")["state"] == "finished"
    assert reasons["moving"] == ["moving", "moving"]
    assert reasons["untracked"] == ["hand_untracked"]
    assert "too_close" in reasons["clustered"]
    gross = load("gross")
    assert gross["estimate"] is not None and gross["state"] == "finished"
    few = load("too_few")
    assert few["estimate"] is None and few["state"] == "collecting" and few["accepted"] == 5
    for n in NAMES:
        assert all(p["match"] for p in load(n)["presses"]), f"{n}: replay decided otherwise than the recording"


def test_replay_reproduces_each_recorded_decision():
    """With the recorded configuration, replay decides every press as the live daemon did.

    (The recorded poses come from the estimator of the day the sessions were recorded; pose agreement
    with a fresh recording is checked in test_replay_live.)"""
    for p in SESSION_FILES:
        rep = replay(load_session(p))
        assert rep.recorded_captures == len(rep.presses) > 0
        assert all(x.matches for x in rep.presses), (p.name, rep.problems())


def test_a_changed_capture_threshold_changes_a_golden_output():
    """The suite is sensitive: a looser moving-stylus threshold turns the moving presses into accepted ones."""
    cfg = DaemonConfig()
    cfg.capture = dataclasses.replace(cfg.capture, max_speed_m_s=0.5)
    rep = replay(load_session(SESSIONS / "moving.mcap"), cfg=cfg)
    expected = json.loads((SESSIONS / "moving.expected.json").read_text())
    problems = golden.diff(expected, golden.golden_view(rep))
    assert any(".presses[2].accepted" in d for d in problems), problems[:5]


def recorded_truth(mcap_path: Path) -> tuple[np.ndarray, Rotation]:
    """The simulator's true T_W_D as the session file records it on /sim/truth (the daemon's
    record of the sample: internal {W}, m, quaternion x, y, z, w), read with the mcap reader."""
    with open(mcap_path, "rb") as f:
        msgs = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=["/sim/truth"])]
    assert msgs, f"{mcap_path.name} records no /sim/truth"
    p = np.array([m["position"] for m in msgs])
    q = Rotation.from_quat([m["orientation"] for m in msgs])
    assert np.ptp(p, axis=0).max() < 1e-9 and (q[0].inv() * q).magnitude().max() < 1e-9  # one truth
    return p[0], q[0]


@pytest.mark.parametrize("session", SESSION_FILES, ids=lambda p: p.name)
def test_each_golden_estimate_lies_within_three_sigma_of_the_recorded_truth(session):
    """A golden value is only worth keeping if it is right: each expected estimate is within 3σ
    (its own marginal σ per {W} axis) of the truth the simulator published into the recording,
    so regenerating with a wrong estimator cannot become the golden value unnoticed."""
    expected = json.loads(session.with_name(session.name[: -len(".mcap")] + ".expected.json").read_text())
    est = expected["estimate"]
    if est is None:
        assert expected["state"] == "collecting"   # too_few: no pose to check
        return
    p_true, r_true = recorded_truth(session)
    dp = np.asarray(est["position"]) - p_true
    sigma_p = np.asarray(est["position_std_m"])
    assert np.all(np.abs(dp) <= 3 * sigma_p), f"position error {dp * 1e3} mm, 3σ {3e3 * sigma_p} mm"
    # left-multiplied rotation error in {W} (hapticalign.core.Estimate's covariance convention)
    dtheta = np.degrees((Rotation.from_quat(est["orientation"]) * r_true.inv()).as_rotvec())
    sigma_r = np.asarray(est["rotation_std_deg"])
    assert np.all(np.abs(dtheta) <= 3 * sigma_r), f"rotation error {dtheta} deg, 3σ {3 * sigma_r} deg"
    assert np.linalg.norm(dp) < 0.02 and np.linalg.norm(dtheta) < 5   # and near it in absolute terms


@pytest.mark.parametrize("name", [n for n in NAMES if n != "too_few"])
def test_each_golden_pose_explains_its_presses(name):
    """Physics, not our own earlier output: the base_pose each session published (as an XR app
    reads it) explains the presses it came from. Limits: the low-noise scenes' fingertip error; the
    `gross` session's default noise; `clustered` presses leave the offset poorly determined."""
    rec = load_session(SESSIONS / f"{name}.mcap")
    finals = [m.message for m in rec.messages("/base_pose") if m.message["final"]]
    assert finals, f"{name}: no final base_pose recorded"
    assert finals[-1]["frame_contract"] == 2 and rec.session["frame_contract"] == 2
    median_mm, max_mm = {"gross": (15.0, 30.0)}.get(name, (8.0, 20.0))
    assert_pose_explains_presses(finals[-1], accepted_presses(rec), median_mm=median_mm, max_mm=max_mm)
