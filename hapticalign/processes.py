"""Stopping a child process the way systemd would: SIGTERM, a grace period, then SIGKILL."""
from __future__ import annotations

import signal
import subprocess
import time


def stop_process(proc: subprocess.Popen, timeout: float) -> tuple[int | None, float]:
    """SIGTERM ``proc`` and wait up to ``timeout`` seconds, then SIGKILL it.

    Returns (exit status, seconds from the signal to the exit); the status is None when the process
    ignored SIGTERM and had to be killed. A process that already exited is only reaped.
    """
    t0 = time.monotonic()
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            return None, time.monotonic() - t0
    return proc.returncode, time.monotonic() - t0
