"""``hapticalign daemon`` (and its neighbours) as their own processes, as in production: the suite's
one daemon launcher."""
from __future__ import annotations

import os
import subprocess
import sys

from hapticalign.processes import stop_process

# what a test's process must not inherit from the shell or a service manager that runs the suite
_NOT_INHERITED = ("HAPTICALIGN_", "NOTIFY_SOCKET", "WATCHDOG_")


def clean_env(extra: dict | None = None) -> dict:
    """This process's environment less the daemon's own settings and systemd's notification
    variables, plus ``extra``."""
    base = {k: v for k, v in os.environ.items() if not k.startswith(_NOT_INHERITED)}
    return {**base, **(extra or {})}


class LoggedProcess:
    """A hapticalign process of a test (``self.proc``) whose output goes to ``self.log``; ``what`` names it."""

    what = "process"

    def log_text(self) -> str:
        self.log.flush()
        self.log.seek(0)
        return self.log.read()

    def signal(self, sig) -> None:
        self.proc.send_signal(sig)

    def terminate_timed(self, timeout: float = 10.0) -> tuple[int, float]:
        """SIGTERM; (exit status, seconds from the signal to the exit). AssertionError if it does not stop."""
        code, took = stop_process(self.proc, timeout)
        if code is None:
            raise AssertionError(f"{self.what} did not stop on SIGTERM:\n" + self.log_text()[-3000:])
        return code, took

    def terminate(self, timeout: float = 10.0) -> int:
        """SIGTERM; the exit status."""
        return self.terminate_timed(timeout)[0]


class DaemonProcess(LoggedProcess):
    """``hapticalign daemon`` for ``station``: its configuration ``toml`` at ``<tmp>/<station>.toml``,
    its output in ``<tmp>/<station>.log``, its recordings in ``record_dir`` (``<tmp>/records``).
    ``insecure``: pass --insecure (a daemon without keys refuses to start otherwise; harmless with
    keys, where zenoh authenticates every peer whatever it says)."""

    what = "daemon"

    def __init__(self, tmp_path, *, device: str, endpoint: str, station: str, toml: str = "", env=None,
                 record_dir=None, preexec_fn=None, extra=(), insecure: bool = True):
        self.config = tmp_path / f"{station}.toml"
        self.config.write_text(toml)
        self.records = record_dir if record_dir is not None else tmp_path / "records"
        self.log_path = tmp_path / f"{station}.log"
        self.log = open(self.log_path, "w+", errors="replace")
        self.prefix = f"hapticalign/{station}"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "hapticalign", "daemon", "--config", str(self.config), "--device", device,
             "--listen", endpoint, "--station", station, "--record-dir", str(self.records),
             *(["--insecure"] if insecure else []), *extra],
            stdout=self.log, stderr=subprocess.STDOUT, env=clean_env(env), preexec_fn=preexec_fn)
