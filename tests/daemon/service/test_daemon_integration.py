"""The daemon end to end: the simulated Touch on a real pty, the simulated headset and an independent
client over real zenoh sessions on loopback (a fresh port per test, scouting off)."""
import json
import threading
import time

import numpy as np
import pytest
import zenoh
from mcap.reader import make_reader
from scipy.spatial.transform import Rotation

from support.daemon_scene import TOUCH_HZ, XrFeeder, start_daemon, wait_ready
from support.station_client import StationClient
from support.frames import quat_matrix
from support.physics import accepted_presses, assert_pose_explains_presses, base_pose_internal
from hapticalign.core import Pose, pose_error
from hapticalign.recording.reader import read_recording
from hapticalign.zenoh_config import build_config, loopback_endpoint
from hapticalign.sim_devices.physical import NoiseProfile
from hapticalign.sim_devices.physical.scenario import Scenario
from hapticalign.sim_devices.scene import Scene
from hapticalign.sim_devices.timeline import Timeline, TimelineScenario
from hapticalign.sim_devices.touch import SimTouch

pytestmark = pytest.mark.timeout(90)
def read_mcap(path):
    counts = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return summary, counts


def test_full_calibration_received_by_an_independent_subscriber(tmp_path):
    """Scene (Touch on a pty + headset on zenoh, its own clock and delays) -> daemon -> subscriber: within 5 mm."""
    sc = Scenario(9, n_presses=8, noise=NoiseProfile.low(), move_s=(0.5, 0.8))
    ep, link = loopback_endpoint(), tmp_path / "touch"
    daemon, prefix = start_daemon(tmp_path, link, ep, "[session]\nfinish_count = 8\n")
    xr_session = zenoh.open(build_config(connect=[ep]))
    client = StationClient(ep, prefix)
    scene = Scene(sc, xr_session, prefix=prefix, link=str(link), publish_truth=True, touch_rate_hz=TOUCH_HZ).start()
    try:
        wait_ready(client, daemon)
        ok, err = client.get("base_pose")
        assert not ok and "not calibrated" in err["error"]
        scene.release()
        got_final = client.wait(lambda: any(m["final"] for _, m in client.msgs["base_pose"]), sc.duration_s + 10)
        ok, status = client.get("status")
        assert got_final, {k: status[k] for k in ("state", "presses", "rejections", "streams", "device", "last_error")}
        assert status["rejections"] == [] and status["presses"]["accepted"] == 8, status["device"]
        final = next(m for _, m in client.msgs["base_pose"] if m["final"])
        # decoded by the frame contract written in the tests, not by the daemon's own converter
        t_est, R_est = base_pose_internal(final)
        est = Pose(Rotation.from_matrix(R_est), t_est)
        dpos, ang = pose_error(est, sc.truth)
        # the desk is level: the published rotation sends {D}'s +y to OpenXR's up, +y
        assert quat_matrix(final["orientation"])[:, 1] @ [0.0, 1.0, 0.0] > np.cos(np.radians(3.0))
        assert np.linalg.norm(dpos) < 0.005, f"{np.linalg.norm(dpos) * 1000:.2f} mm from the truth"
        # presses in the usable 16 x 12 x 7 cm box (issue 19) turn 1 mm of noise into about 1 degree
        assert ang < 2.0
        assert final["method"] == "geometric" and final["n_presses"] == 8 and final["station"] == prefix.split("/")[1]
        assert all(np.isfinite(final["position_std_m"])) and final["session_id"]
        # an estimate after each accepted press from the 6th on
        assert [m["n_presses"] for _, m in client.msgs["base_pose"]] == [6, 7, 8]
        # estimated while the button was still being debounced (capture.speculate), and said so
        assert any(m["timing"]["speculative"] for _, m in client.msgs["base_pose"]), \
            [m["timing"] for _, m in client.msgs["base_pose"]]
        # a late client gets the calibration from the queryable at once
        ok, late = client.get("base_pose")
        assert ok and late == final
        assert status["state"] == "finished" and status["calibrated"] and status["finish_reason"] == "count"
        assert status["malformed"]["total"] == 0 and status["internal_errors"] == 0, (status["malformed"], status["last_error"])
        assert status["streams"]["hmd"]["received"] > 100 and status["streams"]["fingertip"]["received"] > 50
        # no frame the Touch wrote was lost: a gap is at most a tick the simulated Touch itself
        # skipped, starved in this process (a hardware Touch would not)
        assert status["device"]["stats"]["crc_failures"] == 0
        assert status["device"]["stats"]["lost_frames"] <= scene.touch.stats()["ticks_skipped"], scene.touch.stats()
        # the virtual stylus: T_W_P at >= 100 Hz once calibrated
        assert client.wait(lambda: len(client.msgs["stylus"]) >= 50, 2.0), len(client.msgs["stylus"])
        t = np.array([m["t_ns"] for _, m in client.msgs["stylus"]])
        rate = (len(t) - 1) / ((t[-1] - t[0]) * 1e-9)
        assert rate >= 95.0, f"stylus at {rate:.1f} Hz"
        _, st = client.msgs["stylus"][-1]
        w_pos, w_rot = base_pose_internal(st)
        truth_w = est @ sc.stylus_pose(scene.timeline.scenario_time_s(st["t_ns"]))
        assert np.linalg.norm(w_pos - truth_w.translation) < 0.01
        # the stylus keeps its own axes: its published rotation is the base's times the device's R_D_P
        assert np.degrees((truth_w.rotation.inv() * Rotation.from_matrix(w_rot)).magnitude()) < 3.0
        assert client.encodings == {"application/json"}
    finally:
        touch_stats = scene.touch.stats()
        scene.stop()
        client.close()
        assert daemon.terminate() == 0, daemon.log_text()[-3000:]
        xr_session.close()
    # the session went to one MCAP file, closed cleanly (summary present), every stream in it
    files = list((tmp_path / "records").glob("*.mcap"))
    assert len(files) == 1 and prefix.split("/")[1] in files[0].name
    summary, counts = read_mcap(files[0])
    assert summary is not None
    assert counts["/capture"] == 8 and counts["/base_pose"] == 3
    assert counts["/stylus/state"] > 0.8 * TOUCH_HZ * (sc.press_times_s[-1] - sc.press_times_s[0])
    for topic in ("/stylus/button", "/xr/hmd", "/xr/fingertip", "/status", "/sim/truth", "/tf", "/pose/base", "/pose/stylus"):
        assert counts.get(topic, 0) > 0, topic
    # physics: the pose the subscriber received explains the presses the daemon recorded
    assert_pose_explains_presses(final, accepted_presses(read_recording(files[0])), median_mm=6.0, max_mm=15.0)


