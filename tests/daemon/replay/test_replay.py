"""Offline replay: the CLI, its exit codes, and clear errors for corrupt, truncated and foreign files."""
import json

import pytest
from mcap.writer import Writer

from hapticalign import cli
from hapticalign.recording.writer import SessionRecorder
from hapticalign.daemon.replay.session import load_session, replay, replay_file
from hapticalign.errors import RecordingError
from support.paths import TESTS

SESSIONS = TESTS / "sessions"
CLEAN = SESSIONS / "clean.mcap"


def run_cli(argv, capsys):
    rc = cli.main(argv)
    out = capsys.readouterr()
    return rc, out.out, out.err


# The golden sessions were recorded by the geometric estimator before issue 19 changed it (the
# outlier search, the noise factors): the replayed pose moves by about 1 mm / 0.3 degrees, decisions
# identical. Until they are re-recorded with it (tests/sessions/README.md), these two checks allow
# that much; a wrong replay of the decisions or the frames is still caught.
ESTIMATOR_CHANGED = ("--tolerance-mm", "3", "--tolerance-deg", "0.5")


def test_cli_json_report_agrees_with_the_recording(capsys):
    rc, out, _ = run_cli(["replay", str(CLEAN), "--json", *ESTIMATOR_CHANGED], capsys)
    j = json.loads(out)
    # the checked-in session is replayed with its own recorded configuration: it must agree
    assert rc == 0 and j["ok"] and j["problems"] == [], j["problems"]
    assert j["difference"]["position_mm"] <= j["tolerance"]["position_mm"]
    assert j["difference"]["rotation_deg"] <= j["tolerance"]["rotation_deg"]
    assert j["state"] == "finished" and j["accepted"] == 8 and all(p["match"] for p in j["presses"])
    assert j["recorded"]["final"]["n_presses"] == 8 and j["difference"] is not None


def test_cli_text_report_names_each_rejection(capsys):
    rc, out, _ = run_cli(["replay", str(SESSIONS / "moving.mcap"), *ESTIMATOR_CHANGED], capsys)
    assert out.count("replay rejected (moving)") == 2 and out.count("recorded rejected (moving)") == 2 and "cm/s" in out
    assert rc == 0 and out.rstrip().splitlines()[-1] == "  replay agrees with the recording", out
    assert "DIFFERS" not in out and "MISMATCH" not in out


def test_another_method_is_a_comparison_exit_0(capsys):
    """Issue 28: `replay --method M` compares methods; only the decisions must agree."""
    rc, out, _ = run_cli(["replay", str(CLEAN), "--method", "deterministic", "--json"], capsys)
    j = json.loads(out)
    assert j["method"] == "deterministic" and j["recorded_method"] == "geometric" and j["compares_methods"]
    assert rc == 0 and j["ok"] and j["problems"] == [] and j["difference"]["position_mm"] > 1.0


def _replay_text(*args):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "hapticalign", "replay", *map(str, args)], capture_output=True,
                          text=True, timeout=120)


def test_text_labels_every_pose_frame_and_prints_no_python_repr():
    r = _replay_text(SESSIONS / "moving.mcap", *ESTIMATOR_CHANGED)
    assert r.returncode == 0, r.stdout + r.stderr
    pose = [ln for ln in r.stdout.splitlines() if "pose T_W_D" in ln]
    assert len(pose) == 1 and "m, σ" in pose[0] and "mm (openxr)" in pose[0] and "mm (internal)" in pose[0], pose
    assert "rejected 2 moving" in r.stdout and "{" not in r.stdout and "None" not in r.stdout, r.stdout
    # the same numbers, in the two frames: openxr (x, y, z) = internal (-y, z, -x) (docs/conventions.md)
    import re

    nums = [[float(v) for v in m.split(", ")] for m in re.findall(r"position \[([^\]]+)\]", pose[0])]
    (ox, oy, oz), (ix, iy, iz) = nums
    assert abs(ox + iy) < 1e-9 and abs(oy - iz) < 1e-9 and abs(oz + ix) < 1e-9, nums


def test_a_method_comparison_exits_0_and_a_mismatch_with_its_own_method_exits_1():
    r = _replay_text(CLEAN, "--method", "deterministic")
    assert r.returncode == 0 and "MISMATCH" not in r.stdout and "DIFFERS" not in r.stdout, r.stdout
    assert "vs the recorded geometric pose" in r.stdout and "a comparison: exit 0" in r.stdout
    # the recording's own method, beyond the default 0.1 mm (the estimator changed since: see above)
    for own in ([], ["--method", "geometric"]):
        r = _replay_text(CLEAN, *own)
        assert r.returncode == 1 and "MISMATCH: final position differs" in r.stdout and "DIFFERS" in r.stdout, r.stdout


def test_corrupt_file_is_named(tmp_path, capsys):
    data = bytearray(CLEAN.read_bytes())
    mid = len(data) // 2
    data[mid:mid + 64] = b"\xff" * 64
    bad = tmp_path / "corrupt.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match="corrupt"):
        load_session(bad)
    rc, _, err = run_cli(["replay", str(bad)], capsys)
    assert rc == 2 and "corrupt" in err and "corrupt.mcap" in err


def test_not_an_mcap_file(tmp_path, capsys):
    p = tmp_path / "notes.mcap"
    p.write_text("hello, this is text\n")
    rc, _, err = run_cli(["replay", str(p)], capsys)
    assert rc == 2 and "not an MCAP file" in err
    rc, _, err = run_cli(["replay", str(tmp_path / "absent.mcap")], capsys)
    assert rc == 2 and "no such recording" in err


