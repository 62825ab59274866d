"""The OpenHaptics bridge's main program (drivers/bridge/hapticalign_bridge.c), built and run against
a stub of the HD API (drivers/bridge/hdstub: the calls the bridge makes, scripted by a trajectory).

Expected values are written out by hand: a stylus pose OpenHaptics reports as a column-major 4x4
in mm must reach the daemon's driver as metres and the same rotation; button bits and angles pass
through; a device error (HD_COMM_ERROR, the Touch unplugged) makes the bridge exit non-zero."""
import os
import shutil
import socket
import subprocess
import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hapticalign.drivers import open_device
from hapticalign.drivers.protocol import STATUS_CALIBRATED, STATUS_INKWELL
from hapticalign.errors import DeviceError
from support.bridge import needs_cc, pose_mm, sample_line

pytestmark = [needs_cc, pytest.mark.timeout(120)]

# 90 degrees about the device's +y (up): stylus x -> -z, z -> +x
R_Y90 = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


def _start(bridge, tmp_path, lines, *args, env=None):
    traj = tmp_path / "trajectory.txt"
    traj.write_text("".join(lines))
    e = {**os.environ, "HDSTUB_TRAJECTORY": str(traj), **(env or {})}
    log = open(tmp_path / "bridge.log", "w")
    p = subprocess.Popen([str(bridge), *args], env=e, stdout=subprocess.PIPE if not args else None, stderr=log)
    log.close()
    return p


def _connect(url, proc, timeout=10.0):
    end = time.monotonic() + timeout
    while True:
        try:
            return open_device(url, timeout=0.2)
        except DeviceError:
            if proc.poll() is not None or time.monotonic() > end:
                raise
            time.sleep(0.02)


def _stop(p):
    if p.poll() is None:
        p.terminate()
    return p.wait(10)


def test_the_stubbed_bridge_serves_si_states_on_its_socket(bridge, tmp_path):
    t0 = time.monotonic_ns()
    lines = [sample_line(t0, pose_mm(np.eye(3), (10.0, 20.0, -30.0)), joints=(0.1, 0.2, 0.3), gimbal=(-0.4, 0.5, 0.6)),
             sample_line(t0 + 3_000_000_000, pose_mm(R_Y90, (55.0, -65.5, 80.25)), buttons=1, inkwell=1)]
    sock = tmp_path / "touch.sock"
    p = _start(bridge, tmp_path, lines, "--listen", str(sock))
    try:
        dev = _connect(f"unix://{sock}", p)
        assert (sock.stat().st_mode & 0o777) == 0o660     # the socket's group may connect, nobody else
        first = dev.recv(2.0)
        np.testing.assert_allclose(first.position, [0.010, 0.020, -0.030], atol=1e-7)
        np.testing.assert_allclose(first.orientation.as_matrix(), np.eye(3), atol=1e-6)
        np.testing.assert_allclose(first.joints_rad, [0.1, 0.2, 0.3, -0.4, 0.5, 0.6], atol=1e-6)
        assert first.buttons == 0
        # the bridge stamps frames on its CLOCK_MONOTONIC, the host's
        assert abs(first.device_time_ns - time.monotonic_ns()) < 2_000_000_000
        last, n, seqs = first, 0, []
        while last.buttons == 0 and n < 10_000:
            s = dev.recv(2.0)
            assert s is not None
            seqs.append(s.sequence)
            last, n = s, n + 1
        np.testing.assert_allclose(last.position, [0.055, -0.0655, 0.08025], atol=1e-7)
        np.testing.assert_allclose(last.orientation.as_matrix(), R_Y90, atol=1e-6)
        assert Rotation.from_matrix(R_Y90).apply([1, 0, 0]) == pytest.approx([0, 0, -1], abs=1e-12)
        assert last.buttons == 1 and last.flags & STATUS_INKWELL and last.flags & STATUS_CALIBRATED
        assert np.all(np.diff(seqs) == 1)                 # one frame per servo tick, none lost
        assert 2000 <= n <= 4000                          # ~3 s at the 1 kHz servo rate
        dev.shutdown()
    finally:
        assert _stop(p) == 0


