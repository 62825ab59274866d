"""Give the C heap back after a flood: ``malloc_trim(0)`` once the burst has been dealt with.

Measured (issue 15): parsing 5 floods of 10,000 malformed payloads in one process leaves
Python's own memory flat (tracemalloc: what grew was samples a buffer kept, now bounded by
``streams.MAX_RATE_HZ``), yet the daemon's RSS rose after each flood: freed blocks stay in glibc's
arenas (zenoh's receive buffers for 1-10 MB payloads, the copies, the parse), a high-water mark
rather than a leak. glibc returns such memory to the system only at the top of the main heap on
its own; ``malloc_trim`` releases free pages anywhere in every arena. It costs a few ms, so the
worker calls ``maybe_trim`` and it trims only when ``TRIM_AFTER_BYTES`` of payloads came in since
the last trim, the inbox is empty, and ``MIN_GAP_S`` have passed.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import logging
import time

log = logging.getLogger("hapticalign.daemon")

TRIM_AFTER_BYTES = 8 * 1024 * 1024
MIN_GAP_S = 5.0


class HeapTrimmer:
    """Counts payload bytes taken in (``note``) and trims the heap when a burst is over (``maybe_trim``)."""

    def __init__(self):
        self._bytes = 0
        self._last = 0.0
        self.trims = 0
        try:
            self._trim = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").malloc_trim
        except (OSError, AttributeError):   # not glibc (musl, macOS): nothing to do
            self._trim = None

    def note(self, nbytes: int) -> None:
        self._bytes += nbytes     # approximate under threads: it only decides when to trim

    def maybe_trim(self, idle: bool) -> bool:
        if self._trim is None or not idle or self._bytes < TRIM_AFTER_BYTES:
            return False
        now = time.monotonic()
        if now - self._last < MIN_GAP_S:
            return False
        self._last, self._bytes = now, 0
        self._trim(0)
        self.trims += 1
        return True
