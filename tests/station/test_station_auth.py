"""Authenticated by default: the station's keys (hapticalign keys) on real loopback zenoh.

The daemon runs as its own process with the generated zenoh.json5 (user-password + access control,
zenoh's own). An XR client with client.json5 feeds, commands and reads; a local peer without the
password can neither command nor inject, and even a holder of the XR password cannot forge the
daemon's base_pose or stylus for another subscriber. A daemon without keys says loudly that it is
unauthenticated."""
import json
import os
import stat
import subprocess
import sys
import time

import pytest
import zenoh

from hapticalign.daemon.operator.keys import generate
from hapticalign.zenoh_config import build_config, free_tcp_port, loopback_endpoint
from support.drivers import wait_for
from support.station_client import StationClient
from support.daemon_process import DaemonProcess

pytestmark = pytest.mark.timeout(120)
GROUP = os.getgid()


def _group_name():
    import grp

    return grp.getgrgid(GROUP).gr_name


@pytest.fixture
def station(tmp_path):
    port = free_tcp_port()
    keys = tmp_path / "keys" / "lab1"
    generate(keys, "lab1", port=port, group=_group_name())
    d = DaemonProcess(tmp_path, device=str(tmp_path / "no-touch-here"), endpoint=f"tcp/127.0.0.1:{port}", station="lab1",
               extra=("--zenoh-config", str(keys / "zenoh.json5"), "--no-record"))
    yield d, keys, port
    d.terminate()


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "hapticalign", *args], capture_output=True, text=True, timeout=60)


def _open_when_up(path, proc, timeout=30.0):
    """A session with the client config once the daemon's process listens (it takes seconds to start)."""
    end = time.monotonic() + timeout
    while True:
        try:
            return zenoh.open(build_config(path))
        except Exception:
            if time.monotonic() > end or proc.poll() is not None:
                raise
            time.sleep(0.2)


def test_keys_files_are_readable_only_by_the_service_and_the_xr_group(tmp_path):
    keys = tmp_path / "k"
    paths = generate(keys, "lab1", port=7447, group=_group_name())
    assert stat.S_IMODE(keys.stat().st_mode) == 0o750 and keys.stat().st_gid == GROUP
    for name in ("zenoh.json5", "zenoh-users"):
        assert stat.S_IMODE(paths[name].stat().st_mode) == 0o600, name
    client = paths["client.json5"].stat()
    assert stat.S_IMODE(client.st_mode) == 0o640 and client.st_gid == GROUP
    # zenoh itself parses both configs; the dictionary has the XR user's password, which only the client file repeats
    users = dict(line.split(":", 1) for line in paths["zenoh-users"].read_text().split())
    assert set(users) == {"xr"} and len(users["xr"]) >= 40
    assert users["xr"] in paths["client.json5"].read_text()
    conf = build_config(paths["zenoh.json5"])
    assert json.loads(conf.get_json("transport/auth/usrpwd/dictionary_file")) == str(paths["zenoh-users"].resolve())
    assert json.loads(conf.get_json("access_control"))["default_permission"] == "deny"
    zenoh.Config.from_file(str(paths["client.json5"]))
    # a re-install keeps them: the XR apps keep working
    before = paths["client.json5"].read_text()
    generate(keys, "lab1", port=7447, group=_group_name())
    assert paths["client.json5"].read_text() == before


