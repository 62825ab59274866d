"""open_device over every transport: loop://, socket:// (loopback), a real pty, hid:// (simulated
hidapi), sim://; and the errors a user sees (unplug, permission denied, bad URLs)."""
import os
import pwd
import socket
import threading
import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hapticalign.core import Pose, StylusState
from hapticalign.drivers import open_device
from hapticalign.drivers import protocol as p
from hapticalign.errors import DeviceError, DevicePermissionError
from hapticalign.sim_devices.touch import SimHidBus, SimHidTouch, SimTouch
from support.drivers import recv_n
from support.touch_placeholder import PlaceholderScenario


def frames(n, start=0):
    return [p.frame_from_pose(start + i, 1000 * i, Pose(Rotation.from_euler("z", i, degrees=True), [0.01 * i, 0, 0]), i % 4)
            for i in range(n)]


def test_loop_url_decodes_what_is_sent_and_counts_garbage():
    with open_device("loop://", timeout=0.05) as dev:
        fs = frames(5)
        dev.send(b"\x00garbage\xa5" + b"".join(p.encode_frame(f) for f in fs[:3]))
        data = bytearray(p.encode_frame(fs[3]))
        data[30] ^= 0x01
        dev.send(bytes(data) + p.encode_frame(fs[4]))
        got = recv_n(dev, 4)
        assert [s.sequence for s in got] == [0, 1, 2, 4]
        assert all(isinstance(s, StylusState) for s in got)
        np.testing.assert_allclose(got[2].position, [0.02, 0, 0])
        st = dev.stats()
        assert st["frames"] == 4 and st["crc_failures"] >= 1 and st["resyncs"] >= 1
        assert st["gaps"] == 1 and st["lost_frames"] == 1
        assert dev.recv(0.02) is None
    dev.shutdown()  # twice is fine
    with pytest.raises(DeviceError, match="shut down"):
        dev.recv(0.01)


def test_host_and_device_times_are_int_ns():
    with open_device("loop://") as dev:
        before = time.monotonic_ns()
        dev.send(p.encode_frame(frames(1)[0]))
        s = dev.recv(1.0)
        assert isinstance(s.host_time_ns, int) and before <= s.host_time_ns <= time.monotonic_ns()
        assert s.device_time_ns == 0


def test_socket_url_reads_a_bridge_on_loopback():
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]

    def serve():
        conn, _ = srv.accept()
        time.sleep(0.2)  # opening discards what was buffered before: send after it
        for f in frames(20):
            conn.sendall(p.encode_frame(f))
            time.sleep(0.001)
        time.sleep(0.3)
        conn.close()

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    dev = open_device(f"socket://127.0.0.1:{port}", timeout=0.05)
    try:
        got = recv_n(dev, 20)
        assert [s.sequence for s in got] == list(range(20))
        with pytest.raises(DeviceError):
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline:
                dev.recv(0.05)
    finally:
        dev.shutdown()
        srv.close()


def test_pty_frames_and_unplug_raise_device_error(tmp_path):
    sim = SimTouch(PlaceholderScenario(), 1000, link=str(tmp_path / "touch"))
    sim.source.skip_log = []
    sim.start()
    try:
        dev = open_device(str(tmp_path / "touch"), timeout=0.1)
        got = recv_n(dev, 50)
        assert len(got) == 50
        seqs = [s.sequence for s in got]
        # every tick in order; a gap only where the simulated Touch, starved in this process, skipped one
        skipped = {first + i for first, n in sim.skip_log() for i in range(n)}
        assert seqs == [k for k in range(seqs[0], seqs[-1] + 1) if k not in skipped]
        assert got[0].joints_rad.shape == (6,)
        sim.unplug()
        assert not os.path.lexists(tmp_path / "touch")
        with pytest.raises(DeviceError, match="disconnected"):
            for _ in range(100):
                dev.recv(0.05)
        dev.shutdown()
        with pytest.raises(DeviceError, match="no such device"):
            open_device(str(tmp_path / "touch"))
    finally:
        sim.stop()


