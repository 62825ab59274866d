"""A calibration that lives on, against the daemon process: the simulated Touch on a real pty, the
headset's samples on real zenoh (loopback), the stored file read back as JSON.

One calibration in world ``anchor-A`` with check presses after it; SIGKILL; a new daemon restores
it once the headset confirms its world; the XR app restarts in a new world (stale), restores its
anchor (valid), the Touch is unplugged and plugged in again (still valid, drift watch on)."""
import json
import time
import uuid

import jsonschema
import numpy as np
import pytest

from support.daemon_scene import XrFeeder, status_of
from support.daemon_process import DaemonProcess
from support.wait import until
from support.physics import accepted_presses, assert_pose_explains_presses
from hapticalign.core import pose_error
from hapticalign.daemon.wire import payloads
from hapticalign.daemon.wire.payloads import pose_from_message
from hapticalign.recording.reader import read_recording
from hapticalign.zenoh_config import loopback_endpoint
from hapticalign.sim_devices.physical import NoiseProfile
from hapticalign.sim_devices.physical.scenario import Scenario
from hapticalign.sim_devices.timeline import Timeline, TimelineScenario
from hapticalign.sim_devices.touch import SimTouch
from support.lifecycle_rig import LifecycleRig
from support.daemon_scene import Resting
from support.daemon_scene import TOUCH_HZ, wait_ready
from support.station_client import StationClient

pytestmark = pytest.mark.timeout(150)


def _connected(client):
    st = status_of(client)
    return st if st and st["device"]["connected"] else None


