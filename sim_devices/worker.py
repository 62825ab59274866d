"""One background thread per simulated device: ``start()`` / ``stop()`` / ``with``.

The simulated Touch (pty and HID) and the simulated headset each run one loop, ``_run()``, on a
daemon thread until ``_stop`` is set. Subclasses do their own setup in ``_on_start()`` (open the
pty, plug into the bus, declare publishers) before the thread starts and their teardown in
``_on_stop()`` after it has been joined. ``start()`` on a running device and ``stop()`` twice are
both harmless, as python-can's ``shutdown()`` is.
"""
from __future__ import annotations

import logging
import sys
import threading
import time

from hapticalign.threads import raise_priority

log = logging.getLogger(__name__)

# The nice value a simulated device's thread asks for: it stands in for hardware, which keeps its
# own time whatever the host does, so it runs ahead of the host's other work (the daemon's reader
# asks for -10) where the system allows it (root, CAP_SYS_NICE); elsewhere it runs as started.
DEVICE_NICE = -15

# A process that hosts a simulated device hands the GIL on at least this often (s; Python's
# default is 5 ms): a 1 kHz device sharing a process with a reader or a test would otherwise wait
# up to 5 periods for its turn after each sleep, and skip those ticks.
SWITCH_INTERVAL_S = 0.0005

# Below this a device's wait is a plain sleep (a few µs of CPU), above it a wait on the stop event:
# Event.wait costs ~10× more per wake, and a 1 kHz device wakes 1000 times a second.
SLEEP_MAX_S = 0.02


def sleep_until_due(stop: threading.Event, due_ns: int) -> None:
    """Sleep until host monotonic ``due_ns`` (or sooner, when ``stop`` is set and the wait is long)."""
    delay = (due_ns - time.monotonic_ns()) / 1e9
    if delay <= 0:
        return
    if delay <= SLEEP_MAX_S:
        time.sleep(delay)
    else:
        stop.wait(delay)


class SimWorker:
    """Mixin: ``_run()`` on a daemon thread named ``thread_name``, stopped through ``self._stop``."""

    thread_name = "sim-device"
    join_timeout_s = 2.0
    # None: run as started; else asked for at the start of the thread (see DEVICE_NICE)
    nice: int | None = DEVICE_NICE
    priority: str | None = None   # what was done, in words

    def _take_priority(self) -> None:
        """Called first thing on the device's thread."""
        if self.nice is None:
            return
        self.priority = raise_priority(self.nice)
        log.info("%s: thread at %s (a stand-in for hardware runs ahead of the host's work where allowed)",
                 self.thread_name, self.priority)

    def _init_worker(self) -> None:
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _run(self) -> None:
        raise NotImplementedError

    def _run_with_priority(self) -> None:
        self._take_priority()
        self._run()

    def _on_start(self) -> None:
        """Setup before the thread starts (runs only when not already running)."""

    def _on_stop(self) -> None:
        """Teardown after the thread has been joined (runs on every ``stop()``)."""

    def start(self):
        if self._thread is None:
            if sys.getswitchinterval() > SWITCH_INTERVAL_S:
                sys.setswitchinterval(SWITCH_INTERVAL_S)
            self._on_start()
            self._stop.clear()
            self._thread = threading.Thread(target=self._run_with_priority, name=self.thread_name, daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=self.join_timeout_s)
            self._thread = None
        self._on_stop()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
