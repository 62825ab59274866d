"""What both device readers share: one ``ha-reader`` thread running ``_run`` until ``stop()``.

``DeviceReader`` (the device read on this process's thread) and ``ProcessReader`` (read in a child
process, its events through a pipe) differ in what they do on it and in what ``stop()`` must end:
``_before_join()`` runs once the stop is asked for (a child process to end, so the pipe closes),
``_after_join()`` once the thread is gone (a port the thread owned)."""
from __future__ import annotations

import threading

from hapticalign.drivers.listeners import Listeners
from hapticalign.threads import named_thread


class ReaderThread(Listeners):
    thread_label = "device-reader"   # the thread's name: "<label> <url>"
    join_timeout_s = 2.0

    def __init__(self, url: str) -> None:
        super().__init__()
        self.url = url
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._connected = False

    def start(self):
        if self._thread is None:
            self._stop.clear()
            self._thread = named_thread(self._run, f"{self.thread_label} {self.url}", "ha-reader")
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._before_join()
        t, self._thread = self._thread, None
        if t is not None:
            t.join(timeout=self.join_timeout_s)
        self._after_join()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def connected(self) -> bool:
        return self._connected

    def _run(self) -> None:
        raise NotImplementedError

    def _before_join(self) -> None:
        pass

    def _after_join(self) -> None:
        pass
