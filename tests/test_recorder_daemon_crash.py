"""The real daemon SIGKILLed in the middle of a calibration: its session MCAP is readable with the
mcap reader up to the last flush interval before the kill (scene and daemon as separate processes,
real pty, zenoh on loopback)."""
import json
import os
import signal
import subprocess
import sys
import threading
import time

import zenoh

from hapticalign.daemon.recording_reader import read_recording
from hapticalign.daemon.zenoh_config import build_config, loopback_endpoint

STATION = "test-rec-kill"


def _cli(*args):
    return [sys.executable, "-m", "hapticalign", *args]


def test_sigkilled_daemon_leaves_a_recording_readable_up_to_the_last_second(tmp_path):
    ep = loopback_endpoint()
    link, records = tmp_path / "touch", tmp_path / "records"
    scene = subprocess.Popen(
        _cli("sim", "scene", "--seed", "4", "--link", str(link), "--station", STATION, "--listen", ep,
             "--wait-for-daemon", "30", "--settle", "1.0"),
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    daemon = None
    try:
        assert json.loads(scene.stdout.readline())["event"] == "ready"
        accepted = threading.Event()

        def on_status(sample):
            msg = json.loads(sample.payload.to_bytes())
            if msg.get("presses", {}).get("accepted", 0) >= 2:
                accepted.set()

        with zenoh.open(build_config(connect=[ep], listen=[])) as session:
            session.declare_subscriber(f"hapticalign/{STATION}/status", on_status)
            daemon = subprocess.Popen(
                _cli("daemon", "--device", str(link), "--station", STATION, "--connect", ep,
                     "--record-dir", str(records)),
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            assert accepted.wait(45), "the daemon never accepted two presses"
            time.sleep(1.5)  # mid-session: more stylus states after the last press
            killed_at = time.monotonic_ns()
            os.kill(daemon.pid, signal.SIGKILL)
            assert daemon.wait(timeout=10) == -signal.SIGKILL
    finally:
        for proc in (daemon, scene):
            if proc is not None and proc.poll() is None:
                proc.terminate()
                proc.wait(timeout=10)

    (path,) = records.glob(f"{STATION}-*.mcap")
    rec = read_recording(path)
    assert not rec.complete and any("truncated" in w for w in rec.warnings)
    assert rec.session["station"] == STATION
    assert rec.count("/capture") >= 2, rec.topics
    states = list(rec.messages("/stylus/state"))
    last = max(m.log_time_ns for m in states)  # the daemon logs on host CLOCK_MONOTONIC
    lost_s = (killed_at - last) / 1e9
    print(f"daemon SIGKILL: last stylus state {lost_s:.3f} s before the kill")
    assert 0 <= lost_s <= 1.0, f"the last {lost_s:.3f} s before the kill are missing (limit 1 s)"
    seqs = [m.message["sequence"] for m in states]
    assert len(set(seqs)) == len(seqs), "a stylus state recorded twice"
