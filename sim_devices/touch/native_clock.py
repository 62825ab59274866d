"""The simulated Touch's clock in C (``touch_emitter.c``), for a pty Touch at hardware cost.

A Python loop that wakes 1000 times a second costs about 5 % of a core here before it does any
work (time.sleep, the GIL's hand-over, one os.write), more than a device that stands in for
hardware may. So the device's time is kept by C on a thread of its own, called through ctypes
(which lets go of the GIL for the call): it sleeps to each tick and writes that tick's bytes. Python
samples and encodes the frames ahead (``FrameSource``, a block at a time) and pushes them into the
clock's ring 20 times a second, ``LEAD_TICKS`` ahead of the clock, a block's slice per call.

The rules are ``FrameSource``'s, kept in C: a tick that cannot go out within its period is skipped
and counted, never sent in a burst; its clicks are latched into the ticks sent after it. A frame
not made in time goes unsent as a late tick does. A scenario whose mapping of time changed
(``sampling_epoch``: a scene's timeline released), or faults changed while it runs, has the ticks
made before made again, within a feeder's period.

The library is built on first use with the machine's C compiler into a cache keyed by the source's
hash; where there is none, ``load()`` says why and the Touch keeps time in Python.
"""
from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
import threading
from importlib import resources
from pathlib import Path

log = logging.getLogger(__name__)

SOURCE = resources.files(__package__).joinpath("touch_emitter.c")   # package data, as pyproject ships it
SLOT_BYTES = 256          # as the C file's: garbage before a frame, and the frame
RING_TICKS = 2048         # the ring's room: 2 s at 1 kHz
LEAD_TICKS = 200          # ticks made ahead of the clock (0.2 s at 1 kHz): 4 of the feeder's periods
FEED_PERIOD_S = 0.05      # how often Python tops the ring up (20 times a second)
STATS = ("frames_written", "frames_dropped", "bytes_written", "ticks_skipped", "write_blocked", "max_late_ns",
         "emitted", "produced", "pending", "ended")

_lib: "ctypes.CDLL | None" = None
_why_not: str | None = None
_load_lock = threading.Lock()


def _cache_dirs() -> list[Path]:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return [Path(base) / "hapticalign", Path(tempfile.gettempdir()) / f"hapticalign-{os.getuid()}"]


def _build(out: Path) -> None:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise OSError("no C compiler (cc or gcc) on PATH")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f"{out.name}.{os.getpid()}.tmp")
    with resources.as_file(SOURCE) as src:
        run = subprocess.run([cc, "-O2", "-Wall", "-shared", "-fPIC", "-o", str(tmp), str(src), "-lpthread"],
                             capture_output=True, text=True)
    if run.returncode != 0:
        raise OSError(f"{cc} failed on {SOURCE.name}: {run.stderr.strip()[:500]}")
    os.replace(tmp, out)    # whole or not at all: two processes may build at once


def _bind(lib: ctypes.CDLL) -> ctypes.CDLL:
    i64, i32, vp = ctypes.c_int64, ctypes.c_int, ctypes.c_void_p
    p64 = ctypes.POINTER(ctypes.c_int64)
    sig = {
        "ha_new": (vp, [i64, i64, i64, i32, i32, i32, i64, i64]),
        "ha_free": (None, [vp]),
        "ha_set_logs": (None, [vp, i32, i32]),
        "ha_cursor": (None, [vp, p64, p64]),
        "ha_push": (i32, [vp, i64, ctypes.c_char_p, i32, i32, i32, i32, i64]),
        "ha_push_block": (i64, [vp, i64, i64, ctypes.c_char_p, i32, ctypes.c_char_p, i64]),
        "ha_truncate": (i64, [vp, i64]),
        "ha_resume_at": (i64, [vp, i64, i64, i64]),
        "ha_set_end": (None, [vp, i64]),
        "ha_stop": (None, [vp]),
        "ha_set_fd": (i32, [vp, i32]),
        "ha_stats": (None, [vp, p64]),
        "ha_drain_write_log": (i64, [vp, p64, i64]),
        "ha_drain_skip_log": (i64, [vp, p64, i64]),
        "ha_emit_run": (None, [vp]),
    }
    for name, (res, args) in sig.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = res, args
    return lib


