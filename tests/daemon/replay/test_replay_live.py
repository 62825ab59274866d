"""Live replay: `hapticalign sim replay` plays a golden session to an unmodified daemon over a real pty
and zenoh on loopback; the daemon's result matches offline replay of the same file."""
import json
import subprocess
import sys
import uuid

import numpy as np
import pytest

from support.frames import internal_from_app, quat_matrix
from hapticalign.daemon.wire.config import load_config
from hapticalign.daemon.replay.session import load_session, replay
from hapticalign.daemon.service.daemon import Daemon
from hapticalign.zenoh_config import loopback_endpoint
from hapticalign.sim_devices.replay import RecordedStylus, xr_payload
from support.paths import TESTS

pytestmark = pytest.mark.timeout(90)
SESSIONS = TESTS / "sessions"


def test_sim_replay_drives_an_unmodified_daemon_to_the_offline_result(tmp_path):
    session = SESSIONS / "moving.mcap"
    ep, link = loopback_endpoint(), tmp_path / "touch"
    station = "r" + uuid.uuid4().hex[:8]
    proc = subprocess.Popen(
        [sys.executable, "-m", "hapticalign", "sim", "replay", str(session), "--station", station, "--listen", ep,
         "--link", str(link), "--wait-for-daemon", "20", "--settle", "1.0", "--linger", "1.0", "--compare"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    daemon = None
    try:
        ready = json.loads(proc.stdout.readline())
        assert ready["event"] == "ready" and ready["link"] == str(link)
        cfg = load_config(environ={}, flags={"station": station, "device": {"url": str(link)}, "zenoh": {"connect": [ep]},
                                             "recording": {"dir": str(tmp_path / "records")}})
        daemon = Daemon(cfg).start()
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
        if daemon is not None:
            daemon.stop()
    events = {e["event"]: e for e in map(json.loads, out.splitlines())}
    assert proc.returncode == 0, (out, err)
    cmp = events["compared"]
    assert cmp["ok"] and cmp["live_n_presses"] == cmp["offline_n_presses"] == 6
    assert cmp["difference"]["position_mm"] < 1.0 and cmp["difference"]["rotation_deg"] < 0.1
    # the daemon decided press by press as the recording did, and recorded a session that replays to itself
    status = daemon.status()
    assert [(r["index"], r["reason"]) for r in status["rejections"]] == [(3, "moving"), (6, "moving")]
    files = list((tmp_path / "records").glob("*.mcap"))
    assert len(files) == 1
    again = replay(load_session(files[0]))
    assert again.ok, again.problems()
    offline = replay(load_session(session))
    assert np.allclose(again.estimate.pose.translation, offline.estimate.pose.translation, atol=1e-3)


def test_recorded_stylus_script_follows_the_recorded_states():
    rec = load_session(SESSIONS / "clean.mcap")
    states = [m.message for m in rec.messages("/stylus/state")]
    h0 = int(states[0]["host_time_ns"])
    script = RecordedStylus(states, h0)
    assert abs(script.rate_hz - 200.0) < 1.0
    presses = [m.message for m in rec.messages("/stylus/button") if m.message["button"] == 1 and m.message["pressed"]]
    t = (presses[0]["press_time_ns"] - h0) / 1e9
    assert script.buttons(t + 0.02) & 1 and not script.buttons(t - 0.05) & 1
    s = next(x for x in states if x["device_time_ns"] == presses[0]["device_time_ns"])
    assert np.allclose(script.stylus_pose(t + 0.001).translation, s["position"], atol=2e-4)


def test_xr_payload_round_trips_through_the_daemons_parser():
    from hapticalign.daemon.wire.payloads import parse_fingertip, parse_hmd

    rec = load_session(SESSIONS / "untracked.mcap")
    hmd = next(rec.messages("/xr/hmd")).message
    payload = xr_payload("/xr/hmd", hmd, "openxr")
    got = parse_hmd(payload, convention="openxr", host_time_ns=0, max_bytes=16384)
    assert got.source_time_ns == hmd["source_time_ns"] and np.allclose(got.position, hmd["position"])
    # what goes on the wire, by the OpenXR axes written here (internal forward, left, up = -z, -x, y),
    # not through the parser that reads it back (the two would cancel a shared error)
    sent = json.loads(payload)
    f, l, u = hmd["position"]
    np.testing.assert_allclose(sent["position"], [-l, u, -f], atol=1e-12)
    _, r = internal_from_app(sent["position"], sent["orientation"], "openxr")
    np.testing.assert_allclose(r, quat_matrix(hmd["orientation"]), atol=1e-9)
    untracked = next(m.message for m in rec.messages("/xr/fingertip") if not m.message["tracked"])
    got = parse_fingertip(xr_payload("/xr/fingertip", untracked, "unity"), convention="unity", host_time_ns=0, max_bytes=16384)
    assert not got.tracked
