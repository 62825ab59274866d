"""``DeviceReader``: a thread that keeps a stylus device open, turns its states into events and
remembers the last seconds of them (python-can Notifier style: listeners off one reader thread).

Listeners get every StylusState, every debounced ButtonEvent and every ConnectionEvent, called
from the reader thread (keep them short; an exception in one is logged and counted, never fatal).
Bad frames are counted, never raised; a vanished or stalled port is closed and reopened with
exponential backoff, and ``connected`` / ConnectionEvent say so.
"""
from __future__ import annotations

import logging
import os
import threading
import time
from typing import Callable

from hapticalign.core import StylusState
from hapticalign.drivers.device import StylusDevice
from hapticalign.drivers.events import ButtonEdge, ButtonEvent, ConnectionEvent
from hapticalign.drivers.history import StylusHistory
from hapticalign.drivers.url import open_device
from hapticalign.errors import DeviceError, DevicePermissionError, LinkAuthError
from hapticalign.drivers.reader_thread import ReaderThread
from hapticalign.threads import raise_priority

log = logging.getLogger("hapticalign.drivers")

DECODER_COUNTERS = ("frames", "crc_failures", "resyncs", "bytes_skipped", "invalid_frames", "unsupported_version",
                    "gaps", "lost_frames", "forged_frames", "replayed_frames")
BUTTONS = (1, 2)


