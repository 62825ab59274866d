"""The small parts every piece of the daemon's shell is handed: the host clock, the status notes
(the last error, the internal-error count, the "status changed" flag), the worker's jobs and the
Foxglove frame names.

Each is passed explicitly to the parts that use it (``service.Daemon`` builds them), so a part's
constructor says what it may touch.
"""
from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field

from hapticalign.errors import HapticAlignError

log = logging.getLogger("hapticalign.daemon")

# Foxglove frame names for the 3D view.
FRAMES = {"world": "world", "device": "device", "stylus": "stylus", "hmd": "hmd", "fingertip": "fingertip",
          "sim_truth": "device_sim_truth", "xr_ground_truth": "device_ground_truth"}


@dataclass
class Job:
    """Work for the daemon's worker thread, queued by the reader's thread or a zenoh callback."""

    kind: str                     # "speculate", "button", "command", "wake"
    payload: object = None
    source: str = ""
    done: threading.Event = field(default_factory=threading.Event)
    reply: dict | None = None
    args: dict | None = None      # a command's parsed payload


class HostClock:
    """Host CLOCK_MONOTONIC ns, and the wall-clock (Unix) time of a monotonic stamp."""

    def __init__(self, mono=time.monotonic_ns):
        self.now = mono
        self.wall_offset = time.time_ns() - time.monotonic_ns()

    def unix(self, mono_ns: int) -> int:
        return int(mono_ns) + self.wall_offset


class StatusNotes:
    """What the status says went wrong last, how many internal errors were caught, and whether the
    status changed since it was last published (``dirty``: any thread sets it, the worker clears it)."""

    def __init__(self, lock):
        self._lock = lock
        self.dirty = threading.Event()
        self.last_error: str | None = None
        self.internal_errors = 0

    def note(self, text: str) -> None:
        """Something the operator should read in the status and the log."""
        with self._lock:
            self.last_error = text
        log.info("%s", text)

    def internal_error(self, where: str, exc: BaseException) -> None:
        """A caught exception: counted, shown as ``last_error``, logged (with its trace unless ours)."""
        self.internal_errors += 1
        self.last_error = f"{where}: {type(exc).__name__}: {exc}"
        log.warning("internal error in %s: %s", where, exc, exc_info=not isinstance(exc, HapticAlignError))
