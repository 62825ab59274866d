"""Check presses refine the pose in the daemon process, across an unplug and replug of the Touch,
and a move is still flagged: the simulated Touch on a real pty, the headset on real zenoh, the
stored file read back as JSON, the session's presses read back from its MCAP.

Eight session presses, then check presses; the Touch is unplugged after the third and plugged in
again (the same scene goes on: the same world), the check presses go on counting and refining;
once the pose has been refined by two, the Touch is moved 3 cm (the headset's fingertips land
3 cm off for the same stylus motion): the alarm comes, and no press after the move is in the pose."""
import json
import time

import numpy as np
import pytest

from support.daemon_scene import status_of
from support.wait import until
from support.lifecycle_rig import LifecycleRig
from support.physics import accepted_presses, assert_pose_explains_presses
from hapticalign.core import pose_error
from hapticalign.daemon.calibration.drift_watch import REASONS
from hapticalign.daemon.wire.payloads import pose_from_message
from hapticalign.daemon.replay.session import load_session
from hapticalign.errors import RecordingError
from hapticalign.recording.reader import read_recording
from hapticalign.sim_devices.physical import NoiseProfile
from hapticalign.sim_devices.physical.scenario import Scenario

pytestmark = pytest.mark.timeout(180)


def _checks(client, n):
    return (lambda s: s if (s.get("drift") or {}).get("checks", 0) >= n else None)(status_of(client))


def test_check_presses_refine_the_pose_across_a_replug_and_a_move_is_still_flagged(tmp_path):
    sc = Scenario(14, n_presses=22, noise=NoiseProfile.low(), move_s=(0.6, 0.9))
    rig = LifecycleRig(tmp_path, sc, letter="r", world_id="anchor-R", toml="[session]\nfinish_count = 8\n")
    client, stored = rig.client, rig.stored
    try:
        rig.start()
        assert client.get("cmd/start")[0]
        rig.timeline.release()
        final = until(lambda: next((m for _, m in client.msgs["base_pose"] if m["final"]), None), sc.duration_s, "the final pose")
        assert final["refined_by_checks"] == 0 and final["n_presses"] == 8
        session_rec = until(lambda: (lambda r: r if r.get("session_id") == final["session_id"] else None)(
            json.loads(stored.read_text()) if stored.exists() else {}), 5, "the stored calibration")

        # unplug after three check presses, plug in again: the same scene, the same world
        until(lambda: _checks(client, 3), sc.duration_s, "three check presses")
        rig.unplug()
        until(lambda: (lambda s: s and not s["device"]["connected"])(status_of(client)), 10, "the unplug")
        rig.plug()      # the same scene goes on, on its timeline
        st = until(lambda: (lambda s: s if s and s["device"]["connected"] else None)(status_of(client)), 15, "the replug")
        assert st["calibration"]["world"] == "valid" and st["drift"] is not None and not st["drift"]["alarm"]
        n_checks = st["drift"]["checks"]

        # the watch goes on after the replug, and the pose is refined by check presses
        refined = until(lambda: next((m for _, m in reversed(client.msgs["base_pose"])
                                       if m.get("refined_by_checks", 0) >= 2), None), sc.duration_s, "a pose refined by two")
        st = status_of(client)
        assert st["drift"]["checks"] > n_checks and not st["drift"]["alarm"], st["drift"]
        assert refined["final"] and refined["session_id"] == final["session_id"] and not refined["stale"]
        assert refined["n_presses"] == 8 + refined["refined_by_checks"]
        assert refined["position"] != final["position"]
        rig.feeder.device_moved_m = np.array([0.0, 0.03, 0.0])
        moved_from = st["drift"]["checks"] + 1      # the first check press that can be off

        st = until(lambda: (lambda s: s if (s.get("drift") or {}).get("alarm") else None)(status_of(client)),
                    sc.duration_s, "the drift alarm")
        d = st["drift"]
        assert d["alarm_at_check"] <= moved_from + 6 and 20.0 < d["move"]["translation_mm"] < 40.0, d
        time.sleep(0.5)
        rec = json.loads(stored.read_text())
        folded = [p["check"] for p in rec["check_presses"]]
        assert rec["refined_by_checks"] == len(folded) >= 2 and max(folded) < moved_from, (folded, moved_from)
        # the drift watch's reference is the session's own pose, kept in the file
        assert np.allclose(rec["reference"]["position"], session_rec["position"], atol=1e-12)
        assert np.allclose(rec["reference"]["orientation"], session_rec["orientation"], atol=1e-12)
        last = [m for _, m in client.msgs["base_pose"] if m.get("refined_by_checks", 0) == rec["refined_by_checks"]][-1]
        assert np.allclose(pose_from_message(last, convention="openxr").translation, rec["position"], atol=1e-9)

        # every check press is recorded (it moved the watch, and the folded ones are in the pose): in
        # check recordings with the streams around it, bound to the calibration they check
        files = sorted((tmp_path / "records" / "checks").glob("*.mcap"))
        assert files, "no check recording"
        caps = []
        for f in files:
            r = read_recording(f)
            assert r.session["mode"] == "check" and r.session["session_id"] == final["session_id"], r.session
            assert r.count("/stylus/state") > 0 and r.count("/xr/fingertip") > 0, f
            for m in r.messages("/capture"):
                c = m.message
                assert c["check"] is True
                if c["accepted"]:
                    states = [s.log_time_ns for s in r.messages("/stylus/state")]
                    assert min(states) < c["host_time_ns"] < max(states), "the press's stylus states are in its file"
                caps.append(c)
        accepted = sorted(c["index"] for c in caps if c["accepted"])
        assert accepted == list(range(1, d["checks"] + 1)), accepted
        by_index = {c["index"]: c["press"] for c in caps if c["accepted"]}
        for p in rec["check_presses"]:
            assert {k: v for k, v in p.items() if k != "check"} == by_index[p["check"]], p["check"]
        with pytest.raises(RecordingError, match="check-press recording"):
            load_session(files[0])

        # physics: the refined pose explains the session's presses (from its MCAP) and the folded ones
        presses = accepted_presses(read_recording(rec["mcap_path"])) + rec["check_presses"]
        assert len(presses) == rec["n_presses"]
        assert_pose_explains_presses(last, presses, median_mm=6.0, max_mm=15.0)
        # and it is within 5 mm of the simulated truth, as the session's own pose is
        assert np.linalg.norm(pose_error(pose_from_message(last, convention="openxr"), sc.truth)[0]) < 0.005

        # SIGKILL, restart: the refined pose comes back as it was stored
        n_before = len(client.msgs["base_pose"])
        rig.sigkill_and_restart()
        until(lambda: len(client.msgs["base_pose"]) > n_before, 20, "the restored pose")
        back = client.msgs["base_pose"][-1][1]
        assert back["restored"] and back["refined_by_checks"] == rec["refined_by_checks"]
        assert np.allclose(back["position"], last["position"], atol=1e-12)
    finally:
        rig.close()


