"""A ``DeviceReader`` in a process of its own, so nothing in the host process can starve it.

In one process the reader thread needs the interpreter lock after every read; while other
threads hold it (a flood of payloads being parsed, an estimate), the port is not read, the
device's buffer fills and frames are lost. Here a child process (``python -m
hapticalign.drivers.reader_process``) runs the reader: it reads, stamps, decodes and debounces
exactly as ``DeviceReader`` does, and writes every event into a pipe: states a few milliseconds
at a time, anything else at once (``_PipeWriter``). The host's thread takes them from the pipe and
hands them to its listeners; when the host is slow, events wait in the pipe (1 MiB: about 6 s of
1 kHz states), never in the device. The child's stats come every 0.2 s.

Records on the pipe: one type byte, a u32 length, the body. States are packed binary (T_D_P as
the wire gives it: metres and R_D_P column-major, both clocks, buttons, flags, sequence, joints);
button edges and events are a state plus button and level; connection events and stats are JSON.
"""
from __future__ import annotations

import fcntl
import json
import logging
import math
import os
import signal
import struct
import subprocess
import sys
import threading
import time

import numpy as np

from hapticalign.drivers.decoded_state import DecodedStylusState, rotation_cm
from hapticalign.drivers.events import ButtonEdge, ButtonEvent, ConnectionEvent
from hapticalign.drivers.reader_thread import ReaderThread
from hapticalign.threads import SignalEvent

log = logging.getLogger("hapticalign.drivers")

PIPE_BYTES = 1 << 20
STATS_EVERY_S = 0.2
_HEAD = struct.Struct("<cI")
_STATE = struct.Struct("<qq3d9dHHIB6d")
_BUTTON = struct.Struct("<BB")
_NAN6 = (math.nan,) * 6
_F_SETPIPE_SZ = getattr(fcntl, "F_SETPIPE_SZ", 1031)


def _pack_state(s) -> bytes:
    j = s.joints_rad
    return _STATE.pack(int(s.device_time_ns), int(s.host_time_ns), *[float(v) for v in s.position],
                       *[float(v) for v in rotation_cm(s)], int(s.buttons) & 0xFFFF, int(s.flags) & 0xFFFF,
                       int(s.sequence) & 0xFFFFFFFF, 0 if j is None else 1, *(_NAN6 if j is None else [float(v) for v in j]))


def _unpack_state(body: bytes, offset: int = 0) -> DecodedStylusState:
    v = _STATE.unpack_from(body, offset)
    return DecodedStylusState(v[0], v[1], np.array(v[2:5]), None, v[14], v[15], v[16],
                              np.array(v[18:24]) if v[17] else None, rotation_cm=tuple(v[5:14]))


# ----------------------------------------------------------------------------- the host's side

