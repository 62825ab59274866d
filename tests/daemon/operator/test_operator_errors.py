"""Issue 28: `hapticalign status` / `cmd` tell apart why they cannot reach a daemon, naming the file
tried and what to pass instead, with no Rust source paths: no daemon there, no credentials given,
credentials refused, no daemon of that station, a daemon that answers but not in time.
Real daemons and peers on loopback zenoh, the real CLI."""
import grp
import json
import os
import subprocess
import sys
import time

import pytest
import zenoh

from hapticalign.daemon.operator.keys import generate
from hapticalign.zenoh_config import build_config, free_tcp_port, loopback_endpoint
from support.daemon_process import DaemonProcess

pytestmark = pytest.mark.timeout(150)


def _cli(*args, timeout=60):
    env = {k: v for k, v in os.environ.items() if not k.startswith("HAPTICALIGN_")}
    return subprocess.run([sys.executable, "-m", "hapticalign", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=env)


def _user_lines(r):
    assert ".rs:" not in r.stderr and "Traceback" not in r.stderr, r.stderr
    return r.stderr


def _until_ok(*args, timeout=40):
    end = time.monotonic() + timeout
    while True:
        r = _cli(*args)
        if r.returncode == 0 or time.monotonic() > end:
            return r
        time.sleep(0.5)


def test_keyed_daemon_no_credentials_refused_credentials_and_wrong_station(tmp_path):
    port = free_tcp_port()
    group = grp.getgrgid(os.getgid()).gr_name
    keys, other = tmp_path / "keys" / "lab1", tmp_path / "other" / "lab1"
    generate(keys, "lab1", port=port, group=group)
    generate(other, "lab1", port=port, group=group)        # same station and port, another password
    ep = f"tcp/127.0.0.1:{port}"
    d = DaemonProcess(tmp_path, device=str(tmp_path / "no-touch-here"), endpoint=ep, station="lab1", insecure=False,
               extra=("--zenoh-config", str(keys / "zenoh.json5"), "--no-record"))
    try:
        r = _until_ok("status", "--station", "lab1", "--zenoh-config", keys / "client.json5")
        assert r.returncode == 0, r.stderr + d.log_text()[-2000:]

        for argv in (["status"], ["cmd", "start"]):
            r = _cli(*argv, "--station", "lab1", "--connect", ep)
            err = _user_lines(r)
            assert r.returncode == 1 and "refused a session without credentials" in err, err
            assert "Tried /etc/hapticalign/keys/lab1/client.json5" in err and "--zenoh-config FILE" in err, err

        r = _cli("cmd", "start", "--station", "lab1", "--zenoh-config", other / "client.json5")
        err = _user_lines(r)
        assert r.returncode == 1 and f"refused the credentials in {other / 'client.json5'}" in err, err

        r = _cli("status", "--station", "lab2", "--zenoh-config", keys / "client.json5")
        err = _user_lines(r)
        assert r.returncode == 1 and "no daemon of station lab2 is on it" in err, err
    finally:
        d.terminate()


def test_no_daemon_and_an_unauthenticated_daemon_of_another_station(tmp_path):
    closed = f"tcp/127.0.0.1:{free_tcp_port()}"
    t0 = time.monotonic()
    r = _cli("status", "--station", "lab1", "--connect", closed)
    err = _user_lines(r)
    assert r.returncode == 1 and f"nothing listens on {closed}" in err and "No daemon is running there" in err, err
    assert time.monotonic() - t0 < 20

    ep = loopback_endpoint()
    d = DaemonProcess(tmp_path, device=str(tmp_path / "no-touch-here"), endpoint=ep, station="dev", extra=("--no-record",))
    try:
        assert _until_ok("status", "--station", "dev", "--connect", ep).returncode == 0, d.log_text()[-2000:]
        r = _cli("cmd", "reset", "--station", "lab1", "--connect", ep)
        err = _user_lines(r)
        assert r.returncode == 1 and "no daemon of station lab1" in err and "pass --station dev" in err, err
    finally:
        d.terminate()


def test_a_daemon_that_answers_too_late(tmp_path):
    """A stand-in daemon from the outside: its liveliness token is there, its status answer comes 3 s late."""
    for _ in range(10):
        ep = loopback_endpoint()
        try:
            peer = zenoh.open(build_config(listen=[ep]))
            break
        except Exception:
            time.sleep(0.1)

    def slow(query):
        time.sleep(3.0)
        query.reply(query.key_expr, json.dumps({"state": "idle"}))

    q = peer.declare_queryable("hapticalign/slow/status", slow)
    token = peer.liveliness().declare_token("hapticalign/slow/alive")
    try:
        r = _cli("status", "--station", "slow", "--connect", ep, "--timeout", "1")
        err = _user_lines(r)
        assert r.returncode == 1, err
        assert "the daemon is up but did not answer hapticalign/slow/status within 1 s" in err and "--timeout" in err, err
    finally:
        token.undeclare()
        q.undeclare()
        peer.close()
