"""A session replayed with its life (``hapticalign.daemon.replay.life``): check recordings found by
what their metadata says, a whole record directory, the JSON it prints."""
import json
import shutil

from hapticalign import cli
from hapticalign.daemon.replay.life import replay_dir, replay_life
from support.paths import TESTS

SESSIONS = TESTS / "sessions"


def _checks(name):
    return sorted((SESSIONS / "checks").glob(f"{name}-check-*.mcap"))


def test_check_recordings_are_found_by_their_metadata_not_their_names(tmp_path):
    (tmp_path / "checks").mkdir()
    for name in ("refined", "bumped"):
        shutil.copy(SESSIONS / f"{name}.mcap", tmp_path / f"{name}.mcap")
    # renamed to say nothing, and the two sessions' check files mixed in one folder
    for i, c in enumerate(_checks("refined") + _checks("bumped")):
        shutil.copy(c, tmp_path / "checks" / f"x{i:02d}.mcap")
    refined = replay_life(tmp_path / "refined.mcap")
    bumped = replay_life(tmp_path / "bumped.mcap")
    assert len(refined.checks.files) == len(_checks("refined")) and len(bumped.checks.files) == len(_checks("bumped"))
    assert refined.ok and bumped.ok, refined.problems() + bumped.problems()
    assert refined.checks.alarm is None and bumped.checks.alarm is not None
    assert replay_life(tmp_path / "refined.mcap", discover=False).checks is None


def test_a_record_directory_replays_every_session_with_its_checks(tmp_path, capsys):
    (tmp_path / "checks").mkdir()
    for name in ("clean", "refined"):
        shutil.copy(SESSIONS / f"{name}.mcap", tmp_path / f"{name}.mcap")
    for c in _checks("refined"):
        shutil.copy(c, tmp_path / "checks" / c.name)
    reports = replay_dir(tmp_path)
    assert [r.checks is None for r in reports] == [True, False]
    # clean.mcap was recorded by the estimator before issue 19 (test_replay.py: ESTIMATOR_CHANGED)
    assert cli.main(["replay", str(tmp_path), "--json", "--tolerance-mm", "3", "--tolerance-deg", "0.5"]) == 0
    j = json.loads(capsys.readouterr().out)
    assert j["ok"] is True and len(j["sessions"]) == 2
    clean, refined = j["sessions"]
    assert "checks" not in clean and refined["checks"]["ok"] and refined["checks"]["refined_by_checks"] >= 3
    assert refined["checks"]["final_difference"]["position_mm"] < 1e-6
    # --checks belongs with one session, not with a directory
    assert cli.main(["replay", str(tmp_path), "--checks", str(_checks("refined")[0])]) == 2
    assert "--checks goes with SESSION.mcap" in capsys.readouterr().err


def test_an_empty_directory_is_a_clear_error(tmp_path, capsys):
    assert cli.main(["replay", str(tmp_path)]) == 2
    assert "no session recordings" in capsys.readouterr().err