def test_permission_denied_names_the_fix():
    """A real EACCES: the pty is mode 000 and the opener is an unprivileged user (a forked child
    that drops to nobody when the tests run as root)."""
    sim = SimTouch(PlaceholderScenario(), 200, faults="eperm").start()
    try:
        if os.geteuid() != 0:
            with pytest.raises(DevicePermissionError, match="dialout"):
                open_device(sim.pty_path)
            return
        nobody = pwd.getpwnam("nobody")
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:  # child: drop privileges, try, report through the pipe, never return into pytest
            try:
                os.setgid(nobody.pw_gid)
                os.setuid(nobody.pw_uid)
                try:
                    open_device(sim.pty_path)
                    msg = "OPENED"
                except DevicePermissionError as exc:
                    msg = "DENIED " + str(exc)
                except Exception as exc:  # noqa: BLE001 - reported to the parent
                    msg = f"OTHER {type(exc).__name__}: {exc}"
                os.write(w, msg.encode())
            finally:
                os._exit(0)
        os.close(w)
        os.waitpid(pid, 0)
        msg = os.read(r, 4096).decode()
        os.close(r)
        assert msg.startswith("DENIED"), msg
        assert "dialout" in msg and "99-hapticalign-touch.rules" in msg
    finally:
        sim.stop()


def test_hid_url_reads_reports_and_reports_unplug():
    bus = SimHidBus()
    touch = SimHidTouch(PlaceholderScenario(), bus, 1000, serial="T1").start()
    try:
        dev = open_device("hid://2988:0302?serial=T1", timeout=0.1, hid_module=bus)
        got = recv_n(dev, 30)
        assert len(got) == 30 and got[-1].sequence > got[0].sequence
        assert dev.stats()["frames"] >= 30
        touch.unplug()
        with pytest.raises(DeviceError, match="disconnected"):
            for _ in range(50):
                dev.recv(0.05)
        dev.shutdown()
        with pytest.raises(DeviceError, match="no HID device 2988:0302"):
            open_device("hid://2988:0302", hid_module=bus)
        touch.replug()
        with open_device("hid://2988:0302", hid_module=bus) as again:
            assert again.recv(1.0) is not None
    finally:
        touch.stop()


def test_hid_counts_corrupt_reports_and_never_raises_for_them():
    bus = SimHidBus()
    touch = SimHidTouch(PlaceholderScenario(), bus, 1000, faults="bitflip=0.2,garbage=0.1,truncate=0.1", seed=2).start()
    try:
        with open_device("hid://2988:0302", hid_module=bus) as dev:
            got = recv_n(dev, 200)
            st = dev.stats()
        assert len(got) == 200
        assert st["crc_failures"] + st["invalid_frames"] > 10
    finally:
        touch.stop()


def test_hid_present_but_unopenable_is_a_permission_error():
    bus = SimHidBus()
    touch = SimHidTouch(PlaceholderScenario(), bus, 100, faults="eperm").start()
    try:
        with pytest.raises(DevicePermissionError, match="udev rule"):
            open_device("hid://2988:0302", hid_module=bus)
    finally:
        touch.stop()


def test_sim_url_paces_frames_in_real_time():
    with open_device("sim://?seed=1&rate=500&faults=garbage=0.05;bitflip=0.02", scenario=PlaceholderScenario()) as dev:
        t0 = time.monotonic()
        got = recv_n(dev, 100)
        dt = time.monotonic() - t0
        st = dev.stats()
    assert len(got) == 100
    assert 0.1 < dt < 1.0  # 100 frames at 500 Hz is 0.2 s
    assert st["resyncs"] > 0


def test_sim_url_uses_the_physical_scenario_by_default():
    with open_device("sim://?seed=3&rate=1000") as dev:
        s = dev.recv(1.0)
    # the physical script starts with the stylus docked, where OpenHaptics reads it: about
    # (0, -65.5, -88.1) mm, not {D}'s origin (research: a Touch driver's comment; the home_inkwell
    # protocol vector), flagged in the inkwell and calibrated (status bits 0 and 1); the
    # placeholder scenario's stylus is 6 cm away, never docked
    assert s is not None and np.allclose(np.asarray(s.position) * 1000, [0.0, -65.51, -88.11], atol=0.01), s.position
    assert s.flags == p.STATUS_INKWELL | p.STATUS_CALIBRATED == 0b11 and s.buttons == 0


@pytest.mark.parametrize("url, match", [
    ("hid://zz:0302", "hex ids"),
    ("hid://2988:0302?colour=red", "unknown option"),
    ("sim://?speed=3", "unknown option"),
    ("sim://?faults=unplug=1+1", "need a port"),
    ("sim://?faults=wobble=1", "unknown fault"),
    ("", "non-empty"),
    ("/dev/definitely-not-a-touch", "no such device"),
])
def test_bad_urls_say_what_is_wrong(url, match):
    with pytest.raises(DeviceError, match=match):
        open_device(url, scenario=PlaceholderScenario()) if url.startswith("sim") else open_device(url)


