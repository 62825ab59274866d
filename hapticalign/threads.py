"""Threads whose name the operating system sees too (``top -H``, ``ps -L``, /proc/PID/task/TID/comm).

Python names its threads for itself only; every thread of the daemon would show as ``python3`` in
``top``. A lab engineer asking which thread takes the CPU, and ``hapticalign bench daemon``'s
per-thread figures, need the kernel's name (at most 15 bytes, ``prctl(PR_SET_NAME)``, Linux).
"""
from __future__ import annotations

import ctypes
import ctypes.util
import sys
import threading
from typing import Callable

_PR_SET_NAME = 15
_libc = None


def set_os_thread_name(name: str) -> bool:
    """Give the calling thread ``name`` (cut to 15 bytes) in the kernel; False where unsupported."""
    global _libc
    if not sys.platform.startswith("linux"):
        return False
    if _libc is None:
        _libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    return _libc.prctl(_PR_SET_NAME, ctypes.c_char_p(name.encode()[:15]), 0, 0, 0) == 0


def named_thread(target: Callable[[], None], name: str, os_name: str) -> threading.Thread:
    """A daemon thread called ``name`` in Python and ``os_name`` in the kernel (not started)."""
    def run() -> None:
        set_os_thread_name(os_name)
        target()

    return threading.Thread(target=run, name=name, daemon=True)


def raise_priority(nice: int) -> str:
    """Lower the calling thread's nice value to ``nice`` (Linux: per thread). Needs CAP_SYS_NICE or an
    RLIMIT_NICE that allows it (systemd: ``LimitNICE=``); returns what was done, in words, for status."""
    import os

    try:
        now = os.getpriority(os.PRIO_PROCESS, 0)
        if now <= nice:
            return f"nice {now}"
        os.setpriority(os.PRIO_PROCESS, 0, nice)     # who=0: the calling thread only, on Linux
        return f"nice {os.getpriority(os.PRIO_PROCESS, 0)}"
    except (OSError, AttributeError) as exc:
        return f"nice {os.getpriority(os.PRIO_PROCESS, 0) if hasattr(os, 'getpriority') else '?'} " \
               f"(could not raise to {nice}: {getattr(exc, 'strerror', None) or exc})"


class SignalEvent:
    """A stop (or reload) flag that a signal handler may set: ``set``, ``is_set``, ``wait``, ``clear``.

    ``threading.Event.set`` takes the Event's lock. A handler runs in the main thread between two
    bytecodes, and when those fall inside that thread's own ``Event.wait`` while it holds the lock
    (entering, or leaving after a timeout), ``set`` waits on a lock its own thread holds: the
    process hangs for ever on SIGTERM. Here ``set`` takes no lock: it sets a flag and writes a
    byte to a pipe that ``wait`` selects on.
    """

    def __init__(self) -> None:
        import os

        self._flag = False
        self._r, self._w = os.pipe()
        os.set_blocking(self._r, False)
        os.set_blocking(self._w, False)

    def set(self) -> None:
        import os

        self._flag = True
        try:
            os.write(self._w, b"x")
        except (BlockingIOError, OSError):
            pass    # the pipe already holds a wake-up, or is closed

    def is_set(self) -> bool:
        return self._flag

    def clear(self) -> None:
        import os

        self._flag = False
        try:
            while os.read(self._r, 4096):
                pass
        except (BlockingIOError, OSError):
            pass

    def wait(self, timeout: float | None = None) -> bool:
        import select

        if not self._flag:
            try:
                select.select([self._r], [], [], timeout)
            except InterruptedError:
                pass
        return self._flag