def test_unauthenticated_peer_can_neither_command_nor_inject(station, tmp_path):
    d, keys, port = station
    ep = f"tcp/127.0.0.1:{port}"
    client_file = str(keys / "client.json5")
    # the authorised XR client: reads status, subscribes to the daemon's outputs
    xr = _open_when_up(client_file, d.proc)
    got = {"base_pose": [], "stylus": [], "status": []}
    subs = [xr.declare_subscriber(f"hapticalign/lab1/{k}", lambda s, k=k: got[k].append(s.payload.to_bytes())) for k in got]
    try:
        assert wait_for(lambda: got["status"], 20), "the authorised client never received status"
        st = json.loads(got["status"][-1])
        assert st["zenoh"] == {"authenticated": True, "access_control": True, "how": "usrpwd"}

        # 1. no password: a client cannot open a session at all; a peer opens one alone and reaches nobody
        r = _cli("cmd", "start", "--station", "lab1", "--connect", ep, "--zenoh-config", str(tmp_path / "none.json5"))
        assert r.returncode != 0
        (tmp_path / "plain.json5").write_text(json.dumps({"mode": "client", "connect": {"endpoints": [ep]}}))
        r = _cli("cmd", "start", "--station", "lab1", "--zenoh-config", str(tmp_path / "plain.json5"), "--timeout", "2")
        assert r.returncode == 1, r.stdout + r.stderr
        with pytest.raises(Exception):
            zenoh.open(build_config(connect=[ep], mode="client"))
        wrong = json.loads((keys / "client.json5").read_text().split("\n", 2)[2])
        wrong["transport"]["auth"]["usrpwd"]["password"] = "not-the-password"
        (tmp_path / "wrong.json5").write_text(json.dumps(wrong))
        with pytest.raises(Exception):
            zenoh.open(build_config(tmp_path / "wrong.json5"))
        intruder = zenoh.open(build_config(connect=[ep], listen=[loopback_endpoint()]))   # peer mode, no password
        try:
            for _ in range(20):
                intruder.put("hapticalign/lab1/base_pose", b'{"forged": 1}')
                intruder.put("hapticalign/lab1/stylus", b'{"forged": 1}')
                intruder.put("hapticalign/lab1/xr/hmd", b'{"forged": 1}')
                time.sleep(0.02)
            assert not list(intruder.get("hapticalign/lab1/cmd/start", timeout=1.0))
        finally:
            intruder.close()

        # 2. even the XR password does not let a second client forge the daemon's outputs
        forger = zenoh.open(build_config(client_file))
        try:
            time.sleep(0.5)
            for _ in range(20):
                forger.put("hapticalign/lab1/base_pose", b'{"forged": 2}')
                forger.put("hapticalign/lab1/stylus", b'{"forged": 2}')
                time.sleep(0.02)
        finally:
            forger.close()
        time.sleep(0.5)
        assert got["base_pose"] == [] and got["stylus"] == []

        st = json.loads(got["status"][-1])
        assert st["state"] == "idle" and st["session_id"] is None          # no command got through
        assert st["streams"]["hmd"]["received"] == 0 and st["malformed"]["total"] == 0   # nothing injected

        # 3. the authorised operator commands; the XR client's stream arrives
        r = _cli("cmd", "start", "--station", "lab1", "--zenoh-config", client_file, "--json")
        assert r.returncode == 0, r.stdout + r.stderr
        reply = json.loads(r.stdout)
        assert reply["ok"] and reply["state"] == "collecting"
        xr.put("hapticalign/lab1/xr/hmd", b"not json")     # refused by the schema, so counted: it arrived
        assert wait_for(lambda: json.loads(got["status"][-1])["malformed"]["total"] >= 1, 15)
        r = _cli("status", "--station", "lab1", "--zenoh-config", client_file, "--json")
        assert r.returncode == 0 and json.loads(r.stdout)["state"] == "collecting", r.stderr
        # what an XR app also needs through the access control: the daemon's liveliness, the base_pose queryable
        assert [str(r.ok.key_expr) for r in xr.liveliness().get("hapticalign/lab1/alive", timeout=2.0) if r.ok] \
            == ["hapticalign/lab1/alive"]
        replies = list(xr.get("hapticalign/lab1/base_pose", timeout=2.0))
        assert replies and b"not calibrated" in (replies[0].err or replies[0].ok).payload.to_bytes()
        r = _cli("cmd", "cancel", "--station", "lab1", "--zenoh-config", client_file)
        assert r.returncode == 0 and "cancelled" in r.stdout, r.stdout + r.stderr
    finally:
        for s in subs:
            s.undeclare()
        xr.close()


def test_a_daemon_without_keys_says_it_is_unauthenticated(tmp_path):
    ep = loopback_endpoint()
    d = DaemonProcess(tmp_path, device=str(tmp_path / "no-touch-here"), endpoint=ep, station="dev", extra=("--no-record",))
    c = None
    try:
        c = StationClient(ep, d.prefix)
        st = c.wait_status(lambda s: True, 20, proc=d.proc)
        assert st["zenoh"]["authenticated"] is False and st["zenoh"]["how"] == "none"
        assert wait_for(lambda: "WITHOUT authentication" in d.log_text(), 15)
        from hapticalign.daemon.service.supervisor import status_line

        assert "ZENOH UNAUTHENTICATED" in status_line(st)
        r = _cli("status", "--station", "dev", "--connect", ep, "--zenoh-config", "/nonexistent/client.json5")
        assert r.returncode == 2 and "not found" in r.stderr   # a named credentials file that is not there is an error
    finally:
        if c is not None:
            c.close()
        d.terminate()