def test_simulated_hidapi_handle_keeps_hidapi_semantics():
    bus = SimHidBus()
    touch = SimHidTouch(PlaceholderScenario(), bus, 50, serial="S9")
    h = bus.device()
    with pytest.raises(ValueError, match="not open"):
        h.read(96, 10)
    with pytest.raises(OSError, match="open failed"):
        h.open(0x2988, 0x0302)  # not plugged yet
    touch.start()
    try:
        info = bus.enumerate(0x2988, 0x0302)
        assert [d["serial_number"] for d in info] == ["S9"] and bus.enumerate(0x1234) == []
        h.open_path(info[0]["path"])
        t0 = time.monotonic()
        rep = []
        while not rep and time.monotonic() - t0 < 1.0:
            rep = h.read(96, 100)
        assert len(rep) == 96 and rep[0] == p.HID_REPORT_ID and all(isinstance(b, int) for b in rep)
        h.set_nonblocking(1)
        while h.read(96):
            pass  # drain
        t0 = time.monotonic()
        assert h.read(96) == [] and time.monotonic() - t0 < 0.01  # non-blocking: at once
        h.set_nonblocking(0)
        assert h.write(b"\x00\x01") == 2
        assert h.get_serial_number_string() == "S9"
        touch.unplug()
        with pytest.raises(OSError, match="read error"):
            h.read(96, 50)
        h.close()
        with pytest.raises(ValueError, match="not open"):
            h.read(96, 10)
    finally:
        touch.stop()


def test_simulated_hidapi_read_times_out_with_an_empty_list():
    bus = SimHidBus()
    touch = SimHidTouch(PlaceholderScenario(), bus, 1000, faults="stall=0+5").start()
    try:
        h = bus.device()
        h.open(0x2988, 0x0302)
        t0 = time.monotonic()
        assert h.read(96, 80) == []
        assert 0.07 < time.monotonic() - t0 < 0.5
    finally:
        touch.stop()


def test_the_simulated_hidapi_has_the_installed_hidapis_names_and_signatures():
    """The mock must not drift from the real library (cython-hidapi, import ``hid``): every method
    the simulated handle offers exists on ``hid.device`` with the same parameters and defaults, and
    the bus's ``enumerate`` / ``device`` are the module's."""
    import inspect

    hid = pytest.importorskip("hid")
    from hapticalign.sim_devices.touch.hid_sim import SimHidHandle

    def params(fn):
        return [(q.name, q.default, q.kind) for q in inspect.signature(fn).parameters.values()]

    ours = [n for n in dir(SimHidHandle) if not n.startswith("_")]
    assert ours and set(ours) <= set(dir(hid.device)), set(ours) - set(dir(hid.device))
    for name in ours:
        assert params(getattr(SimHidHandle, name)) == params(getattr(hid.device, name)), name
    assert params(SimHidBus.enumerate) == [("self", inspect.Parameter.empty, inspect.Parameter.POSITIONAL_OR_KEYWORD)] + \
        params(hid.enumerate)
    assert callable(hid.device) and callable(SimHidBus().device)


def test_the_simulated_hidapi_fails_as_the_installed_hidapi_does_without_a_device():
    """Behaviour taken from the real library on this machine (no Touch attached): the same
    exception type and message for each call on a handle that is not open, and for opening an
    absent device."""
    hid = pytest.importorskip("hid")
    if hid.enumerate(0x2988, 0x0302):
        pytest.skip("a real Touch HID is attached")

    def outcome(call):
        try:
            return ("ok", call())
        except Exception as e:   # the type and text are what is compared
            return (type(e).__name__, str(e))

    calls = {
        "read": lambda h: h.read(96, 10),
        "write": lambda h: h.write([0] * 8),
        "serial": lambda h: h.get_serial_number_string(),
        "product": lambda h: h.get_product_string(),
        "manufacturer": lambda h: h.get_manufacturer_string(),
        "open": lambda h: h.open(0x2988, 0x0302),
        "open_path": lambda h: h.open_path(b"/dev/hidraw-none"),
        "set_nonblocking": lambda h: h.set_nonblocking(1),
        "close": lambda h: h.close(),
    }
    for name, call in calls.items():
        assert outcome(lambda: call(SimHidBus().device())) == outcome(lambda: call(hid.device())), name
