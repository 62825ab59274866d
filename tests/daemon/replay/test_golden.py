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
from support.physics import accepted_presses, assert_pose_explains_presses, base_pose_internal, press_residuals_mm
from hapticalign.daemon.wire.config import DaemonConfig
from hapticalign.daemon.replay.session import load_session, replay
from support.paths import TESTS
from hapticalign.recording.reader import read_recording

SESSIONS = TESTS / "sessions"
NAMES = ("clean", "moving", "untracked", "gross", "too_few", "clustered", "refined", "bumped")
CHECKED = ("refined", "bumped")   # sessions with check recordings in tests/sessions/checks/
SESSION_FILES = golden.sessions(SESSIONS)


def test_the_golden_set_is_complete_and_small():
    names = {p.name[: -len(".mcap")] for p in SESSION_FILES}
    assert set(NAMES) <= names, f"golden sessions missing: {set(NAMES) - names}"
    for p in SESSION_FILES:
        assert p.stat().st_size < 1024 * 1024, f"{p.name} is {p.stat().st_size} bytes; keep golden sessions under 1 MB"
    checks = sorted((SESSIONS / "checks").glob("*.mcap"))
    assert {c.name.split("-check-")[0] for c in checks} == set(CHECKED)
    assert sum(c.stat().st_size for c in checks) < 1.5 * 1024 * 1024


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
    for n in NAMES:
        assert ("checks" in load(n)) == (n in CHECKED), n
    refined, bumped = load("refined")["checks"], load("bumped")["checks"]
    assert refined["alarm"] is None and refined["refined_by_checks"] >= 3 and refined["ok"]
    assert all(p["match"] and p["judged"] for p in refined["presses"])
    assert bumped["alarm"] is not None and bumped["alarm"]["reason"] in ("moved", "jump") and bumped["ok"]
    assert bumped["alarm"]["at_check"] == bumped["recorded_alarm_at_check"]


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


# ---------------------------------------------------------------------------------- check presses
# Physics again, for the sessions with check presses: what the simulator's true pose and the stylus
# say about each check press, against what the daemon published (read back from the recordings as an
# XR app reads base_pose; numpy in support.physics, none of the drift watch's or refiner's code).


def _check_recordings(name: str):
    """(check /capture records in order, refined base_pose messages in order) of a checked golden session."""
    files = [read_recording(p) for p in sorted((SESSIONS / "checks").glob(f"{name}-check-*.mcap"))]
    caps, poses = {}, {}
    for r in files:
        for m in r.messages("/capture"):
            if m.message.get("check"):
                caps.setdefault(m.message["device_time_ns"], m.message)
        for m in r.messages("/base_pose"):
            if m.message.get("final"):
                poses.setdefault(m.message["t_ns"], m.message)
    return (sorted(caps.values(), key=lambda c: c["host_time_ns"]), sorted(poses.values(), key=lambda b: b["t_ns"]))


def _truth_residuals_mm(name, session_presses, check_presses):
    """Each check press's distance (mm) from where the simulator's true T_W_D puts the fingertip, with
    the user's fingertip offset fitted on the session's presses against that true pose."""
    t_true, r_true = recorded_truth(SESSIONS / f"{name}.mcap")
    _, o = press_residuals_mm(t_true, r_true.as_matrix(), session_presses)
    out = []
    for p in check_presses:
        f_hat = t_true + r_true.apply(np.asarray(p["pen_position"]) + Rotation.from_quat(p["pen_orientation"]).apply(o))
        out.append(float(np.linalg.norm(np.asarray(p["fingertip_position"]) - f_hat) * 1e3))
    return np.array(out)


def test_the_refined_pose_explains_its_session_and_its_check_presses():
    """``refined``: nothing moved, so the pose refined by check presses must explain the session's
    presses and every check press (each one a press of the same device in the same place), as the
    session's own pose explains its presses (same limits: the low-noise scene)."""
    rec = load_session(SESSIONS / "refined.mcap")
    caps, refined = _check_recordings("refined")
    assert caps and all(c["accepted"] for c in caps)
    assert refined, "no refined pose recorded"
    last = refined[-1]
    assert last["refined_by_checks"] >= 3 and last["n_presses"] == len(accepted_presses(rec)) + last["refined_by_checks"]
    presses = accepted_presses(rec) + [c["press"] for c in caps]
    assert_pose_explains_presses(last, presses, median_mm=8.0, max_mm=20.0)


def test_the_alarm_comes_soon_after_the_move_and_the_pose_at_it_holds_no_press_from_after_it():
    """``bumped``: the Touch was moved 3 cm between two check presses. Which press came first after
    the move is read from physics: the check presses' distance from where the true pose puts their
    fingertip jumps from a few mm to about 30. The daemon's alarm must come within 3 checks of that
    press, and the pose it published at the alarm must explain the session and the checks before the
    move while missing the ones after it by about the move: it holds none of them."""
    rec = load_session(SESSIONS / "bumped.mcap")
    session_presses = accepted_presses(rec)
    caps, refined = _check_recordings("bumped")
    judged = [c for c in caps if c["accepted"] and "drift" in c]
    dist = _truth_residuals_mm("bumped", session_presses, [c["press"] for c in judged])
    moved = np.flatnonzero(dist > 15.0)
    assert len(moved) and moved[0] > 0 and np.all(dist[: moved[0]] < 10.0), np.round(dist, 1)
    assert np.all(dist[moved[0]:] > 20.0), np.round(dist, 1)   # a rigid move: every press after it is off
    first_moved = judged[moved[0]]["index"]
    alarm_at = next(c["index"] for c in judged if c["drift"]["alarm"])
    assert 0 <= alarm_at - first_moved <= 3, (first_moved, alarm_at)
    # the pose published at the alarm: the last one (nothing is folded in after an alarm)
    at_alarm = refined[-1]
    before = [c["press"] for c in judged[: moved[0]]]
    after = [c["press"] for c in judged[moved[0]:]]
    assert_pose_explains_presses(at_alarm, session_presses + before, median_mm=8.0, max_mm=20.0)
    t, R = base_pose_internal(at_alarm)
    _, o = press_residuals_mm(t, R, session_presses + before)
    miss = [np.linalg.norm(np.asarray(p["fingertip_position"]) - t
                           - R @ (np.asarray(p["pen_position"]) + Rotation.from_quat(p["pen_orientation"]).apply(o))) * 1e3
            for p in after]
    assert min(miss) > 20.0, np.round(miss, 1)
    # which check presses it holds: replay's account (its pose is the recorded one within the tolerance:
    # checks.ok), every one of them from before the move
    expected = json.loads((SESSIONS / "bumped.expected.json").read_text())["checks"]
    assert expected["ok"] and expected["refinements"][-1]["refined_by_checks"] == at_alarm["refined_by_checks"]
    assert max(expected["refinements"][-1]["folded_checks"]) < first_moved, expected["refinements"][-1]