def test_stored_restored_after_sigkill_bound_to_its_world_and_kept_across_a_replug(tmp_path):
    # 11 presses, finish at 8: presses 9-11 come after the calibration, as check presses
    sc = Scenario(9, n_presses=11, noise=NoiseProfile.low(), move_s=(0.5, 0.8))
    rig = LifecycleRig(tmp_path, sc, letter="l", world_id="anchor-A", toml="[session]\nfinish_count = 8\n")
    client, stored, station = rig.client, rig.stored, rig.station
    try:
        rig.start()
        ok, _ = client.get("cmd/start", payload=json.dumps({"user": "ada"}))
        assert ok
        rig.timeline.release()
        until(lambda: any(m["final"] for _, m in client.msgs["base_pose"]), sc.duration_s + 10, "the final pose")
        final = next(m for _, m in client.msgs["base_pose"] if m["final"])
        assert final["restored"] is False and final["stale"] is False and final["world_id"] == "anchor-A"
        assert final["user"] == "ada" and final["age_s"] == pytest.approx(0.0, abs=1.0)
        # the file: written right after the pose went out; the pose within 5 mm of the simulated truth
        rec = until(lambda: (lambda r: r if r.get("session_id") == final["session_id"] else None)(
            json.loads(stored.read_text()) if stored.exists() else {}), 5, "the stored calibration")
        assert rec["session_id"] == final["session_id"] and rec["world_id"] == "anchor-A" and rec["user"] == "ada"
        assert rec["mcap_path"].endswith(f"{station}-{final['session_id']}.mcap") and rec["station"] == station
        assert rec["world_convention"] == "openxr" and rec["method"] == "geometric" and len(rec["residuals_m"]) == 8
        assert np.array(rec["covariance"]).shape == (6, 6) and abs(rec["unix_time_ns"] - time.time_ns()) < 60e9
        est = pose_from_message(final, convention="openxr")
        assert np.linalg.norm(pose_error(est, sc.truth)[0]) < 0.005
        # the presses after it are check presses, not a new session; they agree with the calibration
        st = until(lambda: (lambda s: s if (s.get("drift") or {}).get("checks", 0) >= 3 else None)(status_of(client)),
                    sc.duration_s + 10, "three check presses")
        assert st["state"] == "finished" and st["session_id"] == final["session_id"]
        assert st["drift"]["alarm"] is False and st["drift"]["last_residual_m"] < 0.01, st["drift"]
        assert st["calibration"]["world"] == "valid" and st["calibration"]["file"] == str(stored)
        # ada's grip profile: this one session's own evidence on her fingertip offset, σ never below τ (1.5 mm)
        grip = json.loads((tmp_path / "records" / "grip" / "ada.json").read_text())
        assert len(grip["sessions"]) == 1 and grip["sessions"][0]["session_id"] == final["session_id"]
        assert st["user"] == "ada" and st["grip_profile"]["n_sessions"] == 1
        assert min(st["grip_profile"]["std_m"]) >= 0.0015 and np.allclose(st["grip_profile"]["mean_m"], grip["mean_m"])

        # SIGKILL mid-use: nothing is finished, the file is what it was
        rig.feeder.world_id = None          # the headset does not say its world for a while (set before the kill)
        n_before = len(client.msgs["base_pose"])
        rig.sigkill_and_restart()
        st = until(lambda: _connected(client), 20, "the restart")
        cal = st["calibration"]
        assert st["calibrated"] and cal["restored"] and cal["world"] == "unconfirmed" and not cal["stale"]
        assert "waiting" in cal["guidance"] and cal["session_id"] == final["session_id"] and cal["age_s"] > 0
        ok, err = client.get("base_pose")
        assert not ok and err["world"] == "unconfirmed"
        time.sleep(0.5)
        assert len(client.msgs["base_pose"]) == n_before, "published before its world was confirmed"
        # the headset says anchor-A: the stored pose is published again, as it was
        rig.feeder.world_id = "anchor-A"
        until(lambda: len(client.msgs["base_pose"]) > n_before, 5, "the restored pose")
        restored = client.msgs["base_pose"][-1][1]
        jsonschema.validate(restored, payloads.schema("base_pose"))
        assert restored["restored"] is True and restored["final"] and not restored["stale"]
        assert restored["age_s"] > 0 and restored["session_id"] == final["session_id"]
        assert np.allclose(restored["position"], final["position"], atol=1e-12)
        assert np.allclose(restored["orientation"], final["orientation"], atol=1e-12)
        # physics: the restored pose explains the presses its session recorded (offset fitted here)
        assert_pose_explains_presses(restored, accepted_presses(read_recording(rec["mcap_path"])), median_mm=6.0, max_mm=15.0)
        ok, q = client.get("base_pose")
        assert ok and q["restored"] and q["session_id"] == final["session_id"]
        until(lambda: client.msgs["stylus"] and client.msgs["stylus"][-1][0] > time.monotonic_ns() - 200e6, 5,
               "the virtual stylus again")

        # the XR app restarts without its anchor: a new world, the pose is stale
        n_before = len(client.msgs["base_pose"])
        rig.feeder.world_id = "app-session-2"
        until(lambda: len(client.msgs["base_pose"]) > n_before, 5, "the withdrawal")
        assert client.msgs["base_pose"][-1][1]["stale"] is True
        st = status_of(client)
        jsonschema.validate(st, payloads.schema("status"))
        assert st["calibration"]["stale"] and st["calibration"]["current_world_id"] == "app-session-2"
        assert "recalibrate" in st["calibration"]["guidance"] and "anchor" in st["calibration"]["guidance"]
        ok, err = client.get("base_pose")
        assert not ok and err["stale"] and "recalibrate" in err["error"]
        time.sleep(0.3)
        n_stylus = len(client.msgs["stylus"])
        time.sleep(0.5)
        assert len(client.msgs["stylus"]) == n_stylus, "the stylus is still projected with a stale pose"
        # the app restores its anchor: the same world, valid again
        rig.feeder.world_id = "anchor-A"
        until(lambda: client.get("base_pose")[0], 5, "the pose back")

        # unplug the Touch and plug it in again: the same world, the pose and the drift watch stay
        rig.unplug()
        until(lambda: status_of(client) and not status_of(client)["device"]["connected"], 10, "the unplug")
        rig.plug(Resting())
        st = until(lambda: _connected(client), 15, "the replug")
        assert st["calibrated"] and st["calibration"]["world"] == "valid" and st["drift"] is not None
        ok, q = client.get("base_pose")
        assert ok and np.allclose(q["position"], final["position"], atol=1e-12)
    finally:
        rig.close()


