"""The bridge built for Windows (MinGW-w64, against the HD stub built as HD.dll) run under Wine,
serving TCP to the Linux daemon: the route of a Touch on a Windows PC (docs/service.md).

What this tests and what it cannot: the one bridge source, cross-built, runs as a Windows program
(Winsock, the console control handler, QueryPerformanceCounter, BCryptGenRandom) and the daemon
reads it through ``socket://`` exactly as from a Linux bridge. Wine is not Windows and the stub is
not OpenHaptics: a real Touch on real Windows was not tried.

Physical invariant: a whole calibration through it, with the bridge killed (SIGKILL, no clean-up)
and started again mid-session, lands within 5 mm / 2 degrees of the simulator's true placement.
"""
import grp
import json
import os
import signal
import subprocess
import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hapticalign.daemon.operator.keys import generate
from hapticalign.drivers import open_device
from hapticalign.errors import DeviceError, LinkAuthError
from hapticalign.zenoh_config import free_tcp_port
from support.bridge import pose_mm, sample_line, scenario_samples
from support.daemon_process import DaemonProcess
from support.station_client import open_as_client
from support.wine import build_windows_stub_bridge, make_prefix, needs_wine, stop_wineserver

pytestmark = [needs_wine, pytest.mark.timeout(420)]
RATE_HZ = 500          # trajectory records; the stub holds each until the next (the bridge runs at 1 kHz)
LEAD_S = 12.0          # the daemon and the bridge come up before the scripted user starts


@pytest.fixture(scope="module")
def wine(tmp_path_factory):
    """(the bridge .exe, the Wine environment): built and booted once for this module."""
    exe = build_windows_stub_bridge(tmp_path_factory.mktemp("win-build"))
    env = make_prefix(tmp_path_factory.mktemp("wine") / "prefix")
    yield exe, env
    stop_wineserver(env)


def windows_path(path) -> str:
    """Wine's Z: drive is the Unix root."""
    return "Z:" + str(path).replace("/", "\\")


def start(wine, traj, log_path, *args):
    exe, env = wine
    e = {**env, "HDSTUB_TRAJECTORY": windows_path(traj), "HDSTUB_CLOCK": "realtime"}
    log = open(log_path, "w")
    p = subprocess.Popen(["wine", str(exe), *args], env=e, stdout=subprocess.DEVNULL, stderr=log)
    log.close()
    return p


def connect(url, proc, timeout=30.0):
    end = time.monotonic() + timeout
    while True:
        try:
            return open_device(url, timeout=0.5)
        except DeviceError:
            assert proc.poll() is None and time.monotonic() < end, f"bridge exited {proc.poll()} or never listened"
            time.sleep(0.1)


def test_the_windows_bridge_keeps_the_exit_codes(wine, tmp_path):
    """Same exit codes as on Linux: 3 on HD_COMM_ERROR, 0 on Ctrl-C (Wine turns SIGINT into the
    console's CTRL_C_EVENT), 2 for keyless TCP on a LAN address; and frames on TCP in SI."""
    real0 = time.time_ns()
    traj = tmp_path / "trajectory.txt"
    traj.write_text(sample_line(real0, pose_mm(np.eye(3), (10.0, 20.0, -30.0)), joints=(0.1, 0.2, 0.3))
                    + f"error {real0 + 60_000_000_000} 0x0302\n")
    port = free_tcp_port()
    p = start(wine, traj, tmp_path / "a.log", "--tcp", f"127.0.0.1:{port}")
    try:
        dev = connect(f"socket://127.0.0.1:{port}", p)
        states = [dev.recv(2.0) for _ in range(500)]
        dev.shutdown()
        assert all(s is not None for s in states)
        np.testing.assert_allclose(states[-1].position, [0.010, 0.020, -0.030], atol=1e-7)   # mm on the wire, m here
        np.testing.assert_allclose(states[-1].joints_rad[:3], [0.1, 0.2, 0.3], atol=1e-6)
        assert [s.sequence for s in states] == list(range(states[0].sequence, states[0].sequence + 500))
        p.send_signal(signal.SIGINT)
        assert p.wait(20) == 0
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(10)
    assert "reader connected from 127.0.0.1" in (tmp_path / "a.log").read_text()

    traj.write_text(sample_line(real0, pose_mm(np.eye(3), (10.0, 20.0, -30.0))) + f"error {time.time_ns() + 1_500_000_000} 0x0302\n")
    p = start(wine, traj, tmp_path / "b.log", "--tcp", f"127.0.0.1:{port}")
    assert p.wait(30) == 3
    assert "HD_COMM_ERROR" in (tmp_path / "b.log").read_text()

    p = start(wine, traj, tmp_path / "c.log", "--tcp", f"0.0.0.0:{port}")
    assert p.wait(30) == 2
    assert "must be keyed" in (tmp_path / "c.log").read_text()


