"""The simulated headset on real zenoh sessions over loopback: rates, encoding, schemas, clock,
world convention, untracked frames, and the sim/truth key + queryable."""
import json
import time

import numpy as np
import pytest
import zenoh
from scipy.spatial.transform import Rotation

from support.headset import PREFIX, Collector, wait_connected
from support.frames import MIRROR_Z, internal_from_app, quat_matrix
from hapticalign.daemon.wire import payloads
from hapticalign.zenoh_config import build_config, loopback_endpoint
from hapticalign.sim_devices.physical.noise import NoiseProfile
from hapticalign.sim_devices.physical.scenario import Scenario
from hapticalign.sim_devices.timeline import Timeline, TimelineScenario
from hapticalign.sim_devices.xr import SimHeadset, fingertip_message


def _openxr(v_internal):
    """An internal {W} vector (x forward, y left, z up) in OpenXR axes (x right, y up, z back)."""
    x, y, z = v_internal
    return np.array([-y, z, -x])


@pytest.fixture()
def sessions():
    ep = loopback_endpoint()
    with zenoh.open(build_config(listen=[ep])) as pub, zenoh.open(build_config(connect=[ep])) as sub:
        yield pub, sub


def run_headset(sessions, scenario, seconds, *, start_at_s=None, **kw):
    """Publish for ``seconds``; with ``start_at_s`` the shared timeline starts at that scenario time."""
    pub, sub = sessions
    col = Collector(sub, f"{PREFIX}/**")
    wait_connected(col, pub)
    if start_at_s is not None:
        kw["timeline"].release(time.monotonic_ns() - int(start_at_s * 1e9))
    headset = SimHeadset(scenario, pub, prefix=PREFIX, **kw).start()
    time.sleep(seconds)
    headset.stop()
    # let what was published arrive before the test compares counts
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline and (len(col.on("/xr/hmd")) < headset.stats()["hmd"]
                                           or len(col.on("/xr/fingertip")) < headset.stats()["fingertip"]):
        time.sleep(0.02)
    return headset, col


def test_streams_at_their_rates_valid_json_schema_and_encoding(sessions):
    sc = Scenario(3, noise=NoiseProfile.low())
    headset, col = run_headset(sessions, sc, 1.0, seed=3)
    hmd, tips = col.on("/xr/hmd"), col.on("/xr/fingertip")
    assert 45 <= len(hmd) <= 66 and 22 <= len(tips) <= 34, (len(hmd), len(tips))  # 1 s at 60 and 30 Hz
    assert {enc for _, _, enc in hmd + tips} == {"application/json"}
    for _, msg, _ in hmd:
        payloads.decode(json.dumps(msg).encode(), "hmd", max_bytes=4096)
    for _, msg, _ in tips:
        payloads.decode(json.dumps(msg).encode(), "fingertip", max_bytes=4096)
    # sequence numbers arrive in order, without gaps
    assert [m["seq"] for _, m, _ in hmd] == list(range(len(hmd)))
    assert [m["seq"] for _, m, _ in tips] == list(range(len(tips)))
    assert headset.stats()["hmd"] == len(hmd)


def test_t_ns_is_the_headset_clock_with_a_small_transport_delay(sessions):
    sc = Scenario(4, noise=NoiseProfile.low())
    offset = 123_456_000_000_000
    _, col = run_headset(sessions, sc, 0.8, seed=4, source_offset_ns=offset, transport_delay_s=(0.002, 0.003))
    delays_ms = np.array([(arrival - (m["t_ns"] - offset)) / 1e6 for arrival, m, _ in col.on("/xr/hmd")])
    assert delays_ms.min() >= 2.0, delays_ms.min()  # never earlier than the simulated transport delay
    assert np.median(delays_ms) < 30.0, np.median(delays_ms)  # a loaded box publishes late, not early