@pytest.mark.parametrize("content, words", [
    (b'{"format": "hapticalign.calibration", "version": 1, "station": "x", "posi', "not JSON"),
    (b'{"format": "some-other-tool", "pose": [1, 2, 3]}', "foreign file"),
])
def test_a_damaged_or_foreign_file_is_warned_about_and_never_published(tmp_path, content, words):
    ep, link = loopback_endpoint(), tmp_path / "touch"
    (tmp_path / "records").mkdir()
    (tmp_path / "records" / "calibration.json").write_bytes(content)
    touch = SimTouch(Resting(), rate_hz=TOUCH_HZ, clock="monotonic", link=str(link)).start()
    station = "l" + uuid.uuid4().hex[:8]
    daemon = DaemonProcess(tmp_path, device=str(link), endpoint=ep, station=station)
    client = StationClient(ep, f"hapticalign/{station}")
    try:
        st = until(lambda: _connected(client), 20, "the daemon")
        assert not st["calibrated"] and st["calibration"]["restored"] is False
        assert words in st["calibration"]["store_warning"] and "not restored" in st["calibration"]["store_warning"]
        assert words in st["last_error"]
        ok, err = client.get("base_pose")
        assert not ok and "not calibrated" in err["error"]
        assert client.msgs["base_pose"] == []
    finally:
        touch.stop()
        client.close()
        assert daemon.terminate() == 0
    assert "stored calibration" in daemon.log_text() and words in daemon.log_text()


def test_a_moved_device_raises_the_drift_alarm_with_the_move_it_saw(tmp_path):
    # 14 presses, finish at 8: three check presses with the Touch in place, then it is moved 3 cm
    # (the headset's fingertips land 3 cm off for the same stylus motion) and three more
    sc = Scenario(12, n_presses=14, noise=NoiseProfile.low(), move_s=(0.6, 0.8))
    ep, link = loopback_endpoint(), tmp_path / "touch"
    timeline = Timeline(sc.duration_s)
    view = TimelineScenario(sc, timeline, 0)
    touch = SimTouch(view, rate_hz=TOUCH_HZ, clock="monotonic", loop=False, link=str(link))
    station = "l" + uuid.uuid4().hex[:8]
    prefix = f"hapticalign/{station}"
    daemon = DaemonProcess(tmp_path, device=str(link), endpoint=ep, station=station, toml="[session]\nfinish_count = 8\n")
    client = StationClient(ep, prefix)
    feeder = None
    try:
        touch.start()
        view.origin_ns = touch.started_ns
        feeder = XrFeeder(sc, prefix, ep, timeline=timeline, world_id="anchor-B", run_on=True).start()
        wait_ready(client, daemon)
        ok, _ = client.get("cmd/start")
        assert ok
        timeline.release()
        st = until(lambda: (lambda s: s if (s.get("drift") or {}).get("checks", 0) >= 3 else None)(status_of(client)),
                    sc.duration_s + 10, "three check presses in place")
        assert not st["drift"]["alarm"] and st["drift"]["gated"] == 0, st["drift"]
        feeder.device_moved_m = np.array([0.0, 0.03, 0.0])
        st = until(lambda: (lambda s: s if (s.get("drift") or {}).get("alarm") else None)(status_of(client)),
                    sc.duration_s + 10, "the drift alarm")
        d = st["drift"]
        jsonschema.validate(st, payloads.schema("status"))
        assert d["alarm_at_check"] <= 6 and "device moved or tracking degraded" in d["guidance"], d
        # physics: the move the watch fitted to the presses after it is the 3 cm the Touch moved
        assert 20.0 < d["move"]["translation_mm"] < 40.0, d
        assert "recalibrate" in st["last_error"] or "drift" in st["last_error"], st["last_error"]
    finally:
        if feeder is not None:
            feeder.stop()
        touch.stop()
        client.close()
        if daemon.proc.poll() is None:
            assert daemon.terminate() == 0, daemon.log_text()[-3000:]
