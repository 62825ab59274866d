"""The supervisor's decisions: READY only with the device, pings only while the worker turns, STATUS, reload.

The daemon here is a stand-in with the two things the supervisor reads (status(), heartbeat_ns);
the real process is exercised in test_service_process.py."""
import socket
import threading
import time

import pytest

from hapticalign.daemon.service.sd_notify import Notifier
from hapticalign.daemon.service.supervisor import Supervisor, status_line
from hapticalign.errors import ConfigError


class Clock:
    def __init__(self):
        self.t = 1_000_000_000_000

    def __call__(self):
        return self.t


class StandIn:
    def __init__(self, clock):
        self.clock = clock
        self.heartbeat_ns = clock()
        self.connected = False

    def status(self):
        return {"state": "idle", "session_id": None, "presses": {"accepted": 0, "rejected": 0},
                "device": {"connected": self.connected, "url": "/dev/hapticalign-touch", "reason": "no such file"},
                "recording": {"enabled": True, "ok": True}, "calibrated": False, "malformed": {"total": 0}}


@pytest.fixture
def rx(tmp_path):
    path = str(tmp_path / "n.sock")
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(path)
    s.setblocking(False)
    yield path, s
    s.close()


def drain(s):
    out = []
    while True:
        try:
            out.append(s.recv(4096).decode())
        except BlockingIOError:
            return out


def test_ready_waits_for_the_device_and_pings_stop_when_the_worker_hangs(rx):
    path, s = rx
    clock = Clock()
    d = StandIn(clock)
    n = Notifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "4000000"})
    sup = Supervisor(d, n, clock=clock)
    assert sup.stall_s == 2.0
    sup.step()
    msgs = drain(s)
    assert not any("READY=1" in m for m in msgs)
    assert any(m.startswith("EXTEND_TIMEOUT_USEC=") for m in msgs)
    assert any("STATUS=starting:" in m and "gone (no such file); waiting for it" in m for m in msgs)
    assert "WATCHDOG=1" in msgs            # alive while waiting for the device too
    d.connected = True
    sup.step()
    msgs = drain(s)
    assert [m for m in msgs if m.startswith("READY=1")] and sup.ready_sent
    # the worker turns: pings go on (once a quarter interval has passed)
    n._last_ping -= 2.0
    clock.t += 1_000_000_000
    d.heartbeat_ns = clock()
    sup.step()
    assert "WATCHDOG=1" in drain(s)
    # the worker hangs: no more pings, STATUS says why
    clock.t += 3_000_000_000
    n._last_ping -= 2.0
    sup.step()
    msgs = drain(s)
    assert "WATCHDOG=1" not in msgs and sup.stalled
    assert any("stalled" in m for m in msgs)
    # and when it runs again, pings resume
    d.heartbeat_ns = clock()
    sup.step()
    assert "WATCHDOG=1" in drain(s) and not sup.stalled


def test_a_daemon_without_heartbeat_is_refused():
    class NoBeat:
        def status(self):
            return {}

    with pytest.raises(AttributeError, match="heartbeat_ns"):
        Supervisor(NoBeat(), Notifier({})).step()


def test_run_reloads_on_hup_and_says_stopping(rx):
    path, s = rx
    clock = time.monotonic_ns
    calls = []

    def reload():
        calls.append(1)
        if len(calls) == 2:
            raise ConfigError("capture.window_ms: -1.0 is impossible; must be >= 1.0")
        return "applied capture.window_ms=80.0"

    class Beating(StandIn):
        @property
        def heartbeat_ns(self):
            return time.monotonic_ns()

        @heartbeat_ns.setter
        def heartbeat_ns(self, v):
            pass

    d = Beating(clock)
    d.connected = True
    sup = Supervisor(d, Notifier({"NOTIFY_SOCKET": path}), reload=reload, poll_s=0.01)
    stop, hup = threading.Event(), threading.Event()
    t = threading.Thread(target=sup.run, args=(stop, hup))
    t.start()
    try:
        for _ in range(2):
            hup.set()
            deadline = time.monotonic() + 2
            while hup.is_set() and time.monotonic() < deadline:
                time.sleep(0.01)
            time.sleep(0.05)
    finally:
        stop.set()
        t.join(2)
    msgs = "\n".join(drain(s))
    assert len(calls) == 2 and sup.reloads == 1
    assert "RELOADING=1" in msgs and "STATUS=reloaded: applied capture.window_ms=80.0" in msgs
    assert "reload refused, running configuration kept: capture.window_ms" in msgs
    assert msgs.rstrip().endswith("STOPPING=1\nSTATUS=stopping: finishing recordings")


def test_status_line_names_the_trouble():
    st = {"state": "collecting", "session_id": "abc", "presses": {"accepted": 4, "rejected": 1},
          "device": {"connected": False, "url": "/dev/x", "reason": "disconnected: EIO"},
          "recording": {"enabled": True, "ok": False, "error": "No space left on device"},
          "calibrated": True, "malformed": {"total": 7}}
    line = status_line(st)
    assert "session abc: 4 accepted, 1 rejected" in line
    assert "stylus device /dev/x gone (disconnected: EIO); waiting for it" in line
    assert "RECORDING FAILED: No space left on device" in line and "7 malformed" in line


def test_a_status_that_fails_stops_the_pings_but_not_the_loop(rx):
    path, s = rx

    class Broken:
        heartbeat_ns = property(lambda self: time.monotonic_ns())

        def status(self):
            raise RuntimeError("status cannot be built")

    sup = Supervisor(Broken(), Notifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "400000"}), poll_s=0.02)
    stop = threading.Event()
    t = threading.Thread(target=sup.run, args=(stop,))
    t.start()
    time.sleep(0.3)
    stop.set()
    t.join(2)
    msgs = drain(s)
    assert not t.is_alive()
    assert "WATCHDOG=1" not in msgs and msgs[-1].startswith("STOPPING=1")
