"""Session commands, queryables, liveliness and a clean SIGTERM, against the daemon process and a
simulated Touch on a real pty (stylus resting, no presses)."""
import json
import time
import uuid

import pytest
import zenoh
from mcap.reader import make_reader

from support.daemon_scene import Resting
from support.daemon_process import DaemonProcess
from hapticalign.zenoh_config import build_config, loopback_endpoint
from hapticalign.sim_devices.touch import SimTouch

pytestmark = pytest.mark.timeout(60)


def ask(session, key, payload=None):
    replies = list(session.get(key, payload=payload, timeout=5.0))
    assert replies, f"no reply on {key}"
    r = replies[0]
    if r.ok is not None:
        assert str(r.ok.encoding) == "application/json"
        return True, json.loads(r.ok.payload.to_bytes())
    return False, json.loads(r.err.payload.to_bytes())


def test_commands_queryables_liveliness_and_sigterm(tmp_path):
    ep, link = loopback_endpoint(), tmp_path / "touch"
    touch = SimTouch(Resting(), rate_hz=250.0, clock="monotonic", link=str(link)).start()
    station = "c" + uuid.uuid4().hex[:8]
    prefix = f"hapticalign/{station}"
    daemon = DaemonProcess(tmp_path, device=str(link), endpoint=ep, station=station)
    client = zenoh.open(build_config(connect=[ep]))
    try:
        end = time.monotonic() + 20
        while time.monotonic() < end:
            alive = list(client.liveliness().get(f"{prefix}/alive", timeout=1.0))
            if any(r.ok is not None for r in alive):
                break
            assert daemon.proc.poll() is None, daemon.log_text()
            time.sleep(0.1)
        else:
            raise AssertionError("no liveliness token:\n" + daemon.log_text())
        cmd = lambda name, payload=None: ask(client, f"{prefix}/cmd/{name}", payload)[1]

        ok, err = ask(client, f"{prefix}/base_pose")
        assert not ok and "not calibrated" in err["error"]
        r = cmd("finish")
        assert r["ok"] is False and "nothing to finish" in r["error"] and r["state"] == "idle"
        # wildcard queries get answers only on the daemon's own keys and fire no command
        for sel in (f"{prefix}/cmd/*", "**"):
            replies = list(client.get(sel, timeout=3.0))
            assert all(str(r.ok.key_expr).startswith(prefix + "/") for r in replies if r.ok is not None)
            assert not any(r.ok is not None and "/cmd/" in str(r.ok.key_expr) for r in replies)
        assert ask(client, f"{prefix}/status")[1]["state"] == "idle"
        r = cmd("start")
        assert r["ok"] and r["state"] == "collecting" and r["session_id"]
        first = r["session_id"]
        r = cmd("start")
        assert not r["ok"] and "already collecting" in r["error"]
        r = cmd("bogus")
        assert not r["ok"] and "unknown command" in r["error"]
        r = cmd("cancel", b"{not json")
        assert not r["ok"] and "bad command payload" in r["error"]
        r = cmd("finish", json.dumps({"reason": "x"}).encode())
        assert not r["ok"] and "at least 6" in r["error"]
        ok, st = ask(client, f"{prefix}/status")
        assert ok and st["state"] == "collecting" and st["session_id"] == first
        assert "6 more presses" in st["guidance"]["next"]
        assert st["malformed"]["by_reason"]["not_json"] == 1
        assert st["recording"]["path"]
        # the device connects on its own time (its reader is a process that starts with the daemon)
        deadline = time.monotonic() + 15.0
        while not st["device"]["connected"] and time.monotonic() < deadline:
            time.sleep(0.1)
            st = ask(client, f"{prefix}/status")[1]
        assert st["device"]["connected"], st["device"]
        r = cmd("cancel")
        assert r["ok"] and r["state"] == "cancelled"
        r = cmd("start", json.dumps({"reason": "second try"}).encode())
        assert r["ok"] and r["session_id"] != first
        time.sleep(0.5)
        # SIGTERM mid-session: stops quickly, leaves a complete file, the token goes away
        t0 = time.monotonic()
        assert daemon.terminate(timeout=5.0) == 0, daemon.log_text()
        assert time.monotonic() - t0 < 3.0
        assert not [r for r in client.liveliness().get(f"{prefix}/alive", timeout=1.0) if r.ok is not None]
    finally:
        if daemon.proc.poll() is None:
            daemon.proc.kill()
        client.close()
        touch.stop()
    files = sorted((tmp_path / "records").glob("*.mcap"))
    assert len(files) == 2, files
    for f in files:
        with open(f, "rb") as fh:
            reader = make_reader(fh)
            assert reader.get_summary() is not None, f"{f.name} has no summary"
            topics = {ch.topic for _, ch, _ in reader.iter_messages()}
        assert {"/stylus/state", "/command", "/status"} <= topics, topics


def test_bad_configuration_exits_2_naming_the_key(tmp_path):
    import subprocess
    import sys

    cfg = tmp_path / "bad.toml"
    cfg.write_text("[capture]\nwindow_ms = -1\n")
    p = subprocess.run([sys.executable, "-m", "hapticalign", "daemon", "--config", str(cfg), "--device", "/dev/null"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "capture.window_ms" in p.stderr
    p = subprocess.run([sys.executable, "-m", "hapticalign", "daemon", "--print-config", "--station", "s9"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and 'station = "s9"' in p.stdout


class Gestures(Resting):
    """Button 1 tapped at 3.0 s (starts a session), button 2 held 2 s from 4.0 s (cancels it).
    (Late enough for a reader in its reconnect backoff, at most 2 s, to have attached.)"""

    def buttons(self, t):
        return (1 if 3.0 <= t < 3.15 else 0) | (2 if 4.0 <= t < 6.0 else 0)


def test_button_gestures_start_and_cancel(tmp_path):
    ep, link = loopback_endpoint(), tmp_path / "touch"
    station = "g" + uuid.uuid4().hex[:8]
    prefix = f"hapticalign/{station}"
    daemon = DaemonProcess(tmp_path, device=str(link), endpoint=ep, station=station,
                           toml="[capture]\nmax_wait_ms = 100\n")
    client = zenoh.open(build_config(connect=[ep]))
    touch = None
    try:
        end = time.monotonic() + 20
        while time.monotonic() < end:       # the daemon up and waiting for its device
            assert daemon.proc.poll() is None, daemon.log_text()
            if any(r.ok is not None for r in client.liveliness().get(f"{prefix}/alive", timeout=1.0)):
                break
            time.sleep(0.1)
        touch = SimTouch(Gestures(), rate_hz=250.0, clock="monotonic", link=str(link)).start()
        states = []
        end = time.monotonic() + 15
        while time.monotonic() < end:
            ok, st = ask(client, f"{prefix}/status")
            states.append(st["state"])
            if st["state"] == "cancelled":
                break
            time.sleep(0.1)
        assert "collecting" in states and states[-1] == "cancelled", states
        # the one press had no headset behind it: rejected as stale, with its reason
        assert [r["reason"] for r in st["rejections"]] == ["stale"]
        assert st["finish_reason"] == "cancelled"
    finally:
        if touch is not None:
            touch.stop()
        client.close()
        assert daemon.terminate() == 0, daemon.log_text()
