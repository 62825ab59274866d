"""The real daemon stopped in the middle of a calibration, on one running scene (separate processes,
real pty, zenoh on loopback): after SIGTERM its session MCAP is complete (summary and index);
after SIGKILL it is readable with the mcap reader up to the last flush interval before the kill."""
import json
import os
import signal
import subprocess
import sys
import threading
import time

import zenoh

from hapticalign.recording.reader import read_recording
from hapticalign.zenoh_config import build_config, loopback_endpoint

STATION = "test-rec-kill"


def _cli(*args):
    return [sys.executable, "-m", "hapticalign", *args]


class _Accepted:
    """Follows the daemon's status: how many presses the current session has accepted."""

    def __init__(self, session):
        self.count = 0
        self.changed = threading.Condition()
        session.declare_subscriber(f"hapticalign/{STATION}/status", self._on)

    def _on(self, sample):
        n = json.loads(sample.payload.to_bytes()).get("presses", {}).get("accepted", 0)
        with self.changed:
            self.count = n
            self.changed.notify_all()

    def wait_for(self, n, timeout):
        with self.changed:
            return self.changed.wait_for(lambda: self.count >= n, timeout)

    def reset(self):
        with self.changed:
            self.count = 0


def _daemon(link, ep, records):
    return subprocess.Popen(_cli("daemon", "--device", str(link), "--station", STATION, "--connect", ep,
                                 "--record-dir", str(records), "--insecure"),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def test_sigterm_then_sigkill_mid_session(tmp_path):
    ep = loopback_endpoint()
    link = tmp_path / "touch"
    scene = subprocess.Popen(
        _cli("sim", "scene", "--seed", "4", "--noise", "low", "--presses", "9", "--link", str(link), "--station", STATION,
             "--listen", ep, "--wait-for-daemon", "30", "--settle", "1.0"),
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    procs = []
    try:
        assert json.loads(scene.stdout.readline())["event"] == "ready"
        with zenoh.open(build_config(connect=[ep], listen=[])) as session:
            accepted = _Accepted(session)
            # 1. SIGTERM after two accepted presses: the daemon finishes the file on the way out
            first = _daemon(link, ep, tmp_path / "term")
            procs.append(first)
            assert accepted.wait_for(2, 45), "the first daemon never accepted two presses"
            first.send_signal(signal.SIGTERM)
            assert first.wait(timeout=15) == 0
            # 2. a second daemon on the same scene, SIGKILLed mid-session
            accepted.reset()
            second = _daemon(link, ep, tmp_path / "kill")
            procs.append(second)
            assert accepted.wait_for(2, 45), "the second daemon never accepted two presses"
            time.sleep(1.0)  # more stylus states after the last press
            killed_at = time.monotonic_ns()
            os.kill(second.pid, signal.SIGKILL)
            assert second.wait(timeout=10) == -signal.SIGKILL
    finally:
        for proc in (*procs, scene):
            if proc.poll() is None:
                proc.terminate()
                proc.wait(timeout=10)

    (term_path,) = (tmp_path / "term").glob(f"{STATION}-*.mcap")
    done = read_recording(term_path, allow_truncated=False)
    assert done.complete and done.warnings == [] and done.count("/capture") >= 2

    (kill_path,) = (tmp_path / "kill").glob(f"{STATION}-*.mcap")
    rec = read_recording(kill_path)
    assert not rec.complete and any("truncated" in w for w in rec.warnings)
    assert rec.session["station"] == STATION
    assert rec.count("/capture") >= 2, rec.topics
    states = list(rec.messages("/stylus/state"))
    last = max(m.log_time_ns for m in states)  # the daemon logs on host CLOCK_MONOTONIC
    lost_s = (killed_at - last) / 1e9
    assert 0 <= lost_s <= 1.0, f"the last {lost_s:.3f} s before the kill are missing (limit 1 s)"
    seqs = [m.message["sequence"] for m in states]
    assert len(set(seqs)) == len(seqs), "a stylus state recorded twice"