def test_an_app_frames_hmd_and_fingertip_go_out_together_after_one_delay():
    """The delay of an app frame is shared by the samples it captured (an app's update loop sends
    its HMD and hand poses together), uniform over the stated range, and the frames' delays are
    independent: what a 1–4 ms LAN is assumed to add."""
    headset = SimHeadset(Scenario(6, noise=NoiseProfile.low()), None, seed=6, transport_delay_s=(0.001, 0.004))
    hmd_period, tip_period = int(1e9 / 60), int(1e9 / 30)    # as the streams' grids are made
    tips = [k * tip_period for k in range(3000)]
    hmds = [2 * k * hmd_period for k in range(3000)]          # the HMD capture of the same frame, ns apart
    assert max(abs(a - b) for a, b in zip(tips, hmds)) < 1_000_000
    d_tip = np.array([headset.frame_delay_ns(t) for t in tips]) / 1e6
    d_hmd = np.array([headset.frame_delay_ns(t) for t in hmds]) / 1e6
    np.testing.assert_array_equal(d_tip, d_hmd)
    assert d_tip.min() >= 1.0 and d_tip.max() <= 4.0
    # uniform on [1, 4] ms: mean 2.5, variance 0.75 (3² / 12); neighbours uncorrelated
    assert abs(d_tip.mean() - 2.5) < 0.05 and abs(d_tip.var() - 0.75) < 0.06
    assert abs(np.corrcoef(d_tip[:-1], d_tip[1:])[0, 1]) < 0.06
    other = SimHeadset(Scenario(6, noise=NoiseProfile.low()), None, seed=7)
    assert [other.frame_delay_ns(t) for t in tips[:20]] != [headset.frame_delay_ns(t) for t in tips[:20]]


@pytest.mark.parametrize("convention", ["openxr", "unity"])
def test_samples_are_the_scenario_world_in_the_app_convention(sessions, convention):
    sc = Scenario(5, noise=NoiseProfile.noise_free())
    timeline = Timeline(sc.duration_s)
    release = timeline.release()
    offset = 10**12
    _, col = run_headset(sessions, sc, 0.5, seed=5, timeline=timeline, convention=convention, source_offset_ns=offset)
    hmd, tips = col.on("/xr/hmd"), col.on("/xr/fingertip")
    assert hmd and tips
    tip_at = {}
    for _, m, _ in tips[:40]:
        t_s = timeline.scenario_time_s(m["t_ns"] - offset)
        got, _ = internal_from_app(m["position"], m["orientation"], convention)
        np.testing.assert_allclose(got, sc.fingertip_pose_true(t_s).translation, atol=1e-9)
        tip_at[round(t_s, 2)] = np.asarray(m["position"])
        # The index-tip joint (XR_EXT_hand_tracking) points its -z along the finger: with a pen grip,
        # along the stylus toward its tip ({P}'s -z), up to the user's grip (here under 30 deg).
        finger = quat_matrix(m["orientation"]) @ np.array([0.0, 0.0, -1.0])
        stylus_tip = _openxr((sc.truth @ sc.trajectory.stylus_pose(t_s)).rotation.apply([0.0, 0.0, -1.0]))
        if convention == "unity":
            stylus_tip, finger = MIRROR_Z @ stylus_tip, -finger   # Unity's joint has +z toward the tip
        assert np.degrees(np.arccos(min(1.0, finger @ stylus_tip))) < 30.0
    for _, m, _ in hmd[:10]:
        t_s = timeline.scenario_time_s(m["t_ns"] - offset)
        got, _ = internal_from_app(m["position"], m["orientation"], convention)
        np.testing.assert_allclose(got, sc.hmd_pose(t_s).translation, atol=1e-9)
        # The view looks along OpenXR's -z (Unity's camera along its +z) at the fingertip, up is +y.
        forward = quat_matrix(m["orientation"]) @ np.array([0.0, 0.0, -1.0 if convention == "openxr" else 1.0])
        to_tip = sc.fingertip_pose_true(t_s).translation - sc.hmd_pose(t_s).translation
        to_tip_app = MIRROR_Z @ _openxr(to_tip) if convention == "unity" else _openxr(to_tip)
        cos = forward @ to_tip_app / np.linalg.norm(to_tip_app)
        assert np.degrees(np.arccos(min(1.0, cos))) < 5.0
        assert (quat_matrix(m["orientation"]) @ [0.0, 1.0, 0.0])[1] > 0.5
    assert release == timeline.release()  # the headset did not restart a shared timeline


def test_an_occluded_hand_is_sent_untracked_at_the_origin(sessions):
    sc = Scenario(6, noise=NoiseProfile.low(), untracked_press_indices=(0,))
    timeline = Timeline(sc.duration_s)
    # start the world 0.2 s before the first press: the hand is occluded around it (±0.4 s)
    headset, col = run_headset(sessions, sc, 0.3, seed=6, timeline=timeline, start_at_s=sc.press_times_s[0] - 0.2)
    tips = [m for _, m, _ in col.on("/xr/fingertip")]
    assert tips and all(m["tracked"] is False and m["position"] == [0.0, 0.0, 0.0] and m["confidence"] == 0.0
                        for m in tips)
    assert headset.stats()["fingertip_untracked"] == len(tips)
    payloads.decode(json.dumps(tips[0]).encode(), "fingertip", max_bytes=4096)


