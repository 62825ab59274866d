"""The scene: one Scenario drives the simulated Touch (real pty, read by the real DeviceReader) and the
simulated headset (real zenoh on loopback) on one clock. Checked: both show the same world at the
same host instant, the world waits for release, and the CLI reports and gives up cleanly."""
import json
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import zenoh

from hapticalign.zenoh_config import build_config, loopback_endpoint
from hapticalign.drivers import ButtonEvent, DeviceReader
from hapticalign.sim_devices.physical.noise import NoiseProfile
from hapticalign.sim_devices.physical.scenario import Scenario
from hapticalign.sim_devices.scene import Scene

PREFIX = "hapticalign/test-scene"


def test_touch_and_headset_show_the_same_world_at_the_same_instant(tmp_path):
    sc = Scenario(11, noise=NoiseProfile.noise_free(), n_presses=6)
    ep = loopback_endpoint()
    tips, presses = [], []
    lock = threading.Lock()

    def on_tip(sample):
        with lock:
            tips.append(json.loads(sample.payload.to_bytes()))

    def on_event(ev):
        if isinstance(ev, ButtonEvent) and ev.pressed and ev.button == 1:
            presses.append(ev)

    with zenoh.open(build_config(listen=[ep])) as a, zenoh.open(build_config(connect=[ep])) as b:
        b.declare_subscriber(f"{PREFIX}/xr/fingertip", on_tip)
        link = str(tmp_path / "touch")
        scene = Scene(sc, a, prefix=PREFIX, link=link, seed=11)
        scene.touch.source.skip_log = []     # the ticks a starved Touch could not send
        with scene:
            assert os.path.islink(link)
            with DeviceReader(link) as reader:
                reader.add_listener(on_event)
                time.sleep(0.5)
                assert presses == [] and reader.connected  # frozen world: no press before release
                frozen = reader.latest()
                np.testing.assert_allclose(frozen.position, sc.stylus_pose(0.0).translation, atol=1e-4)
                release = scene.release()
                deadline = time.monotonic() + sc.press_times_s[0] + 3.0
                while not presses and time.monotonic() < deadline:
                    time.sleep(0.02)
            offset = scene.headset.source_offset_ns
            touch_started_ns = scene.touch.started_ns
    assert presses, "no button press came through the pty"
    press = presses[0]
    # the Touch stamps device time on its own tick grid from its start (clock "scenario"), so the
    # press maps back onto host time exactly, however late the pty delivered it
    press_host_ns = touch_started_ns + press.device_time_ns
    expected_ns = release + int(sc.press_times_s[0] * 1e9)
    # within 2 ms (the release's phase on the 1 ms tick grid), or later by ticks the Touch skipped
    # for lack of CPU: their click is reported from the first tick sent after them
    skipped = {first + i for first, n in scene.touch.skip_log() for i in range(n)}
    k_press, k_due = press.device_time_ns // 1_000_000, (expected_ns - touch_started_ns) / 1e6
    late_by_skips = all(k in skipped for k in range(int(k_due + 2) + 1, k_press))
    assert -2e6 <= press_host_ns - expected_ns <= 2e6 or (press_host_ns > expected_ns and late_by_skips), (
        (press_host_ns - expected_ns) / 1e6, sorted(k for k in skipped if k_due - 5 <= k <= k_press))
    assert 0 <= press.host_time_ns - press_host_ns < 500e6  # delivered through the pty, not before
    # the device reports the scenario's stylus pose at that instant
    t_press = (press_host_ns - release) / 1e9
    np.testing.assert_allclose(press.state.position, sc.stylus_pose(t_press).translation, atol=1e-4)
    # and the headset's fingertip sample nearest that host time shows the same world
    with lock:
        near = min(tips, key=lambda m: abs((m["t_ns"] - offset) - press_host_ns))
    t_tip = ((near["t_ns"] - offset) - release) / 1e9
    assert abs(t_tip - t_press) < 0.02  # one 30 Hz frame apart at most
    x, y, z = near["position"]
    seen = np.array([-z, -x, y])      # OpenXR (right, up, back) -> internal (forward, left, up), by hand
    np.testing.assert_allclose(seen, sc.fingertip_pose_true(t_tip).translation, atol=1e-9)
    # the fingertip is where the stylus (through T_W_D) and the grip put it
    via_device = sc.truth.apply(sc.stylus_pose(t_tip).translation)
    assert np.linalg.norm(seen - via_device) < 0.08  # fingertip within a grip's length of the gimbal


def test_scene_cli_prints_ready_and_gives_up_without_a_daemon(tmp_path):
    link = tmp_path / "touch"
    proc = subprocess.run(
        [sys.executable, "-m", "hapticalign", "sim", "scene", "--seed", "3", "--noise", "low", "--link", str(link),
         "--station", "test-scene-cli", "--wait-for-daemon", "0.5"],
        capture_output=True, text=True, timeout=30,
    )
    lines = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    assert proc.returncode == 1, proc.stderr
    assert lines[0]["event"] == "ready" and lines[0]["link"] == str(link)
    assert lines[0]["prefix"] == "hapticalign/test-scene-cli" and len(lines[0]["press_times_s"]) == 8
    assert lines[-1]["event"] == "done" and lines[-1]["ok"] is False
    # Outside: the announced world is the script's spec. A desk tilts 1-2°, so {D}'s +y (up) is
    # within 2° of the world's up (internal +z), and the Touch faces the user within the 30° yaw:
    # {D}'s +z (toward the user) within 32° of −x_W. The quaternion is x, y, z, w.
    x, y, z, w = lines[0]["truth_internal"]["orientation"]
    assert x * x + y * y + z * z + w * w == pytest.approx(1.0, abs=1e-9)
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    assert r[:, 1] @ [0.0, 0.0, 1.0] >= np.cos(np.radians(2.0)) - 1e-12
    assert r[:, 2] @ [-1.0, 0.0, 0.0] >= np.cos(np.radians(32.0))
    # presses: a 1 s lead-in, then per press a 1-2 s move and a 0.5 s hold pressed at its middle
    times = np.array(lines[0]["press_times_s"])
    assert 1.0 + 1.0 + 0.25 <= times[0] <= 1.0 + 2.0 + 0.25
    assert np.all((np.diff(times) >= 1.5) & (np.diff(times) <= 2.5))
    # the world it announces is the Scenario any other process builds from the same seed (a guard)
    same = Scenario(3, noise=NoiseProfile.low())
    np.testing.assert_allclose(lines[0]["truth_internal"]["position"], same.truth.translation, atol=1e-12)
    np.testing.assert_allclose(lines[0]["press_times_s"], same.press_times_s, atol=1e-12)
    assert "no daemon on hapticalign/test-scene-cli/alive" in proc.stderr
    assert not link.exists()  # the pty link is removed on the way out


def test_scene_waits_for_the_daemon_liveliness_token_then_releases(tmp_path):
    ep = loopback_endpoint()
    proc = subprocess.Popen(
        [sys.executable, "-m", "hapticalign", "sim", "scene", "--seed", "3", "--noise", "low", "--link", str(tmp_path / "t"),
         "--station", "test-scene-live", "--listen", ep, "--wait-for-daemon", "20", "--settle", "0.1"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        assert json.loads(proc.stdout.readline())["event"] == "ready"
        with zenoh.open(build_config(connect=[ep])) as s:
            token = s.liveliness().declare_token("hapticalign/test-scene-live/alive")
            line = json.loads(proc.stdout.readline())
            assert line["event"] == "released" and line["at_ns"] > 0
            token.undeclare()
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    assert proc.returncode == 0, proc.stderr.read()
