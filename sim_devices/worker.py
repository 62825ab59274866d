"""One background thread per simulated device: ``start()`` / ``stop()`` / ``with``.

The simulated Touch (pty and HID) and the simulated headset each run one loop, ``_run()``, on a
daemon thread until ``_stop`` is set. Subclasses do their own setup in ``_on_start()`` (open the
pty, plug into the bus, declare publishers) before the thread starts and their teardown in
``_on_stop()`` after it has been joined. ``start()`` on a running device and ``stop()`` twice are
both harmless, as python-can's ``shutdown()`` is.
"""
from __future__ import annotations

import threading


class SimWorker:
    """Mixin: ``_run()`` on a daemon thread named ``thread_name``, stopped through ``self._stop``."""

    thread_name = "sim-device"
    join_timeout_s = 2.0

    def _init_worker(self) -> None:
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _run(self) -> None:
        raise NotImplementedError

    def _on_start(self) -> None:
        """Setup before the thread starts (runs only when not already running)."""

    def _on_stop(self) -> None:
        """Teardown after the thread has been joined (runs on every ``stop()``)."""

    def start(self):
        if self._thread is None:
            self._on_start()
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name=self.thread_name, daemon=True)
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