def test_foreign_mcap_is_refused(tmp_path, capsys):
    p = tmp_path / "foreign.mcap"
    with open(p, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="someone-else")
        sid = w.register_schema(name="std_msgs/String", encoding="jsonschema", data=b"{}")
        cid = w.register_channel(topic="/chatter", message_encoding="json", schema_id=sid)
        w.add_message(channel_id=cid, log_time=1, data=b'{"data": "hi"}', publish_time=1)
        w.finish()
    rc, _, err = run_cli(["replay", str(p)], capsys)
    assert rc == 2 and "not a hapticalign session" in err and "someone-else" in err


def test_a_recorder_file_that_is_not_a_daemon_session_is_refused(tmp_path):
    p = tmp_path / "other.mcap"
    with SessionRecorder(p, {"station": "x"}) as rec:
        rec.write("/status", {"state": "idle"}, 1, schema="hapticalign.Status")
    with pytest.raises(RecordingError, match="no daemon configuration"):
        load_session(p)


def test_a_session_without_raw_streams_is_refused(tmp_path):
    src = load_session(CLEAN)
    p = tmp_path / "no_streams.mcap"
    with SessionRecorder(p, dict(src.session)) as rec:
        for m in src.messages(["/capture", "/base_pose"]):
            rec.write(m.topic, m.message, m.log_time_ns, schema=m.schema)
    with pytest.raises(RecordingError, match="/stylus/state"):
        load_session(p)


def test_truncated_file_replays_what_can_be_read_with_a_warning(tmp_path, capsys):
    """A daemon killed mid-write leaves no summary: the presses before the cut are replayed, with a warning."""
    data = CLEAN.read_bytes()
    cut = tmp_path / "killed.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    rep = replay_file(cut)
    assert not rep.complete and any("truncated" in w for w in rep.warnings)
    full = replay_file(CLEAN)
    assert 0 < len(rep.presses) < len(full.presses)
    for a, b in zip(rep.presses, full.presses):
        assert (a.accepted, a.reason) == (b.accepted, b.reason)
    rc, out, err = run_cli(["replay", str(cut)], capsys)
    assert "warning" in err and "truncated" in err
    # the recording's own captures before the cut agree; its final pose is lost with the cut
    j = rep.to_json()
    assert all(p["match"] for p in j["presses"] if p["recorded"] is not None)


def test_replay_with_this_versions_defaults(tmp_path):
    rep = replay(load_session(CLEAN), config_source="current")
    assert rep.config_source == "current" and all(p.matches for p in rep.presses) and len(rep.presses) == 8


WRITER = r"""
import sys, time
from hapticalign.recording.writer import SessionRecorder
from hapticalign.daemon.replay.session import load_session
src = load_session(sys.argv[1])
msgs = list(src.messages())
rec = SessionRecorder(sys.argv[2], dict(src.session), flush_interval_s=0.2)
for m in msgs[: int(len(msgs) * float(sys.argv[3]))]:
    rec.write(m.topic, m.message, m.log_time_ns, schema=m.schema)
time.sleep(0.6)          # the recorder's timer flushes what was written
print("written", flush=True)
for m in msgs[int(len(msgs) * float(sys.argv[3])):]:
    rec.write(m.topic, m.message, m.log_time_ns, schema=m.schema)   # still buffered when the kill comes
time.sleep(60)
"""


def test_a_recording_killed_mid_write_replays_up_to_the_kill(tmp_path):
    """SIGKILL on a process still writing the session: no summary, the buffered tail lost; replay warns and goes on."""
    import signal
    import subprocess
    import sys

    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(CLEAN), str(path), "0.7"], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "written"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    rep = replay_file(path)
    assert not rep.complete and any("truncated" in w for w in rep.warnings)
    full = replay_file(CLEAN)
    assert 3 <= len(rep.presses) <= len(full.presses)
    assert [(p.accepted, p.reason) for p in rep.presses] == [(p.accepted, p.reason) for p in full.presses[: len(rep.presses)]]
    assert not [p for p in rep.problems() if "differs" in p or "rejected" in p]


def test_a_recording_from_before_capture_align_existed_replays_centred():
    from types import SimpleNamespace

    from hapticalign.daemon.wire.config import DaemonConfig
    from hapticalign.recording.reader import read_recording
    from hapticalign.daemon.replay.session import config_from_recording

    recorded = DaemonConfig().to_dict()
    assert recorded["capture"]["align"] == "before"  # this version's default
    del recorded["capture"]["align"]
    old = SimpleNamespace(session={"config": recorded}, path="old.mcap")
    assert config_from_recording(old)[0].capture.align == "centred"
    assert config_from_recording(old, "current")[0].capture.align == "before"
    new = read_recording(SESSIONS / "clean.mcap")  # recorded with the key: its own value
    assert config_from_recording(new)[0].capture.align == new.session["config"]["capture"]["align"] == "before"


def test_a_recording_made_under_frame_contract_v1_still_replays():
    """A session recorded before the frame contract fix (no ``frame_contract`` in its metadata, its
    base_pose published with the v1 rotation rule) replays and agrees with what it published."""
    path = TESTS / "legacy_sessions" / "clean-contract-v1.mcap"
    rep = replay_file(path)
    assert "frame_contract" not in rep.session
    assert any("frame contract v1" in w for w in rep.warnings), rep.warnings
    # The geometric estimator changed since it was recorded (issue 19: outlier search, noise
    # factors): the replayed pose moves by about a millimetre, a wrong v1 rotation rule would move
    # it by centimetres and degrees; every other problem still fails the test.
    assert all(p.startswith("final ") for p in rep.problems()), rep.to_json()
    diff = rep.pose_difference()
    assert diff["position_mm"] < 3.0 and diff["rotation_deg"] < 0.5, diff
