"""Golden regression suite: every checked-in session replayed and diffed against its expected output.

Sessions and expected outputs live in tests/sessions/ (see tests/sessions/README.md). A session
without an expected file fails; so does any change in a decision, reason, detail, estimate or σ.
Intended changes: ``hapticalign replay --regenerate tests/sessions`` and review the diff.
"""
import dataclasses
import json
from pathlib import Path

import pytest

from hapticalign.daemon import replay_golden
from physics import accepted_presses, assert_pose_explains_presses
from hapticalign.daemon.config import DaemonConfig
from hapticalign.daemon.replay import load_session, replay

SESSIONS = Path(__file__).parent / "sessions"
NAMES = ("clean", "moving", "untracked", "gross", "too_few", "clustered")
SESSION_FILES = replay_golden.sessions(SESSIONS)


def test_the_golden_set_is_complete_and_small():
    names = {p.name[: -len(".mcap")] for p in SESSION_FILES}
    assert set(NAMES) <= names, f"golden sessions missing: {set(NAMES) - names}"
    for p in SESSION_FILES:
        assert p.stat().st_size < 1024 * 1024, f"{p.name} is {p.stat().st_size} bytes; keep golden sessions under 1 MB"


@pytest.mark.parametrize("session", SESSION_FILES, ids=lambda p: p.name)
def test_golden_session_replays_to_its_expected_output(session):
    problems = replay_golden.check_session(session)
    assert not problems, "\n".join(problems[:40])


def test_a_missing_expected_file_is_a_failure(tmp_path):
    (tmp_path / "clean.mcap").write_bytes((SESSIONS / "clean.mcap").read_bytes())
    problems = replay_golden.check_dir(tmp_path)["clean.mcap"]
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
    problems = replay_golden.diff(expected, replay_golden.golden_view(rep))
    assert any(".presses[2].accepted" in d for d in problems), problems[:5]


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
