"""A stand-in for the daemon's recorder in a process of its own, for the crash tests: it writes
stylus states at ~1 kHz with host monotonic times and prints "ready" once the first is written."""
import subprocess
import sys

# A stand-in for the daemon: writes stylus states at ~1 kHz with host monotonic times
# (CLOCK_MONOTONIC is shared by every process on the machine, so the test can compare).
WRITER = r"""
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


def start_writer(path, chunked, interval, rate=1000):
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(path), "1" if chunked else "0", str(interval), str(rate)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    line = proc.stdout.readline()
    if line.strip() != "ready":
        proc.kill()
        raise AssertionError(f"writer did not start: {line!r} {proc.stderr.read()}")
    return proc
