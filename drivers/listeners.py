"""The listeners a device reader hands its events to (python-can's Notifier and Listeners, in small)."""
from __future__ import annotations

import logging
import threading
from typing import Callable

log = logging.getLogger("hapticalign.drivers")


class Listeners:
    """``add_listener(fn)`` / ``remove_listener(fn)``; ``_emit(event)`` calls each on the caller's
    thread. A listener's exception is counted (``listener_errors``) and logged, never raised: one
    listener's bug must not stop the stylus stream."""

    def __init__(self) -> None:
        self._listeners: list = []
        self._listeners_lock = threading.Lock()
        self._listener_errors = 0

    def add_listener(self, fn: Callable) -> None:
        with self._listeners_lock:
            self._listeners = self._listeners + [fn]

    def remove_listener(self, fn: Callable) -> None:
        with self._listeners_lock:
            self._listeners = [f for f in self._listeners if f is not fn]

    def _emit(self, event) -> None:
        for fn in self._listeners:  # replaced, never mutated: safe to iterate while others add
            try:
                fn(event)
            except Exception:
                self._listener_errors += 1
                log.exception("listener %r failed on %s", fn, type(event).__name__)