def test_rejections_and_malformed_payloads_do_not_disturb_the_session(tmp_path):
    """A moving stylus, an untracked hand and a stale sample are rejected with their reasons; a flood of
    not-JSON, wrong-schema, NaN and huge payloads is counted in status while calibration goes on."""
    sc = Scenario(9, n_presses=9, noise=NoiseProfile.low(), move_s=(0.5, 0.8),
                  moving_press_indices=(2,), untracked_press_indices=(4,))
    ep, link = loopback_endpoint(), tmp_path / "touch"
    timeline = Timeline(sc.duration_s)
    view = TimelineScenario(sc, timeline, 0)
    touch = SimTouch(view, rate_hz=TOUCH_HZ, clock="monotonic", loop=False, link=str(link))
    daemon, prefix = start_daemon(tmp_path, link, ep, "[session]\nfinish_count = 9\n")
    client = StationClient(ep, prefix)
    bad = {
        "not_json": b"{this is not json",
        "schema": json.dumps({"t_ns": 1, "position": [0, 0, 0]}).encode(),
        "non_finite": b'{"t_ns": 1, "position": [NaN, 0, 0], "orientation": [0, 0, 0, 1]}',
        "too_large": json.dumps({"t_ns": 1, "position": [0, 0, 0], "orientation": [0, 0, 0, 1], "pad": "x" * 100000}).encode(),
    }
    flood_per_kind = 50
    stop_flood = threading.Event()
    feeder = None
    sent = {k: 0 for k in bad}

    def flood():
        k = 0
        while not stop_flood.is_set() and k < flood_per_kind:
            for kind, raw in bad.items():
                feeder.put_raw("xr/fingertip" if k % 2 else "xr/hmd", raw)
                sent[kind] += 1
            k += 1
            time.sleep(sc.duration_s / 3 / flood_per_kind)

    flooder = threading.Thread(target=flood, daemon=True)
    try:
        touch.start()
        view.origin_ns = touch.started_ns
        feeder = XrFeeder(sc, prefix, ep, timeline=timeline, stale_press_indices=(6,)).start()
        wait_ready(client, daemon)
        timeline.release()
        flooder.start()
        done = client.wait(lambda: any(s["state"] == "finished" for _, s in client.msgs["status"]), sc.duration_s + 10)
        stop_flood.set()
        flooder.join()
        time.sleep(0.3)
        ok, status = client.get("status")
        assert ok and done, {k: status[k] for k in ("state", "presses", "rejections", "streams", "device", "last_error")}
    finally:
        stop_flood.set()
        if feeder is not None:
            feeder.stop()
        touch.stop()
        client.close()
        assert daemon.terminate() == 0, daemon.log_text()[-3000:]
    reasons = {r["index"]: r["reason"] for r in status["rejections"]}
    # capture indices count from 1; presses 2, 4, 6 (0-based) are the bad ones
    assert reasons == {3: "moving", 5: "hand_untracked", 7: "stale"}, status["rejections"]
    details = {r["reason"]: r["detail"] for r in status["rejections"]}
    assert "cm/s" in details["moving"] and "tracked" in details["hand_untracked"] and "ms from the press" in details["stale"]
    assert status["presses"]["accepted"] == 6
    # the end-of-script button-2 tap finished the session with an estimate from the 6 good presses
    assert status["state"] == "finished" and status["estimate"]["final"] and status["estimate"]["n_presses"] == 6
    t_est, _ = base_pose_internal(status["estimate"])
    assert np.linalg.norm(t_est - sc.truth.translation) < 0.02
    m = status["malformed"]
    assert min(sent.values()) >= 10, sent
    # "late" counts good samples delivered over 1 s late: a property of the machine's load, not of what was sent
    late = m["by_reason"]["late"]
    assert m["by_reason"] == {**sent, "value": 0, "clock": 0, "late": late, "range": 0, "rate": 0}, (m, sent)
    assert m["total"] == sum(sent.values()) + late
    assert set(m["by_key"]) == {f"{prefix}/xr/hmd", f"{prefix}/xr/fingertip"}
    assert status["internal_errors"] == 0
    # none of the good samples was lost next to the garbage
    assert status["streams"]["fingertip"]["seq_gaps"] == 0 and status["streams"]["hmd"]["seq_gaps"] == 0
    # the statuses published during the session carried the rejections as they came
    published = [s for _, s in client.msgs["status"]]
    assert any(s["presses"]["rejected"] == 1 and s["state"] == "collecting" for s in published)