def test_check_recordings_never_share_a_name_across_a_restart(tmp_path):
    """Check numbers start again at 1 on a restored pose, and the writer never overwrites a file: each
    check recording gets a name of its own, so the first check after a restart is recorded too."""
    from hapticalign.daemon.calibration.keeper import check_recording_path

    a = check_recording_path(tmp_path, "lab1", "20261220T010000-abcdef")
    b = check_recording_path(tmp_path, "lab1", "20261220T010000-abcdef")
    assert a != b and a.parent == b.parent == tmp_path / "checks"
    assert a.name.startswith("lab1-20261220T010000-abcdef-check-") and a.suffix == ".mcap"


def test_a_small_move_folded_in_before_the_alarm_is_taken_out_of_the_pose_at_the_alarm(tmp_path):
    """An 8 mm move of the Touch after ten check presses (the watch tests a move against the check
    presses before it: the fewer, the longer it takes) passes the gate press by press, and with
    ``drift.confirm_checks = 1`` its presses are folded in one check later, before the watch has seen
    enough of them to alarm.
    At the alarm the daemon takes them out again (daemon/calibration/check_refine.py): the pose it publishes and
    stores then rests only on the session's presses and check presses from before the move (the test
    knows which: it moved the Touch), and explains them."""
    sc = Scenario(16, n_presses=34, noise=NoiseProfile.low(), move_s=(0.6, 0.9))
    rig = LifecycleRig(tmp_path, sc, letter="m", world_id="anchor-M",
                       toml="[session]\nfinish_count = 8\n[drift]\nconfirm_checks = 1\n")
    client, stored = rig.client, rig.stored
    try:
        rig.start()
        assert client.get("cmd/start")[0]
        rig.timeline.release()
        until(lambda: next((m for _, m in client.msgs["base_pose"] if m["final"]), None), sc.duration_s, "the final pose")
        st = until(lambda: _checks(client, 10), sc.duration_s, "ten check presses")
        assert not st["drift"]["alarm"], st["drift"]
        n_msgs = len(client.msgs["base_pose"])
        rig.feeder.device_moved_m = np.array([0.0064, 0.0, -0.0048])     # 8 mm
        moved_from = st["drift"]["checks"] + 1      # the first check press that can be off

        st = until(lambda: (lambda s: s if (s.get("drift") or {}).get("alarm") else None)(status_of(client)),
                   sc.duration_s, "the drift alarm")
        d = st["drift"]
        assert d["reason"] == REASONS["moved"] and d["alarm_at_check"] >= moved_from, d
        time.sleep(0.5)
        rec = json.loads(stored.read_text())
        folded = [p["check"] for p in rec["check_presses"]]
        since = [m for _, m in client.msgs["base_pose"][n_msgs:]]
        # the move got past the gate: poses with more check presses than the alarm leaves were published
        # on the way (only check presses from moved_from on can have come in after the move was made)
        assert max(m["refined_by_checks"] for m in since) > len(folded), ([m["refined_by_checks"] for m in since], folded)
        # at the alarm: none of the move's presses in the stored pose, nor in the last one published
        assert folded and max(folded) < moved_from and rec["refined_by_checks"] == len(folded), (folded, moved_from)
        last = since[-1]
        assert last["refined_by_checks"] == len(folded) and last["n_presses"] == 8 + len(folded)
        assert np.allclose(pose_from_message(last, convention="openxr").translation, rec["position"], atol=1e-9)
        presses = accepted_presses(read_recording(rec["mcap_path"])) + rec["check_presses"]
        assert_pose_explains_presses(last, presses, median_mm=6.0, max_mm=15.0)
    finally:
        rig.close()
