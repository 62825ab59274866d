"""Test support for the service tests: a stand-in for systemd's notify socket, the sandbox's
memory rule, and the daemon's stored calibration and status text as the operator sees them."""
from __future__ import annotations

import hashlib
import json
import os
import socket
import subprocess
import sys
import threading
import time

from support.wait import until


class NotifyReceiver:
    """Binds an AF_UNIX datagram socket as systemd does and collects (monotonic s, [assignments])."""

    def __init__(self, path: str):
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(path)
        self.sock.settimeout(0.2)
        self.msgs: list[tuple[float, list[str]]] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self):
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65536)
            except socket.timeout:
                continue
            except OSError:
                return
            self.msgs.append((time.monotonic(), data.decode().split("\n")))

    def lines(self) -> list[str]:
        return [line for _, lines in list(self.msgs) for line in lines]

    def times(self, assignment: str) -> list[float]:
        return [t for t, lines in list(self.msgs) if assignment in lines]

    def wait(self, pred, timeout: float) -> bool:
        return bool(until(lambda: pred(self), timeout))

    def close(self):
        self._stop.set()
        self._t.join(1)
        self.sock.close()


PR_SET_MDWE, PR_GET_MDWE, PR_MDWE_REFUSE_EXEC_GAIN = 65, 66, 1


def deny_write_execute_supported() -> bool:
    """Whether this kernel has PR_SET_MDWE (Linux >= 6.3): what MemoryDenyWriteExecute=yes enforces."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    return libc.prctl(PR_GET_MDWE, 0, 0, 0, 0) >= 0


def preexec(*, file_size_limit: int | None = None, deny_write_execute: bool = True):
    """A preexec_fn for the daemon: W^X memory as under MemoryDenyWriteExecute=yes (where the kernel
    has it) and, optionally, RLIMIT_FSIZE so that writes past the limit fail as on a full disk."""
    def pre():
        import ctypes
        import resource

        if deny_write_execute:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_MDWE, PR_MDWE_REFUSE_EXEC_GAIN, 0, 0, 0)
        if file_size_limit is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (file_size_limit, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))
    return pre


def stored_calibration(station: str) -> dict:
    body = {
        "format": "hapticalign.calibration", "version": 1, "frame_contract": 2, "station": station,
        "session_id": "20261224T120000-1", "mcap_path": None, "world_convention": "openxr", "world_id": None,
        "user": None, "unix_time_ns": time.time_ns() - 3_600_000_000_000, "method": "geometric",
        "model_sha256": None, "n_presses": 8, "position": [0.45, -0.16, -0.33], "orientation": [0.0, 0.0, 0.0, 1.0],
        "covariance": [[1e-6 if i == j else 0.0 for j in range(6)] for i in range(6)],
        "position_std_m": [0.001, 0.001, 0.001], "rotation_std_deg": [0.06, 0.06, 0.06],
        "residuals_m": [0.001] * 8, "outliers": [], "warnings": [], "fingertip_offset_P": None,
        "fingertip_offset_std_m": None, "variance_factor": None,
    }
    digest = hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()
    return {**body, "sha256": digest}


def status_text(ep: str, station: str, proc, timeout=40.0) -> str:
    end = time.monotonic() + timeout
    env = {k: v for k, v in os.environ.items() if not k.startswith("HAPTICALIGN_")}
    while True:
        r = subprocess.run([sys.executable, "-m", "hapticalign", "status", "--station", station, "--connect", ep],
                           capture_output=True, text=True, timeout=60, env=env)
        if r.returncode == 0 or time.monotonic() > end or proc.poll() is not None:
            assert r.returncode == 0, r.stderr
            return r.stdout
        time.sleep(0.5)