class DeviceReader(ReaderThread):
    """Reads ``url`` on a thread. ``start()``/``stop()`` (idempotent) or use as a context manager.

    ``debounce_ms``: a button level must hold this long (device time) before its edge is reported;
    the event carries the first sample of the new level. ``ring_seconds``: how much history
    ``history`` (a ``StylusHistory`` on read times) keeps; 0 keeps none (a listener that keeps its
    own, as the daemon does: ``latest`` still works, ``history`` is None). ``stall_s``: no frame for this long on an
    open port counts a stall and reopens the port. ``open_options`` go to ``open_device``.
    ``report_edges``: also emit a ``ButtonEdge`` at the first sample of every new level, before
    the debounce has confirmed it.
    """

    def __init__(self, url: str, *, debounce_ms: float = 10.0, ring_seconds: float = 10.0,
                 reconnect_backoff: tuple = (0.1, 2.0), stall_s: float = 1.0, expected_rate_hz: float = 1000.0,
                 poll_s: float = 0.05, open_options: dict | None = None,
                 device_factory: Callable[..., StylusDevice] | None = None, report_edges: bool = False) -> None:
        super().__init__(url)
        self.debounce_ns = int(debounce_ms * 1e6)
        self.backoff_min, self.backoff_max = float(reconnect_backoff[0]), float(reconnect_backoff[1])
        self.stall_ns = int(stall_s * 1e9)
        self.poll_s = poll_s
        self._open_options = dict(open_options or {})
        self._factory = device_factory or open_device
        self.report_edges = bool(report_edges)
        # the thread's nice value to ask for (None: leave it); what it got, for stats
        self.nice: int | None = None
        self.priority = "unchanged"
        self.history = StylusHistory(keep_s=ring_seconds) if ring_seconds > 0 else None
        self._last_state: StylusState | None = None
        # rate_hz counts states in whole 1 s windows: the current one's end and count, the last one's count
        self._rate_end = self._rate_n = self._rate_last = 0
        self._rate_hint = expected_rate_hz
        self._stats_lock = threading.Lock()
        self._dev: StylusDevice | None = None
        self._connected_since = 0
        self._connected_total_ns = 0
        self._closed_counters = {k: 0 for k in DECODER_COUNTERS}
        self._connects = 0
        self._stalls = 0
        self._auth_failures = 0   # keyed links whose other end did not prove the station key
        # host ns of the last state read, and of the last open that did not follow a stall: a port
        # that stays open while its writer is frozen keeps reopening, and must not look fresh
        self.last_frame_ns = 0
        self._awaiting_since = 0
        self._last_close = ""
        self._button_events = 0
        self.last_error = ""
        # debounce state per button: accepted level, candidate level and its first state
        self._level: dict[int, bool] | None = None
        self._candidate: dict[int, StylusState | None] = {b: None for b in BUTTONS}
        self._steady = 0  # buttons of the previous state

    # -- lifecycle (start / stop / with: ReaderThread) ---------------------------------------
    def _after_join(self) -> None:
        self._close("stopped")

    def wait_connected(self, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self._connected:
                return True
            time.sleep(0.005)
        return self._connected

    # -- queries -----------------------------------------------------------------------------
    def latest(self) -> StylusState | None:
        return self._last_state

    def stats(self) -> dict:
        now = time.monotonic_ns()
        with self._stats_lock:  # not while _close folds a device's counters in
            out = dict(self._closed_counters)
            dev = self._dev
            if dev is not None:
                for k, v in dev.stats().items():
                    if k in out:
                        out[k] += v
        connected_ns = self._connected_total_ns + (now - self._connected_since if self._connected else 0)
        out.update(
            rate_hz=self._rate_hz(now),
            button_events=self._button_events,
            connected=self._connected,
            connected_s=connected_ns / 1e9,
            reconnects=max(0, self._connects - 1),
            stalls=self._stalls,
            auth_failures=self._auth_failures,
            listener_errors=self._listener_errors,
            priority=self.priority,
            last_error=self.last_error,
        )
        return out

    def _rate_hz(self, now: int) -> float:
        """States in the last whole second; 0 once none came for 1 s."""
        if now - self.last_frame_ns > 1_000_000_000:
            return 0.0
        return float(self._rate_last) if now < self._rate_end + 1_000_000_000 else 0.0

    def frame_age_s(self, now: int | None = None) -> float | None:
        """Seconds since the last state was read (or since the port was opened, if none came
        since); None while the port is closed. A frozen writer on a port that stays open shows
        here, whatever the reopening after each stall does."""
        if not self._connected:
            return None
        now = time.monotonic_ns() if now is None else now
        return (now - max(self.last_frame_ns, self._awaiting_since)) / 1e9

    # -- thread ------------------------------------------------------------------------------
    def _open(self) -> bool:
        try:
            dev = self._factory(self.url, timeout=self.poll_s, **self._open_options)
        except DevicePermissionError as exc:
            self._note_error(str(exc), level=logging.ERROR)
            return False
        except LinkAuthError as exc:
            self._auth_failures += 1
            self._note_error(str(exc), level=logging.WARNING)
            return False
        except DeviceError as exc:
            self._note_error(str(exc))
            return False
        self._dev = dev
        self._connects += 1
        self._connected = True
        self._connected_since = time.monotonic_ns()
        if self._last_close != "stalled":
            self._awaiting_since = self._connected_since
        self._level = None  # a press across a reconnect is not a clean edge: re-learn the level
        self._emit(ConnectionEvent(True, self.url, "reconnected" if self._connects > 1 else "opened",
                                   self._connected_since))
        return True

    def _wait_for_node(self) -> bool:
        """For a local path that does not exist (unplugged), wait for it to reappear and return True,
        so the port reopens within ~20 ms of udev (or the simulator) recreating it, whatever the backoff."""
        if "://" in self.url:
            return False
        path = self.url.split("?", 1)[0]
        if os.path.exists(path):
            return False
        while not self._stop.is_set() and not os.path.exists(path):
            self._stop.wait(0.02)
        return True

    def _note_error(self, text: str, level: int = logging.INFO) -> None:
        if text != self.last_error:
            log.log(level, "%s", text)
        self.last_error = text

    def _close(self, reason: str) -> None:
        self._last_close = reason
        with self._stats_lock:
            dev, self._dev = self._dev, None
            if dev is None:
                return
            for k, v in dev.stats().items():
                if k in self._closed_counters:
                    self._closed_counters[k] += v
        dev.shutdown()
        if self._connected:
            now = time.monotonic_ns()
            self._connected_total_ns += now - self._connected_since
            self._connected = False
            self._emit(ConnectionEvent(False, self.url, reason, now))

    def _run(self) -> None:
        if self.nice is not None:
            self.priority = raise_priority(self.nice)
            log.info("%s: reader thread at %s", self.url, self.priority)
        backoff = self.backoff_min
        while not self._stop.is_set():
            if self._dev is None:
                if self._open():
                    backoff = self.backoff_min
                    last_frame = time.monotonic_ns()
                elif self._wait_for_node():
                    continue
                else:
                    self._stop.wait(backoff)
                    backoff = min(self.backoff_max, backoff * 2)
                    continue
            try:
                state = self._dev.recv(self.poll_s)
            except DeviceError as exc:
                self._note_error(str(exc))
                self._close(f"disconnected: {exc}")
                continue
            if state is None:
                now = time.monotonic_ns()
                if now - last_frame > self.stall_ns:
                    self._stalls += 1
                    self._note_error(f"{self.url}: stalled, no frame for {(now - last_frame) / 1e9:.1f} s; reopening")
                    self._close("stalled")
                continue
            last_frame = state.host_time_ns
            self._handle_state(state)

    def _handle_state(self, s: StylusState) -> None:
        if self.history is not None:
            self.history.add(s)
        if s.host_time_ns < self._rate_end:
            self._rate_n += 1
        else:
            self._rate_last = self._rate_n if s.host_time_ns < self._rate_end + 1_000_000_000 else 0
            self._rate_end, self._rate_n = s.host_time_ns + 1_000_000_000, 1
        self._last_state = s
        self.last_frame_ns = s.host_time_ns
        self._emit(s)
        if self._level is None:
            self._level = {b: bool(s.buttons & (1 << (b - 1))) for b in BUTTONS}
            self._candidate = {b: None for b in BUTTONS}
            self._steady = s.buttons
            return
        if s.buttons == self._steady and self._candidate[1] is None and self._candidate[2] is None:
            return
        self._steady = s.buttons
        for b in BUTTONS:
            level = bool(s.buttons & (1 << (b - 1)))
            cand = self._candidate[b]
            if level == self._level[b]:
                self._candidate[b] = None
                continue
            if cand is None:
                self._candidate[b] = cand = s
                if self.report_edges:
                    self._emit(ButtonEdge(b, level, s.device_time_ns, s.host_time_ns, s))
            if s.device_time_ns - cand.device_time_ns >= self.debounce_ns:
                self._level[b] = level
                self._candidate[b] = None
                self._button_events += 1
                self._emit(ButtonEvent(b, level, cand.device_time_ns, cand.host_time_ns, cand))
