"""Issue 28: `hapticalign status --watch` waits for a daemon not up yet (saying so), says within 2 s
when the daemon it watches is gone (SIGKILL), and `status` shows stream rates from the samples'
stamps: a burst of 60 Hz samples delivered at once reads 60 Hz, not thousands, and a stream with no
samples says so instead of "last None ms ago". Real daemon process, real zenoh on loopback."""
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time

import pytest
import zenoh

from hapticalign.zenoh_config import build_config, loopback_endpoint
from support.daemon_process import DaemonProcess

pytestmark = pytest.mark.timeout(120)
STATION = "w28"


class Lines:
    """A process's stdout and stderr, line by line, with the time each line came (monotonic s)."""

    def __init__(self, proc):
        self.got: list[tuple[float, str, str]] = []
        for name, stream in (("out", proc.stdout), ("err", proc.stderr)):
            threading.Thread(target=self._read, args=(name, stream), daemon=True).start()

    def _read(self, name, stream):
        for line in stream:
            self.got.append((time.monotonic(), name, line.rstrip("\n")))

    def wait(self, pattern: str, timeout: float, after: float = 0.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for t, name, line in list(self.got):
                if t >= after and re.search(pattern, line):
                    return t, name, line
            time.sleep(0.05)
        raise AssertionError(f"no line matching {pattern!r} in {timeout} s:\n" + "\n".join(l for _, _, l in self.got))


def _env():
    return {k: v for k, v in os.environ.items() if not k.startswith("HAPTICALIGN_")}


def test_watch_waits_for_the_daemon_and_says_when_it_is_gone(tmp_path):
    ep = loopback_endpoint()
    watch = subprocess.Popen([sys.executable, "-m", "hapticalign", "status", "--watch", "--station", STATION,
                              "--connect", ep], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env())
    lines = Lines(watch)
    d = None
    try:
        _, where, line = lines.wait(r"waiting for the daemon", 30)
        assert where == "err" and f"nothing listens on {ep}" in line and ".rs:" not in line, line
        assert watch.poll() is None                      # it waits, it does not exit 1
        d = DaemonProcess(tmp_path, device=str(tmp_path / "no-touch"), endpoint=ep, station=STATION,
                   toml='[xr]\nclock = "host"\n', extra=("--no-record",))
        lines.wait(rf"^station {STATION}: idle", 40)

        # HMD samples stamped 1/60 s apart, put in bursts: the last 2 s at once, then every 0.5 s
        # what was stamped since, for as long as `status` takes to start (seconds on a busy box).
        # Arrivals are bursts, stamps are 60 Hz: a rate counted from arrivals would be far off.
        with zenoh.open(build_config(connect=[ep], listen=[], mode="client")) as z:
            done = threading.Event()

            def bursts():
                t = time.monotonic_ns() - 2 * 10**9
                while not done.is_set():
                    now = time.monotonic_ns()
                    while t <= now:
                        z.put(f"hapticalign/{STATION}/xr/hmd", json.dumps({"t_ns": t, "position": [0.0, 1.6, 0.0],
                                                                           "orientation": [0.0, 0.0, 0.0, 1.0]}))
                        t += int(1e9 / 60)
                    done.wait(0.5)

            putter = threading.Thread(target=bursts, daemon=True)
            putter.start()
            time.sleep(0.5)
            try:
                r = subprocess.run([sys.executable, "-m", "hapticalign", "status", "--station", STATION, "--connect", ep],
                                   capture_output=True, text=True, timeout=60, env=_env())
            finally:
                done.set()
                putter.join(5)
        streams = next(ln for ln in r.stdout.splitlines() if ln.strip().startswith("streams:"))
        m = re.search(r"hmd (\d+\.\d) Hz, last \d+\.\d ms ago", streams)
        assert m and 55.0 <= float(m.group(1)) <= 65.0, streams
        assert "fingertip: no samples yet" in streams and "None" not in r.stdout, r.stdout

        killed = time.monotonic()
        d.proc.send_signal(signal.SIGKILL)
        d.proc.wait(10)
        t, _, line = lines.wait(rf"daemon of station {STATION} is GONE", 10, after=killed)
        assert t - killed < 2.0, (t - killed, line)
        assert watch.poll() is None
        lines.wait(r"waiting for the daemon", 15, after=t)   # and waits for it to come back
    finally:
        watch.send_signal(signal.SIGINT)
        try:
            watch.wait(10)
        except subprocess.TimeoutExpired:
            watch.kill()
        if d is not None and d.proc.poll() is None:
            d.terminate()
