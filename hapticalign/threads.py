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
