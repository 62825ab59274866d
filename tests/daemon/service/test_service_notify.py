"""sd_notify over a real AF_UNIX datagram socket (path and abstract), as systemd would receive it."""
import os
import socket
import uuid

import pytest

from hapticalign.daemon.service.sd_notify import Notifier, parse_address, watchdog_interval_s


@pytest.fixture
def receiver(tmp_path):
    path = str(tmp_path / "notify.sock")
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(path)
    s.settimeout(2.0)
    yield path, s
    s.close()


def recv(s):
    return s.recv(4096).decode().split("\n")


def test_ready_status_watchdog_stopping_reach_the_socket(receiver):
    path, s = receiver
    n = Notifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "10000000"})
    assert n.enabled and n.watchdog_s == 10.0
    assert n.ready("up: device connected")
    assert recv(s) == ["READY=1", "STATUS=up: device connected"]
    assert n.status("collecting\nsession  x")
    assert recv(s) == ["STATUS=collecting session x"]
    assert not n.status("collecting session x")     # unchanged status is not resent
    assert n.watchdog()
    assert recv(s) == ["WATCHDOG=1"]
    assert not n.watchdog_due()                     # just pinged: next one after a quarter interval
    assert n.watchdog_due(now=n._last_ping + 2.6)
    assert n.extend_timeout(4.0)
    assert recv(s) == ["EXTEND_TIMEOUT_USEC=4000000"]
    assert n.reloading()
    lines = recv(s)
    assert lines[0] == "RELOADING=1" and lines[1].startswith("MONOTONIC_USEC=") and int(lines[1].split("=")[1]) > 0
    assert n.stopping()
    assert recv(s) == ["STOPPING=1"]
    assert n.sent == {"READY": 1, "STATUS": 1, "WATCHDOG": 1, "EXTEND_TIMEOUT_USEC": 1, "RELOADING": 1, "STOPPING": 1}
    n.close()


def test_abstract_namespace_socket():
    name = "hapticalign-test-" + uuid.uuid4().hex
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(b"\0" + name.encode())
    s.settimeout(2.0)
    try:
        n = Notifier({"NOTIFY_SOCKET": "@" + name})
        assert n.ready()
        assert recv(s) == ["READY=1"]
    finally:
        s.close()


def test_no_socket_is_a_silent_no_op():
    n = Notifier({})
    assert not n.enabled and n.watchdog_s is None
    assert not n.ready("x") and not n.watchdog() and not n.stopping()
    assert not n.watchdog_due()


def test_a_vanished_manager_is_counted_not_raised(tmp_path):
    n = Notifier({"NOTIFY_SOCKET": str(tmp_path / "gone.sock")})
    assert n.enabled
    assert not n.ready() and not n.watchdog()
    assert n.failures == 2 and n.last_error


def test_bad_assignment_is_refused(receiver):
    n = Notifier({"NOTIFY_SOCKET": receiver[0]})
    with pytest.raises(ValueError, match="KEY=VALUE"):
        n.send("READY=1\nSTOPPING=1")
    with pytest.raises(ValueError):
        n.send("READY")


def test_watchdog_belongs_to_the_named_pid_only():
    assert watchdog_interval_s({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(os.getpid())}) == 2.0
    assert watchdog_interval_s({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(os.getpid() + 1)}) is None
    assert watchdog_interval_s({"WATCHDOG_USEC": "nonsense"}) is None
    assert watchdog_interval_s({"WATCHDOG_USEC": "0"}) is None


def test_addresses():
    assert parse_address("/run/systemd/notify") == "/run/systemd/notify"
    assert parse_address("@/org/x") == b"\0/org/x"
    assert parse_address("vsock:2:1234") is None
    assert parse_address("") is None and parse_address(None) is None


# sd_notify(3): the datagram is newline-separated VARIABLE=VALUE assignments; variable names are
# upper-case ASCII letters, digits and underscores; the values below are the documented ones.
DOCUMENTED = {
    "READY": r"1", "STOPPING": r"1", "WATCHDOG": r"1", "RELOADING": r"1",
    "STATUS": r"[^\n]*", "MONOTONIC_USEC": r"[0-9]+", "EXTEND_TIMEOUT_USEC": r"[0-9]+",
}


def _documented(datagram: bytes) -> list[tuple[str, str]]:
    import re

    text = datagram.decode("utf-8")
    out = []
    for line in text.split("\n"):
        m = re.fullmatch(r"([A-Z][A-Z0-9_]*)=(.*)", line)
        assert m, f"{line!r} is not VARIABLE=VALUE"
        name, value = m.groups()
        assert name in DOCUMENTED and re.fullmatch(DOCUMENTED[name], value), line
        out.append((name, value))
    return out


def _every_message(n):
    """Each kind of message the daemon sends, in order, with what it stands for."""
    return [
        (lambda: n.ready("up: device connected"), ["--ready", "--status=up: device connected"]),
        (lambda: n.status("collecting session x"), ["STATUS=collecting session x"]),
        (n.watchdog, ["WATCHDOG=1"]),
        (lambda: n.extend_timeout(4.0), ["EXTEND_TIMEOUT_USEC=4000000"]),
        (n.stopping, ["STOPPING=1"]),
    ]


def test_every_message_is_in_the_documented_datagram_format(receiver):
    path, s = receiver
    n = Notifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "10000000"})
    got = []
    for send, _ in _every_message(n):
        assert send()
        got.append(_documented(s.recv(4096)))
    assert n.reloading()
    reload = _documented(s.recv(4096))
    assert got[0] == [("READY", "1"), ("STATUS", "up: device connected")]
    assert got[3] == [("EXTEND_TIMEOUT_USEC", "4000000")]     # 4 s in microseconds
    assert [k for k, _ in reload] == ["RELOADING", "MONOTONIC_USEC"]
    # MONOTONIC_USEC is CLOCK_MONOTONIC in microseconds (sd_notify(3), for RELOADING=1)
    import time
    assert abs(int(reload[1][1]) - time.clock_gettime_ns(time.CLOCK_MONOTONIC) // 1000) < 5_000_000
    n.close()


def test_each_datagram_is_the_one_systemds_own_systemd_notify_sends(receiver):
    """systemd-notify (systemd's client) writes the same bytes for the same assignments."""
    import shutil
    import subprocess

    if shutil.which("systemd-notify") is None:
        pytest.skip("systemd-notify is not installed (apt-get install systemd)")
    path, s = receiver
    n = Notifier({"NOTIFY_SOCKET": path})
    env = {**os.environ, "NOTIFY_SOCKET": path}
    for send, args in _every_message(n):
        assert send()
        ours = s.recv(4096)
        # --no-block: no barrier round-trip, which needs a real service manager on the other end
        r = subprocess.run(["systemd-notify", "--no-block", *args], env=env, capture_output=True, text=True, timeout=10)
        assert r.returncode == 0, r.stderr
        assert ours == s.recv(4096), args
    n.close()
