"""Replay of a calibration's check presses (``hapticalign.daemon.replay.checks``) on the golden
sessions recorded with them (tests/sessions/checks/), and its refusals: every bad input exits 2
with a message naming the file and what is wrong, none raises a traceback."""
import dataclasses
import shutil

import pytest

from hapticalign import cli
from hapticalign.daemon.replay import checks as ck
from hapticalign.daemon.replay.life import replay_life
from hapticalign.daemon.replay.session import config_from_recording, load_session, replay
from hapticalign.errors import RecordingError
from support.mcap_edit import with_session_metadata
from support.paths import TESTS

SESSIONS = TESTS / "sessions"
REFINED, BUMPED = SESSIONS / "refined.mcap", SESSIONS / "bumped.mcap"


def _checks(name):
    return sorted((SESSIONS / "checks").glob(f"{name}-check-*.mcap"))


def run_cli(argv, capsys):
    rc = cli.main([str(a) for a in argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def _copy(tmp_path, name, checks=None):
    """``name``'s session and (``checks``: these of) its check files, in a record directory of their own."""
    (tmp_path / "checks").mkdir(exist_ok=True)
    shutil.copy(SESSIONS / f"{name}.mcap", tmp_path / f"{name}.mcap")
    for c in _checks(name) if checks is None else checks:
        shutil.copy(c, tmp_path / "checks" / c.name)
    return tmp_path / f"{name}.mcap"


def test_the_recorded_check_presses_replay_to_the_recorded_judgements_and_poses():
    """With the recorded configuration every check press is judged as the daemon judged it, each
    refined pose and the final one come out as recorded (bit for bit in practice: well under 1e-6 mm)."""
    for session, name in ((REFINED, "refined"), (BUMPED, "bumped")):
        rep = replay_life(session)
        assert rep.checks is not None and len(rep.checks.files) == len(_checks(name))
        assert rep.ok, rep.problems()
        j = rep.checks.to_json()
        assert all(p["match"] for p in j["presses"]) and len(j["presses"]) == len(_checks(name))
        assert j["final_difference"]["position_mm"] < 1e-6 and j["final_difference"]["rotation_deg"] < 1e-6
        assert len(j["refinements"]) == j["recorded_refinements"] > 0
        for r in j["refinements"]:
            assert r["refined_by_checks"] == r["recorded"]["refined_by_checks"] == len(r["folded_checks"])
            assert r["difference"]["position_mm"] < 1e-6
    bumped = replay_life(BUMPED).checks
    assert bumped.alarm["at_check"] == bumped.recorded_alarm_at() and bumped.alarm["reason"] in ("moved", "jump")


def test_a_changed_drift_setting_shows_as_a_difference():
    """The comparison can fail: folding a press in after 2 later checks instead of 4 gives other
    refinements than the daemon published, and replay says so."""
    rec = load_session(REFINED)
    cfg, _ = config_from_recording(rec)
    cfg.drift = dataclasses.replace(cfg.drift, confirm_checks=2)
    rep = replay(rec, cfg=cfg)
    report = ck.replay_checks(rec, rep, ck.discover(rec))
    problems = report.problems()
    assert any("refined poses in replay" in p for p in problems), problems
    assert any(p.startswith("refinement 1:") for p in problems), problems


def test_cli_replays_a_record_directory_and_explicit_check_files(tmp_path, capsys):
    session = _copy(tmp_path, "bumped")
    rc, out, err = run_cli(["replay", tmp_path], capsys)
    assert rc == 0, out + err
    assert "check  8: replay ALARM" in out and "drift alarm at check 8" in out and "replay agrees" in out
    # the session alone with --checks naming the files (anywhere), or without its checks
    elsewhere = tmp_path / "elsewhere"
    shutil.move(str(tmp_path / "checks"), str(elsewhere))
    rc, out, _ = run_cli(["replay", session, "--checks", *sorted(elsewhere.glob("*.mcap"))], capsys)
    assert rc == 0 and "refined pose: refined_by_checks 3" in out
    rc, out, _ = run_cli(["replay", session], capsys)   # nothing beside it now: the session alone
    assert rc == 0 and "check presses" not in out


def test_a_check_file_given_as_the_session_is_refused_by_name(capsys):
    rc, _, err = run_cli(["replay", _checks("refined")[0]], capsys)
    assert rc == 2 and "check-press recording" in err and "--checks" in err and "Traceback" not in err


def test_a_check_file_whose_session_is_missing(tmp_path, capsys):
    _copy(tmp_path, "refined")
    stray = _checks("bumped")[0]
    shutil.copy(stray, tmp_path / "checks" / stray.name)
    rc, _, err = run_cli(["replay", tmp_path], capsys)
    assert rc == 2 and stray.name in err and "has no session recording" in err and "Traceback" not in err


def test_a_check_file_of_another_session_or_station(tmp_path, capsys):
    rc, _, err = run_cli(["replay", REFINED, "--checks", _checks("bumped")[0]], capsys)
    assert rc == 2 and "bumped-check-01.mcap" in err and "not" in err and "session" in err
    other = tmp_path / "other-station.mcap"
    with_session_metadata(_checks("refined")[0], other, station="elsewhere")
    rc, _, err = run_cli(["replay", REFINED, "--checks", other], capsys)
    assert rc == 2 and "other-station.mcap" in err and "'elsewhere'" in err and "station" in err
    # found beside the session, a check file of another station is simply not one of its checks
    (tmp_path / "d").mkdir()
    session = _copy(tmp_path / "d", "refined", checks=[])
    shutil.copy(other, tmp_path / "d" / "checks" / other.name)
    assert ck.discover(load_session(session)) == []


def test_a_truncated_check_file(tmp_path, capsys):
    """The last check file cut (the daemon killed while writing it): replayed up to the cut with a
    warning naming it; one in the middle means a restart followed, which replay refuses by name."""
    checks = _checks("refined")
    session = _copy(tmp_path, "refined", checks=checks[:-1])
    data = checks[-1].read_bytes()
    (tmp_path / "checks" / checks[-1].name).write_bytes(data[: int(len(data) * 0.7)])
    rep = replay_life(session)
    assert not rep.checks.complete and any("truncated" in w and checks[-1].name in w for w in rep.warnings)
    assert rep.ok, rep.problems()   # what the cut file kept agrees; what it lost is not compared
    rc, _, err = run_cli(["replay", tmp_path], capsys)
    assert rc == 0 and "truncated" in err
    mid = tmp_path / "checks" / checks[3].name
    data = mid.read_bytes()
    mid.write_bytes(data[: int(len(data) * 0.7)])
    rc, _, err = run_cli(["replay", tmp_path], capsys)
    assert rc == 2 and checks[3].name in err and "truncated" in err and "restarted" in err


def test_a_corrupt_check_file_is_named(tmp_path, capsys):
    checks = _checks("refined")
    _copy(tmp_path, "refined")
    bad = tmp_path / "checks" / checks[2].name
    data = bytearray(bad.read_bytes())
    data[len(data) // 2: len(data) // 2 + 64] = b"\xff" * 64
    bad.write_bytes(bytes(data))
    rc, _, err = run_cli(["replay", tmp_path], capsys)
    assert rc == 2 and checks[2].name in err and "corrupt" in err and "Traceback" not in err


def test_a_missing_check_file_or_a_restart_is_refused(tmp_path, capsys):
    checks = _checks("refined")
    _copy(tmp_path, "refined", checks=checks[:3] + checks[4:])
    rc, _, err = run_cli(["replay", tmp_path], capsys)
    assert rc == 2 and checks[4].name in err and "number 5, not 4" in err and "missing" in err
    restarted = tmp_path / "r"
    restarted.mkdir()
    _copy(restarted, "refined", checks=checks[:4])
    with_session_metadata(checks[4], restarted / "checks" / "after-restart.mcap", first_check=1)
    with pytest.raises(RecordingError, match="restarted"):
        replay_life(restarted / "refined.mcap")


def test_checks_of_a_session_that_never_finished_cannot_be_replayed(tmp_path, capsys):
    """A check recording bound to a session whose replay ends with no calibration: nothing to check."""
    few = tmp_path / "too_few.mcap"
    shutil.copy(SESSIONS / "too_few.mcap", few)
    meta = load_session(few).session
    (tmp_path / "checks").mkdir()
    with_session_metadata(_checks("refined")[0], tmp_path / "checks" / "c.mcap", station=meta["station"],
                          session_id=meta["session_id"])
    rc, _, err = run_cli(["replay", few], capsys)
    assert rc == 2 and "c.mcap" in err and "no calibration" in err
