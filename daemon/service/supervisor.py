"""The main-thread loop of ``hapticalign daemon`` under systemd: readiness, watchdog, STATUS, reload, stop.

- READY=1 once the daemon is up (``Daemon.start()`` returned: zenoh session open, keys declared)
  *and* the stylus device is connected. While the device is missing, STATUS says so and
  EXTEND_TIMEOUT_USEC keeps the start from timing out for as long as this loop is alive.
- WATCHDOG=1 from this loop, and only while the daemon's session worker is alive: the worker
  stamps ``Daemon.heartbeat_ns`` on every turn of its loop (at least every 50 ms). A worker stuck
  for ``stall_s`` (an estimator that never returns, a deadlock) stops the pings, and systemd
  restarts the service once WatchdogSec passes.
- STATUS= carries one line: the state, presses, the device, the recording.
- SIGHUP -> ``reload()`` (hapticalign.daemon.service.config_reload), with RELOADING=1 / READY=1 around it.
- The stop event (SIGTERM / SIGINT) -> STOPPING=1, then ``Daemon.stop()`` finishes the recordings.
"""
from __future__ import annotations

import gc
import logging
import threading
import time
from typing import Callable

from hapticalign.daemon.service.retention import PRUNE_EVERY_S, prune
from hapticalign.daemon.service.sd_notify import Notifier

log = logging.getLogger("hapticalign.daemon")

DEFAULT_POLL_S = 0.25


def freeze_startup_heap() -> None:
    """Move everything start-up built (modules, scipy/onnxruntime/zenoh objects, the estimator) out
    of the cyclic collector's reach. Those hundreds of thousands of objects live as long as the
    process, yet every full collection walked them all (~80 ms holding the GIL, a burst of late
    stylus frames behind it). Refcounting still frees them; only cycle detection skips them."""
    gc.collect()
    gc.freeze()


def status_line(st: dict) -> str:
    """The one-line STATUS= text for a Daemon.status() message."""
    dev = st.get("device") or {}
    if dev.get("state") == "stalled":
        device = f"stylus device {dev.get('url') or '?'} STALLED ({dev.get('reason')})"
    elif not dev.get("connected"):
        why = dev.get("reason") or "not connected"
        device = f"stylus device {dev.get('url') or '?'} gone ({why}); waiting for it"
    else:
        device = "device connected"
    presses = st.get("presses") or {}
    state = st.get("state", "?")
    parts = [f"{state}"]
    if state == "collecting":
        parts.append(f"session {st.get('session_id')}: {presses.get('accepted', 0)} accepted, {presses.get('rejected', 0)} rejected")
    parts.append(device)
    rec = st.get("recording") or {}
    if rec.get("enabled") and not rec.get("ok", True):
        parts.append(f"RECORDING FAILED: {rec.get('error')}")
    elif rec.get("enabled") and rec.get("low_space"):
        parts.append(f"RECORDING SPACE LOW: {(rec.get('free_bytes') or 0) / 1e6:.0f} MB free")
    if st.get("calibrated"):
        parts.append("calibrated")
    mal = (st.get("malformed") or {}).get("total", 0)
    if mal:
        parts.append(f"{mal} malformed payloads refused")
    if (st.get("zenoh") or {}).get("authenticated") is False:
        parts.append("ZENOH UNAUTHENTICATED")
    return "; ".join(parts)


class Supervisor:
    """Runs until ``stop`` is set; see the module doc. ``daemon`` needs ``status()`` and ``heartbeat_ns``."""

    def __init__(self, daemon, notifier: Notifier | None = None, *, reload: Callable[[], str] | None = None,
                 poll_s: float = DEFAULT_POLL_S, stall_s: float | None = None, clock=time.monotonic_ns):
        self.daemon = daemon
        self.notifier = notifier if notifier is not None else Notifier()
        self.reload = reload
        self.poll_s = poll_s
        wd = self.notifier.watchdog_s
        # Stop pinging well before systemd's own deadline, but never for an ordinary slow estimate.
        self.stall_s = stall_s if stall_s is not None else max(2.0, (wd or 10.0) / 2.0)
        self.clock = clock
        self.ready_sent = False
        self.stalled = False
        self.reloads = 0
        self._last_error: str | None = None
        self._next_prune = 0.0   # time.monotonic() of the next retention pass

    def retain(self) -> None:
        """Recording retention (daemon/service/retention.py): at the first turn, then every PRUNE_EVERY_S."""
        now = time.monotonic()
        if now < self._next_prune:
            return
        self._next_prune = now + PRUNE_EVERY_S
        d = self.daemon
        try:
            life = getattr(d, "life", None)
            record = getattr(life, "record", None) or {}
            prune(d.cfg, live_session_id=record.get("session_id"), open_path=d.recording.status().get("path"))
        except Exception as exc:   # retention is housekeeping: it never stops the daemon
            log.warning("retention: %s", exc)

    def worker_alive(self) -> bool:
        """The worker turned its loop within ``stall_s``."""
        hb = getattr(self.daemon, "heartbeat_ns", None)
        if hb is None:
            raise AttributeError("the daemon has no heartbeat_ns: the watchdog cannot tell a hung worker")
        return self.clock() - hb <= self.stall_s * 1e9

    def step(self) -> None:
        """One turn: watchdog, readiness, STATUS."""
        alive = self.worker_alive()
        if not alive:
            if not self.stalled:
                log.error("session worker stalled for more than %.1f s; watchdog pings stop", self.stall_s)
                self.notifier.status(f"session worker stalled for more than {self.stall_s:.1f} s; watchdog pings stopped")
            self.stalled = True
            return
        if self.stalled:
            log.warning("session worker running again")
            self.stalled = False
        st = self.daemon.status()          # a status that cannot be built is no sign of health either
        if self.notifier.watchdog_due():
            self.notifier.watchdog()
        line = status_line(st)
        if not self.ready_sent:
            if st.get("device", {}).get("connected"):
                self.ready_sent = True
                self.notifier.ready(line)
                log.info("ready: %s", line)
            else:
                self.notifier.extend_timeout(max(5.0, self.poll_s * 8))
                self.notifier.status(f"starting: {line}")
            return
        self.notifier.status(line)

    def do_reload(self) -> None:
        self.notifier.reloading()
        try:
            text = self.reload() if self.reload is not None else "reload not supported"
            self.reloads += 1
            log.info("configuration reloaded: %s", text)
            self.notifier.status(f"reloaded: {text}")
        except Exception as exc:  # a bad new file keeps the old configuration running
            log.error("configuration reload refused, the running configuration is kept: %s", exc)
            self.notifier.status(f"reload refused, running configuration kept: {exc}")
        finally:
            self.notifier.send("READY=1")

    def run(self, stop: threading.Event, hup: threading.Event | None = None) -> None:
        freeze_startup_heap()   # the daemon is up: start-up is over
        try:
            while not stop.is_set():
                if hup is not None and hup.is_set():
                    hup.clear()
                    self.do_reload()
                try:
                    self.step()
                except Exception as exc:  # no ping this turn; the watchdog decides if it persists
                    if str(exc) != self._last_error:
                        log.exception("supervisor: %s", exc)
                        self._last_error = str(exc)
                self.retain()
                stop.wait(self.poll_s)
        finally:
            self.notifier.stopping("stopping: finishing recordings")