def test_truth_is_published_marked_as_sim_and_answered_to_a_query(sessions):
    pub, sub = sessions
    sc = Scenario(7, noise=NoiseProfile.low())
    col = Collector(sub, f"{PREFIX}/**")
    wait_connected(col, pub)
    headset = SimHeadset(sc, pub, prefix=PREFIX, publish_truth=True, convention="unity").start()
    try:
        time.sleep(0.2)
        replies = list(sub.get(f"{PREFIX}/sim/truth", timeout=2.0))
    finally:
        headset.stop()
    assert len(replies) == 1 and replies[0].ok is not None
    msg = json.loads(replies[0].ok.payload.to_bytes())
    assert msg["sim"] is True and str(replies[0].ok.encoding) == "application/json"
    pos, rot = internal_from_app(msg["position"], msg["orientation"], "unity")
    np.testing.assert_allclose(pos, sc.truth.translation, atol=1e-12)
    np.testing.assert_allclose(rot, sc.truth.rotation.as_matrix(), atol=1e-9)
    # A Touch on a level desk: {D}'s +y is Unity's up (+y), and its +z (toward the user) is the
    # GameObject's -z (Unity's mirror), i.e. roughly toward the user, Unity's -z.
    r_u = quat_matrix(msg["orientation"])
    assert r_u[:, 1] @ [0.0, 1.0, 0.0] > 0.99
    assert (r_u @ [0.0, 0.0, -1.0])[2] < -0.8
    pushed = col.on("/sim/truth")
    assert pushed and pushed[0][1]["sim"] is True


def test_timeline_scenario_freezes_the_touch_until_release_then_follows_the_script():
    sc = Scenario(8, noise=NoiseProfile.low())
    timeline = Timeline(sc.duration_s)
    origin = 1_000_000_000
    view = TimelineScenario(sc, timeline, origin)
    assert view.duration_s == float("inf")
    np.testing.assert_allclose(view.stylus_pose(5.0).translation, sc.stylus_pose(0.0).translation)
    assert view.buttons(sc.press_times_s[0]) == 0  # no press while frozen
    # Outside: frozen, the stylus sits in the inkwell, where OpenHaptics reads (0, -65.51, -88.11) mm
    docked_mm = np.array([0.0, -65.51, -88.11])
    np.testing.assert_allclose(view.stylus_pose(5.0).translation * 1000, docked_mm, atol=1e-9)
    assert view.stylus_pose(5.0).rotation.magnitude() < 1e-12
    timeline.release(origin + 2_000_000_000)  # script starts 2 s after the Touch did
    # the script's 1 s lead-in in the inkwell runs from that release: docked until 3 s, lifted after
    for t in (2.5, 2.99):
        np.testing.assert_allclose(view.stylus_pose(t).translation * 1000, docked_mm, atol=1e-9)
    assert np.linalg.norm(view.stylus_pose(3.6).translation * 1000 - docked_mm) > 3.0
    t_touch = 2.0 + sc.press_times_s[0] + 0.01
    assert view.buttons(t_touch) & 1
    np.testing.assert_allclose(view.stylus_pose(t_touch).translation, sc.stylus_pose(t_touch - 2.0).translation)
    assert view.script_end_s == pytest.approx(2.0 + sc.duration_s)
    # after the script the Touch keeps reporting the last pose, as a real one would
    assert view.duration_s == float("inf")
    np.testing.assert_allclose(view.stylus_pose(2.0 + sc.duration_s + 30).translation,
                               sc.stylus_pose(sc.duration_s).translation)
    assert view.truth is sc.truth and view.press_times_s is sc.press_times_s  # the rest is the scenario's


def test_untracked_message_shape_without_a_pose():
    m = fingertip_message(None, False, t_ns=5, convention="openxr", seq=2)
    assert m == {"t_ns": 5, "position": [0.0, 0.0, 0.0], "tracked": False, "confidence": 0.0, "seq": 2}


def test_bad_settings_are_refused():
    sc = Scenario(9, noise=NoiseProfile.low())
    with pytest.raises(Exception, match="convention"):
        SimHeadset(sc, None, convention="directx")
    with pytest.raises(ValueError, match="transport_delay_s"):
        SimHeadset(sc, None, transport_delay_s=(0.004, 0.001))


