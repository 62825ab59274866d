"""Crash safety, proved on a real writer process: SIGKILL loses at most the last flush interval,
SIGTERM (handled by closing the recorder) leaves a complete file. Read back with mcap's readers."""
import os
import signal
import subprocess
import sys
import time

import pytest

from hapticalign.recording.reader import read_recording

# A stand-in for the daemon: writes stylus states at ~1 kHz with host monotonic times
# (CLOCK_MONOTONIC is shared by every process on the machine, so the test can compare).
CHILD = r"""
import signal, sys, time
from hapticalign.recording.writer import SessionRecorder
path, chunked, interval, rate = sys.argv[1], sys.argv[2] == "1", float(sys.argv[3]), float(sys.argv[4])
rec = SessionRecorder(path, {"station": "crash-test"}, flush_interval_s=interval, chunked=chunked)
def on_term(signum, frame):
    rec.close()
    sys.exit(0)
signal.signal(signal.SIGTERM, on_term)
i = 0
next_t = time.monotonic()
while True:
    rec.write("/stylus", {"seq": i, "position": [0.01, 0.02, 0.03], "orientation": [0, 0, 0, 1]},
              time.monotonic_ns(), schema="hapticalign.StylusState")
    if i % 10 == 0:
        rec.write("/status", {"seq": i // 10}, time.monotonic_ns(), schema="hapticalign.Status")
    if i == 0:
        print("ready", flush=True)
    i += 1
    next_t += 1.0 / rate
    delay = next_t - time.monotonic()
    if delay > 0:
        time.sleep(delay)
"""


def _start(path, chunked, interval, rate=1000):
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path), "1" if chunked else "0", str(interval), str(rate)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    line = proc.stdout.readline()
    if line.strip() != "ready":
        proc.kill()
        raise AssertionError(f"writer did not start: {line!r} {proc.stderr.read()}")
    return proc


# Unchunked at 1 kHz would pass without the timer (the file buffer fills every few ms); at 20 Hz
# only the timer pushes data out, so that is the case that proves it.
@pytest.mark.parametrize(("chunked", "rate"), [(True, 1000), (False, 20)], ids=["chunked-1kHz", "unchunked-20Hz"])
def test_sigkill_loses_at_most_the_last_flush_interval(tmp_path, chunked, rate):
    interval = 1.0
    path = tmp_path / "killed.mcap"
    proc = _start(path, chunked, interval, rate)
    try:
        time.sleep(2.6)
        killed_at = time.monotonic_ns()
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=10) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
    rec = read_recording(path)
    assert not rec.complete
    assert any("truncated" in w for w in rec.warnings)
    assert rec.session["station"] == "crash-test"
    seqs = [m.message["seq"] for m in rec.messages("/stylus")]
    # everything up to the loss window is there, in order, without gaps
    assert seqs == list(range(len(seqs)))
    assert len(seqs) > rate * 1.5
    last = max(m.log_time_ns for m in rec.messages("/stylus"))
    lost_s = (killed_at - last) / 1e9
    assert 0 <= lost_s <= interval, f"lost the last {lost_s:.3f} s (limit {interval} s)"
    assert rec.count("/status") >= len(seqs) // 10


def test_sigterm_closes_the_file_cleanly_with_summary(tmp_path):
    path = tmp_path / "term.mcap"
    proc = _start(path, True, 1.0)
    try:
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0, proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
    rec = read_recording(path, allow_truncated=False)
    assert rec.complete and rec.warnings == []
    seqs = [m.message["seq"] for m in rec.messages("/stylus")]
    assert seqs == list(range(len(seqs))) and len(seqs) > 500