def load() -> "ctypes.CDLL | None":
    """The clock's library, built if need be; None when it cannot be (``why_not()`` says why)."""
    global _lib, _why_not
    with _load_lock:
        if _lib is not None or _why_not is not None:
            return _lib
        if os.environ.get("HAPTICALIGN_SIM_CLOCK") == "python":
            _why_not = "HAPTICALIGN_SIM_CLOCK=python"
            return None
        tag = hashlib.sha256(SOURCE.read_bytes()).hexdigest()[:12]
        errors = []
        for d in _cache_dirs():
            path = d / f"touch_emitter-{tag}.so"
            try:
                if not path.exists():
                    _build(path)
                _lib = _bind(ctypes.CDLL(str(path)))
                return _lib
            except OSError as exc:
                errors.append(f"{path}: {exc}")
        _why_not = "; ".join(errors)
        log.warning("simulated Touch: no native clock, time is kept in Python (costs about 6 %% of a core at 1 kHz): %s",
                    _why_not)
        return None


def why_not() -> str | None:
    return _why_not


class NativeClock:
    """One Touch's clock: the C ring, and the Python side that keeps it made ahead.

    ``t0_ns``: host CLOCK_MONOTONIC of tick 0; ``period_ns``; ``frame_layout`` (buttons byte,
    CRC from, CRC at: offsets in a frame); ``backlog_bytes``: what may wait for a slow reader."""

    def __init__(self, lib: ctypes.CDLL, *, t0_ns: int, period_ns: int, frame_layout: tuple[int, int, int],
                 backlog_bytes: int, first_sequence: int, write_log: bool, skip_log: bool) -> None:
        self.lib = lib
        self.ring = lib.ha_new(t0_ns, period_ns, RING_TICKS, *frame_layout, backlog_bytes, first_sequence)
        if not self.ring:
            raise MemoryError("the simulated Touch's clock could not allocate its ring")
        lib.ha_set_logs(self.ring, int(write_log), int(skip_log))
        self._a, self._b = ctypes.c_int64(), ctypes.c_int64()
        self._stats = (ctypes.c_int64 * len(STATS))()
        self._log = (ctypes.c_int64 * 8192)()

    def run(self) -> None:
        """The clock, on the calling thread, until ``stop()`` or the end tick has gone out."""
        self.lib.ha_emit_run(self.ring)

    def cursor(self) -> tuple[int, int]:
        """(the next tick the clock sends, the next tick to make)."""
        self.lib.ha_cursor(self.ring, ctypes.byref(self._a), ctypes.byref(self._b))
        return self._a.value, self._b.value

    def push(self, tick: int, data: bytes, frame_at: int, buttons: int, whole: bool, sequence: int) -> bool:
        return bool(self.lib.ha_push(self.ring, tick, data, len(data), frame_at, buttons, int(whole), sequence))

    def push_block(self, tick: int, frames: bytes, frame_len: int, buttons: bytes, first_sequence: int) -> int:
        """len(frames) // frame_len whole frames from ``tick`` on; returns how many were taken."""
        return self.lib.ha_push_block(self.ring, tick, len(frames) // frame_len, frames, frame_len, buttons, first_sequence)

    def truncate(self, tick: int) -> int:
        return self.lib.ha_truncate(self.ring, tick)

    def resume_at(self, tick: int, latched: dict[int, int]) -> int:
        return self.lib.ha_resume_at(self.ring, tick, latched.get(1, 0), latched.get(2, 0))

    def set_end(self, end_tick: int) -> None:
        self.lib.ha_set_end(self.ring, end_tick)

    def set_fd(self, fd: int) -> None:
        self.lib.ha_set_fd(self.ring, fd)

    def stop(self) -> None:
        self.lib.ha_stop(self.ring)

    def stats(self) -> dict:
        self.lib.ha_stats(self.ring, self._stats)
        return dict(zip(STATS, self._stats))

    def _drain(self, fn) -> list[tuple[int, int]]:
        out = []
        while True:
            n = fn(self.ring, self._log, len(self._log) // 2)
            out += [(self._log[2 * i], self._log[2 * i + 1]) for i in range(n)]
            if n < len(self._log) // 2:
                return out

    def drain_write_log(self) -> list[tuple[int, int]]:
        """(monotonic ns the write began, sequence) per frame written since the last drain."""
        return self._drain(self.lib.ha_drain_write_log)

    def drain_skip_log(self) -> list[tuple[int, int]]:
        """(first sequence, ticks) per run of skipped ticks since the last drain."""
        return self._drain(self.lib.ha_drain_skip_log)

    def close(self) -> None:
        if self.ring:
            self.lib.ha_free(self.ring)
            self.ring = None