def test_a_second_reader_is_served_after_the_first_goes(bridge, tmp_path):
    sock = tmp_path / "touch.sock"
    p = _start(bridge, tmp_path, [sample_line(time.monotonic_ns(), pose_mm(np.eye(3), (1.0, 2.0, 3.0)))],
               "--listen", str(sock))
    try:
        for _ in range(2):
            dev = _connect(f"unix://{sock}", p)
            assert dev.recv(2.0) is not None
            dev.shutdown()
            time.sleep(0.2)
        assert p.poll() is None
    finally:
        assert _stop(p) == 0


def test_a_device_error_makes_the_bridge_exit_nonzero(bridge, tmp_path):
    sock = tmp_path / "touch.sock"
    t0 = time.monotonic_ns()
    lines = [sample_line(t0, pose_mm(np.eye(3), (0.0, 0.0, 0.0))),
             f"error {t0 + 4_000_000_000} 0x0302\n"]   # HD_COMM_ERROR, 4 s in
    p = _start(bridge, tmp_path, lines, "--listen", str(sock))
    dev = _connect(f"unix://{sock}", p)
    states = 0
    with pytest.raises(DeviceError, match="disconnected"):
        while time.monotonic_ns() < t0 + 10_000_000_000:
            if dev.recv(1.0) is not None:
                states += 1
    assert p.wait(10) == 3
    assert states > 1000
    log = (tmp_path / "bridge.log").read_text()
    assert "HD_COMM_ERROR" in log and "0x0302" in log


def test_no_touch_at_init_exits_1_naming_hdInitDevice(bridge, tmp_path):
    p = _start(bridge, tmp_path, [sample_line(0, np.eye(4))], "--listen", str(tmp_path / "s.sock"),
               env={"HDSTUB_INIT_ERROR": "0x0302"})
    assert p.wait(10) == 1
    assert "hdInitDevice" in (tmp_path / "bridge.log").read_text()


@pytest.mark.skipif(shutil.which("systemd-socket-activate") is None, reason="systemd-socket-activate not installed")
def test_socket_activation_serves_the_socket_systemd_passes(bridge, tmp_path):
    """As hapticalign-bridge@.socket starts it: systemd's own socket activation (LISTEN_FDS=1, LISTEN_PID,
    the listening socket on fd 3), here by systemd-socket-activate."""
    path = tmp_path / "touch.sock"
    traj = tmp_path / "trajectory.txt"
    traj.write_text(sample_line(time.monotonic_ns(), pose_mm(np.eye(3), (7.0, 8.0, 9.0))))
    log = open(tmp_path / "activate.log", "w")
    p = subprocess.Popen(["systemd-socket-activate", "-l", str(path), "-E", f"HDSTUB_TRAJECTORY={traj}", str(bridge)],
                         stderr=log)
    try:
        dev = _connect(f"unix://{path}", p)
        s = dev.recv(5.0)
        assert s is not None, (tmp_path / "activate.log").read_text()
        np.testing.assert_allclose(s.position, [0.007, 0.008, 0.009], atol=1e-7)
        dev.shutdown()
    finally:
        _stop(p)
    assert "reader connected" in (tmp_path / "activate.log").read_text()
    # started by systemd with a socket, an --out of its own is a usage error
    other = tmp_path / "b.sock"
    p = subprocess.Popen(["systemd-socket-activate", "-l", str(other), "-E", f"HDSTUB_TRAJECTORY={traj}", str(bridge),
                          "--out", "-"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    c = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    end = time.monotonic() + 10
    while time.monotonic() < end:
        try:
            c.connect(str(other))
            break
        except OSError:
            time.sleep(0.02)
    assert p.wait(10) == 2 and b"systemd" in p.stderr.read()
    c.close()