class ProcessReader(ReaderThread):
    """``DeviceReader``'s interface (listeners, start/stop, connected, latest, stats, frame_age_s,
    ``nice``, ``report_edges``) over a reader in a child process. ``reader_options`` go to the
    child's ``DeviceReader`` (JSON-able: ``debounce_ms``, ``reconnect_backoff``, ``open_options``)."""

    thread_label = "device-reader-pipe"
    join_timeout_s = 3.0

    def __init__(self, url: str, **reader_options) -> None:
        super().__init__(url)
        self.options = reader_options
        self.report_edges = False
        self.nice: int | None = None
        self.priority = "unchanged"
        self.last_error = ""
        self._proc: subprocess.Popen | None = None
        self._last_state = None
        self.last_frame_ns = 0
        self._awaiting_since = 0
        self._last_close = ""
        self._stats: dict = {}
        self.restarts = 0

    # -- lifecycle (start / stop / with: ReaderThread)
    def _before_join(self) -> None:
        self._end_child()

    def latest(self):
        return self._last_state

    def frame_age_s(self, now: int | None = None) -> float | None:
        """Seconds since the last state was read (or since the port opened, if none came since);
        None while the port is closed."""
        if not self._connected:
            return None
        now = time.monotonic_ns() if now is None else now
        return (now - max(self.last_frame_ns, self._awaiting_since)) / 1e9

    def stats(self) -> dict:
        out = dict(self._stats)
        out.update(connected=self._connected, listener_errors=out.get("listener_errors", 0) + self._listener_errors,
                   priority=self.priority, last_error=self.last_error or out.get("last_error", ""),
                   reader_process_restarts=self.restarts)
        return out

    # -- the child
    def _spawn(self) -> int:
        r, w = os.pipe()
        try:
            fcntl.fcntl(w, _F_SETPIPE_SZ, PIPE_BYTES)
        except OSError:
            pass   # the system's pipe-max-size: a smaller pipe only means less slack
        args = json.dumps({"url": self.url, "options": self.options, "report_edges": self.report_edges, "nice": self.nice,
                           "fd": w})
        # The running interpreter's own file (/proc/self/exe), named as this process was: a sandboxed
        # service user may run the binary without being able to reach its install path (a venv whose
        # interpreter lies under /root), and the name still finds the venv's pyvenv.cfg.
        exe = "/proc/self/exe" if os.path.exists("/proc/self/exe") else sys.executable
        self._proc = subprocess.Popen([sys.executable, "-m", "hapticalign.drivers.reader_process", args], executable=exe,
                                      pass_fds=(w,), stdin=subprocess.PIPE, close_fds=True)
        os.close(w)
        return r

    def _end_child(self) -> None:
        proc = self._proc
        if proc is None or proc.poll() is not None:
            return
        try:
            proc.stdin.close()   # the child stops at EOF on its stdin, and closes the port
            proc.wait(timeout=2.0)
        except (OSError, subprocess.TimeoutExpired):
            proc.kill()
            proc.wait(timeout=2.0)

    def _run(self) -> None:
        while not self._stop.is_set():
            fd = self._spawn()
            try:
                self._pump(os.fdopen(fd, "rb", buffering=PIPE_BYTES))
            except Exception as exc:
                self.last_error = f"{self.url}: reader process: {type(exc).__name__}: {exc}"
                log.warning("%s", self.last_error)
            self._end_child()
            if self._connected:
                self._connected = False
                self._emit(ConnectionEvent(False, self.url, "reader process ended", time.monotonic_ns()))
            if not self._stop.is_set():
                self.restarts += 1
                self.last_error = f"{self.url}: reader process ended (exit {self._proc.returncode}); restarting"
                log.warning("%s", self.last_error)
                self._stop.wait(0.5)

    def _pump(self, pipe) -> None:
        read = pipe.read
        with pipe:
            while True:
                head = read(_HEAD.size)
                if len(head) < _HEAD.size:
                    return   # the child is gone
                kind, n = _HEAD.unpack(head)
                body = read(n)
                if len(body) < n:
                    return
                if kind == b"S":
                    s = _unpack_state(body)
                    self._last_state, self.last_frame_ns = s, s.host_time_ns
                    self._emit(s)
                elif kind in (b"E", b"B"):
                    button, pressed = _BUTTON.unpack_from(body)
                    s = _unpack_state(body, _BUTTON.size)
                    cls = ButtonEdge if kind == b"E" else ButtonEvent
                    self._emit(cls(button, bool(pressed), s.device_time_ns, s.host_time_ns, s))
                elif kind == b"C":
                    c = json.loads(body)
                    if c["connected"]:
                        if self._last_close != "stalled":
                            self._awaiting_since = int(c["host_time_ns"])
                    else:
                        self._last_close = c["reason"]
                    self._connected = bool(c["connected"])
                    self._emit(ConnectionEvent(bool(c["connected"]), c["url"], c["reason"], int(c["host_time_ns"])))
                elif kind == b"T":
                    st = json.loads(body)
                    self.priority = st.get("priority", self.priority)
                    self._stats = st


# ----------------------------------------------------------------------------- the child's side