def test_sim_xr_cli_holds_the_scene_until_stdin_gives_the_release_time_and_writes_its_counts(tmp_path):
    # How `hapticalign bench daemon` runs the headset in a process of its own on the bench's timeline.
    import os
    import subprocess
    import sys

    ep = loopback_endpoint()
    stats = tmp_path / "headset.json"
    with zenoh.open(build_config(listen=[ep])) as sub:
        got = Collector(sub, "hapticalign/cli-xr/xr/**")
        proc = subprocess.Popen([sys.executable, "-m", "hapticalign", "sim", "xr", "--seed", "3", "--move-s", "0.5,0.8",
                                 "--loop", "--station", "cli-xr", "--connect", ep, "--release-from-stdin",
                                 "--stats-out", str(stats)],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env={k: v for k, v in os.environ.items() if not k.startswith("HAPTICALIGN_")})
        try:
            assert proc.stdout.readline().strip() == "ready"
            release = time.monotonic_ns() + 200_000_000
            proc.stdin.write(f"{release}\n")
            proc.stdin.flush()
            time.sleep(1.0)
        finally:
            proc.terminate()
            proc.wait(10)
        assert proc.returncode == 0, proc.stderr.read()
        counts = json.loads(stats.read_text())
        assert counts["hmd"] > 30 and counts["fingertip"] > 15
        assert len(got.on("hmd")) > 30


def test_sim_xr_cli_refuses_a_release_time_that_is_not_a_number():
    import subprocess
    import sys

    ep = loopback_endpoint()
    proc = subprocess.run([sys.executable, "-m", "hapticalign", "sim", "xr", "--station", "cli-xr2", "--listen", ep,
                           "--release-from-stdin"], input="soon\n", capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0 and "expected a release time (ns) on stdin, got 'soon'" in proc.stderr


def test_move_s_wants_two_ordered_positive_seconds():
    import argparse

    from hapticalign.sim_devices.scene_args import add_scenario_arguments, scenario_from_args

    ap = argparse.ArgumentParser()
    add_scenario_arguments(ap)
    assert scenario_from_args(ap.parse_args(["--move-s", "0.5,0.8"])).duration_s < scenario_from_args(ap.parse_args([])).duration_s
    for bad in ("0.8,0.5", "fast", "0,1"):
        with pytest.raises(SystemExit):
            ap.parse_args(["--move-s", bad])


def test_the_headsets_batched_truth_is_the_scalar_one():
    """The headset samples a block of captures at once: the true fingertip and HMD poses it
    measures from are, to float precision, the scenario's per-sample ones."""
    sc = Scenario(5, noise=NoiseProfile.field())
    t = np.linspace(0.0, sc.duration_s, 97)
    f_pos, f_rot, h_pos, h_rot = sc.true_poses_at(t)
    for i, ti in enumerate(t):
        F, H = sc.fingertip_pose_true(ti), sc.hmd_pose(ti)
        np.testing.assert_allclose(f_pos[i], F.translation, atol=1e-12)
        np.testing.assert_allclose(h_pos[i], H.translation, atol=1e-12)
        assert (F.rotation.inv() * f_rot[i]).magnitude() < 1e-12 and (H.rotation.inv() * h_rot[i]).magnitude() < 1e-12


def test_a_stalled_headset_drops_what_is_too_old_and_never_replays_it():
    """A headset stream starved for half a second sends, when it runs again, only what it captured
    in the last 100 ms (a pose that late is no use to an app), and counts the rest as dropped."""
    from hapticalign.sim_devices.xr_samples import MAX_AGE_S, SampleStream

    period = 16_666_667                       # 60 Hz

    def measure(host_ns):
        n = len(host_ns)
        return np.zeros((n, 3)), Rotation.identity(n), np.ones(n, dtype=bool)

    st = SampleStream("hmd", period, 0, measure, "openxr")
    assert [s[0] for s in st.due(period * 3)] == [0, 1, 2, 3]
    now = period * 3 + 500_000_000            # half a second later
    late = st.due(now)
    captured = [s[1] for s in late]
    assert captured and min(captured) >= now - MAX_AGE_S * 1e9
    assert len(late) <= int(MAX_AGE_S * 60) + 1
    due_in_the_stall = now // period - 3      # captures 4 … now // period
    assert st.dropped_late + len(late) == due_in_the_stall and st.due(now) == []