def test_the_windows_bridge_and_the_daemon_agree_on_the_keyed_link(wine, tmp_path):
    """The Windows build's HMAC, nonces (BCryptGenRandom) and handshake against the daemon's
    Python side; a daemon with another key is refused by it."""
    key = tmp_path / "bridge.key"
    key.write_text(os.urandom(32).hex() + "\n")
    os.chmod(key, 0o600)
    wrong = tmp_path / "wrong.key"
    wrong.write_text(os.urandom(32).hex() + "\n")
    os.chmod(wrong, 0o600)
    traj = tmp_path / "trajectory.txt"
    traj.write_text(sample_line(time.time_ns(), pose_mm(np.eye(3), (10.0, 20.0, -30.0)), joints=(0.1, 0.2, 0.3)))
    port = free_tcp_port()
    p = start(wine, traj, tmp_path / "k.log", "--tcp", f"127.0.0.1:{port}", "--key", windows_path(key))
    try:
        end = time.monotonic() + 30
        while True:
            try:
                open_device(f"keyed://127.0.0.1:{port}?key={wrong}", timeout=0.5)
                raise AssertionError("a daemon with another key was let in")
            except LinkAuthError as exc:
                assert "another station key" in str(exc)
                break
            except DeviceError:
                assert p.poll() is None and time.monotonic() < end, (tmp_path / "k.log").read_text()
                time.sleep(0.1)
        dev = open_device(f"keyed://127.0.0.1:{port}?key={key}", timeout=0.5)
        states = [dev.recv(2.0) for _ in range(500)]
        st = dev.stats()
        dev.shutdown()
        assert all(s is not None for s in states)
        np.testing.assert_allclose(states[-1].position, [0.010, 0.020, -0.030], atol=1e-7)
        assert [s.sequence for s in states] == list(range(states[0].sequence, states[0].sequence + 500))
        assert st["forged_frames"] == st["replayed_frames"] == st["crc_failures"] == 0
        p.send_signal(signal.SIGINT)
        assert p.wait(20) == 0
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(10)
    log = (tmp_path / "k.log").read_text()
    assert "its answer does not prove the station key" in log and "(keyed)" in log
    assert "1 readers refused" in log


