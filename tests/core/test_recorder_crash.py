"""Crash safety, proved on a real writer process: SIGKILL loses at most the last flush interval,
SIGTERM (handled by closing the recorder) leaves a complete file. Read back with mcap's readers."""
import os
import signal
import time

import pytest

from hapticalign.recording.reader import read_recording
from support.recorder_writer import start_writer


# Unchunked at 1 kHz would pass without the timer (the file buffer fills every few ms); at 20 Hz
# only the timer pushes data out, so that is the case that proves it.
@pytest.mark.parametrize(("chunked", "rate"), [(True, 1000), (False, 20)], ids=["chunked-1kHz", "unchunked-20Hz"])
def test_sigkill_loses_at_most_the_last_flush_interval(tmp_path, chunked, rate):
    interval = 1.0
    path = tmp_path / "killed.mcap"
    proc = start_writer(path, chunked, interval, rate)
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
    proc = start_writer(path, True, 1.0)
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