class _PipeWriter:
    """The child's end of the pipe. States are held back a few milliseconds and written together;
    anything else (a button edge or event, a connection change, stats) first writes the states held,
    then itself, at once. Order is kept.

    Why: the host's thread wakes for every write. A wake-up costs this VM tens of microseconds
    (docs/realtime.md), more than the host's work on a state, so 1000 writes a second were most of
    the host's reader CPU. The device itself is still read at every tick here; only the hand-over
    is batched. Presses are not delayed: a button edge goes at once. A state waits at most
    ``HOLD_NS`` plus one device period (the hold is decided when a state arrives: if the next one
    is not expected within the hold, everything held goes now), and at most ``FLUSH_EVERY_S`` if
    the device falls silent."""

    HOLD_NS = 4_000_000
    FLUSH_EVERY_S = 0.05

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self._lock = threading.Lock()
        self._held = bytearray()
        self._first_ns = 0        # host stamp of the oldest state held
        self._last_ns = 0         # host stamp of the newest state seen

    def state(self, body: bytes, host_time_ns: int) -> None:
        with self._lock:
            first_seen = not self._last_ns
            interval = host_time_ns - self._last_ns
            self._last_ns = host_time_ns
            if not self._held:
                self._first_ns = host_time_ns
            self._held += _HEAD.pack(b"S", len(body))
            self._held += body
            # the next state is expected one interval on: send now if it would come past the hold
            # (the first state goes at once: no interval is known yet)
            if first_seen or host_time_ns - self._first_ns + interval > self.HOLD_NS:
                self._write_held()

    def record(self, kind: bytes, body: bytes) -> None:
        with self._lock:
            self._held += _HEAD.pack(kind, len(body))
            self._held += body
            self._write_held()

    def flush_stale(self, now_ns: int) -> None:
        """Write held states older than the hold (the device has gone quiet)."""
        with self._lock:
            if self._held and now_ns - self._first_ns >= self.HOLD_NS:
                self._write_held()

    def _write_held(self) -> None:
        view = memoryview(self._held)
        try:
            while view:
                view = view[os.write(self.fd, view):]
        finally:
            view.release()
            self._held = bytearray()


def _child(spec: dict) -> int:
    from hapticalign.drivers.reader import DeviceReader

    pipe = _PipeWriter(int(spec["fd"]))

    def on_event(ev) -> None:
        try:
            forward(ev)
        except BrokenPipeError:
            done.set()   # the host is gone: stop

    def forward(ev) -> None:
        if isinstance(ev, ButtonEdge):
            pipe.record(b"E", _BUTTON.pack(ev.button, ev.pressed) + _pack_state(ev.state))
        elif isinstance(ev, ButtonEvent):
            pipe.record(b"B", _BUTTON.pack(ev.button, ev.pressed) + _pack_state(ev.state))
        elif isinstance(ev, ConnectionEvent):
            pipe.record(b"C", json.dumps({"connected": ev.connected, "url": ev.url, "reason": ev.reason,
                                          "host_time_ns": ev.host_time_ns}).encode())
        else:
            pipe.state(_pack_state(ev), int(ev.host_time_ns))

    opts = dict(spec.get("options") or {})
    if "reconnect_backoff" in opts:
        opts["reconnect_backoff"] = tuple(opts["reconnect_backoff"])
    reader = DeviceReader(spec["url"], ring_seconds=0, report_edges=bool(spec.get("report_edges")), **opts)
    reader.nice = spec.get("nice")
    done = SignalEvent()
    reader.add_listener(on_event)
    signal.signal(signal.SIGTERM, lambda *a: done.set())
    threading.Thread(target=lambda: (sys.stdin.buffer.read(), done.set()), daemon=True).start()
    reader.start()
    next_stats = time.monotonic() + STATS_EVERY_S
    try:
        while not done.wait(_PipeWriter.FLUSH_EVERY_S):
            pipe.flush_stale(time.monotonic_ns())
            if time.monotonic() >= next_stats:
                next_stats = max(next_stats + STATS_EVERY_S, time.monotonic())
                pipe.record(b"T", json.dumps(reader.stats(), default=str).encode())
    except BrokenPipeError:
        pass   # the host is gone
    finally:
        reader.stop()
    return 0


if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # the host's Ctrl-C stops the host, which stops us
    try:
        sys.exit(_child(json.loads(sys.argv[1])))
    except BrokenPipeError:
        sys.exit(0)