def test_calibration_through_the_windows_bridge_survives_a_kill(wine, tmp_path):
    from hapticalign.sim_devices.physical.noise import NoiseProfile
    from hapticalign.sim_devices.physical.scenario import Scenario
    from hapticalign.sim_devices.timeline import Timeline
    from hapticalign.sim_devices.xr import SimHeadset

    # 12 presses: with 8 this scenario's estimate is 3.4 mm / 2.0 deg from the truth whatever the
    # link (the Unix-socket test's figure), too near the 2 deg bound to tell the link's share
    scenario = Scenario(1, placement="desk", n_presses=12, noise=NoiseProfile.low())
    press = scenario.press_times_s
    # the kill: in the widest gap between presses 2..6, so no press falls into the outage
    _, i = max((press[k + 1] - press[k], k) for k in range(1, 5))
    t_kill = (press[i] + press[i + 1]) / 2
    samples = scenario_samples(scenario, RATE_HZ)
    release_ns = time.monotonic_ns() + int(LEAD_S * 1e9)
    # the headset runs on the host's monotonic clock, the stub under Wine on the wall clock
    release_real_ns = release_ns + (time.time_ns() - time.monotonic_ns())
    traj = tmp_path / "trajectory.txt"
    traj.write_text("".join(sample_line(release_real_ns + int(t * 1e9), T, joints=j[:3], gimbal=j[3:], buttons=b)
                            for t, T, j, b in samples))
    assert time.monotonic_ns() < release_ns - 8e9, "writing the trajectory took too long"

    port, zport = free_tcp_port(), free_tcp_port()
    keys = tmp_path / "keys"
    generate(keys, "lab1", port=zport, group=grp.getgrgid(os.getgid()).gr_name)
    bridges = [start(wine, traj, tmp_path / "bridge1.log", "--tcp", f"127.0.0.1:{port}")]
    daemon = DaemonProcess(tmp_path, device=f"socket://127.0.0.1:{port}", endpoint=f"tcp/127.0.0.1:{zport}", station="lab1",
                    toml="[session]\nfinish_count = 12\n",   # every press of the script (default: 9)
                    extra=("--zenoh-config", str(keys / "zenoh.json5"), "--convention", "internal"))
    session = headset = None
    statuses, poses = [], []
    try:
        session = open_as_client(keys / "client.json5", daemon)
        session.declare_subscriber("hapticalign/lab1/status", lambda s: statuses.append(json.loads(s.payload.to_bytes())))
        session.declare_subscriber("hapticalign/lab1/base_pose", lambda s: poses.append(json.loads(s.payload.to_bytes())))
        timeline = Timeline(scenario.duration_s)
        timeline.release(at_ns=release_ns)
        headset = SimHeadset(scenario, session, prefix="hapticalign/lab1", convention="internal", seed=1, timeline=timeline)
        headset.start()

        # the kill: no clean-up in the bridge at all; started again, the session goes on
        time.sleep(max(0.0, (release_ns + int(t_kill * 1e9) - time.monotonic_ns()) / 1e9))
        assert bridges[0].poll() is None, (tmp_path / "bridge1.log").read_text()
        connected = [s for s in statuses if s.get("session_id") and s["device"]["connected"]]
        assert connected, f"no session on a connected device before the kill: {statuses[-1:]}\n{daemon.log_text()[-2000:]}"
        session_id = connected[-1]["session_id"]
        accepted_before = connected[-1]["presses"]["accepted"]
        bridges[0].send_signal(signal.SIGKILL)
        assert bridges[0].wait(10) == -signal.SIGKILL
        time.sleep(0.3)
        bridges.append(start(wine, traj, tmp_path / "bridge2.log", "--tcp", f"127.0.0.1:{port}"))

        end = time.monotonic() + scenario.duration_s + 40
        while time.monotonic() < end and not any(s["state"] == "finished" for s in statuses[-3:]):
            assert daemon.proc.poll() is None, daemon.log_text()[-3000:]
            assert bridges[1].poll() is None, (tmp_path / "bridge2.log").read_text()
            time.sleep(0.2)
        final = [s for s in statuses if s["state"] == "finished"]
        assert final, f"never finished: {statuses[-1] if statuses else None}\n{daemon.log_text()[-3000:]}"
        st = final[-1]
        assert st["session_id"] == session_id                      # the same session, across the kill
        assert st["presses"]["accepted"] >= 10 and st["presses"]["accepted"] > accepted_before >= 2
        assert st["device"]["stats"].get("reconnects", 0) >= 1
        assert any(not s["device"]["connected"] for s in statuses if s.get("session_id") == session_id)
        assert "reader connected from 127.0.0.1" in (tmp_path / "bridge2.log").read_text()
        pose = [p for p in poses if p["final"]][-1]
        assert pose["convention"] == "internal" and pose["session_id"] == session_id
        # physical invariant: the estimate is the simulator's true placement of the Touch
        truth = scenario.truth
        err_mm = np.linalg.norm(np.asarray(pose["position"]) - truth.translation) * 1000
        err_deg = np.degrees((Rotation.from_quat(pose["orientation"]) * truth.rotation.inv()).magnitude())
        print(f"windows bridge calibration: {st['presses']['accepted']} accepted, error {err_mm:.2f} mm / {err_deg:.2f} deg")
        assert err_mm < 5 and err_deg < 2, (err_mm, err_deg)
        # Ctrl-C (SIGINT, which Wine hands the console handler) stops it cleanly
        bridges[1].send_signal(signal.SIGINT)
        assert bridges[1].wait(20) == 0
        assert " frames made, " in (tmp_path / "bridge2.log").read_text()
    finally:
        if headset is not None:
            headset.stop()
        if session is not None:
            session.close()
        for b in bridges:
            if b.poll() is None:
                b.kill()
                b.wait(10)
        daemon.terminate()
