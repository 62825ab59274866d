"""The daemon's device side: what the device reader's thread does with each event it hands over.

A StylusState is filed in the station core's stylus history (its device time on the host clock),
queued for the recording (every state; the Foxglove stylus pose at 50 Hz) and, while a calibration
is current, projected into the world and published on ``<prefix>/stylus`` at
``publish.stylus_rate_hz``. A button-1 edge is the press to speculate on; a debounced button event
is recorded and handed to the worker; a connection event resets the device clock and shows in the
status. Nothing here may raise into the reader: every event is caught and counted.
"""
from __future__ import annotations

import logging

import numpy as np

from hapticalign.core import StylusState
from hapticalign.daemon.core import device_health
from hapticalign.daemon.wire import payloads
from hapticalign.daemon.service.shell import FRAMES, Job
from hapticalign.drivers.decoded_state import rotation_cm
from hapticalign.drivers.events import ButtonEdge
from hapticalign.recording.topics import LazyPose, button_json, connection_json, state_quat

log = logging.getLogger("hapticalign.daemon")

STYLUS_POSE_RECORD_HZ = 50.0
# The reader's counters walk its ring buffer: refreshed at most this often, not per status.
DEVICE_STATS_EVERY_NS = 500_000_000


class DeviceInput:
    """The reader's listener (``on_event``). ``core``: the station core's device side;
    ``keeper``: its current calibration's stylus projector; ``stylus_pub``: the ``stylus``
    publisher (set at start); ``jobs``: the worker's queue, where a press goes (its edge to
    speculate on, its debounced event); ``recording``, ``clock``, ``notes``, ``lock``: where events
    are recorded, stamped, noted and the connection kept."""

    def __init__(self, cfg, *, core, keeper, recording, clock, notes, lock, jobs):
        self.cfg, self.core, self.keeper, self.recording, self.clock, self.notes, self._lock = cfg, core, keeper, recording, clock, notes, lock
        self.jobs = jobs
        self.reader = None       # set by the daemon's start(): the injected reader or the configured one
        self.stylus_pub = None   # set by the daemon's start()
        self.connection = {"connected": False, "url": cfg.device.url, "reason": "not started"}
        self._stats: tuple[int, dict] = (-(10**18), {})
        self._next_stylus_pub = 0
        self._last_stylus_rec = 0
        self.stylus_states = 0
        self.stylus_published = 0
        self.button_events = 0

    def on_event(self, event) -> None:
        try:
            if isinstance(event, StylusState):
                self._on_state(event)
            elif isinstance(event, ButtonEdge):
                trigger = self.core.on_edge(event.button, event.pressed, event.device_time_ns, event.host_time_ns, event.state)
                cap = self.cfg.capture
                if trigger is not None and cap.speculate and cap.align == "before":
                    self.jobs.put(Job("speculate", trigger))
            elif hasattr(event, "button"):
                self._on_button(event)
            elif hasattr(event, "connected"):
                self._on_connection(event)
        except Exception as exc:  # the reader thread must never die on us
            self.notes.internal_error("device event", exc)

    def _on_state(self, s: StylusState) -> None:
        t = self.core.on_state(s)
        self.stylus_states += 1
        self.recording.log("/stylus/state", s, t)
        if t - self._last_stylus_rec >= 1e9 / STYLUS_POSE_RECORD_HZ:
            self._last_stylus_rec = t
            self.recording.pose("/pose/stylus", LazyPose(s, state_quat), FRAMES["device"], FRAMES["stylus"], t)
        proj = self.keeper.current.projector
        if proj is not None and t >= self._next_stylus_pub:
            # Due times on a fixed grid: the average rate is the configured one whatever the device rate.
            period = int(1e9 / self.cfg.publish.stylus_rate_hz)
            self._next_stylus_pub += period
            if self._next_stylus_pub <= t:
                self._next_stylus_pub = t + period
            R_D_P = np.array(rotation_cm(s), dtype=float).reshape(3, 3, order="F")
            msg = proj.project_matrix(s.position, R_D_P, host_time_ns=t,
                                      device_time_ns=int(s.device_time_ns), buttons=int(s.buttons))
            self.stylus_pub.put(payloads.encode(msg))
            self.stylus_published += 1

    def _on_button(self, ev) -> None:
        self.button_events += 1
        t = self.core.button_time(ev.device_time_ns, ev.host_time_ns)
        self.recording.log("/stylus/button", button_json(ev, t), t)
        if ev.button in (1, 2):
            self.jobs.put(Job("button", (int(ev.button), bool(ev.pressed), t, int(ev.device_time_ns), getattr(ev, "state", None)),
                              source=f"button {ev.button}"))

    def _on_connection(self, ev) -> None:
        self.core.on_connection(bool(ev.connected))
        with self._lock:
            self.connection = {"connected": bool(ev.connected), "url": str(getattr(ev, "url", self.cfg.device.url)),
                               "reason": str(getattr(ev, "reason", ""))}
        t = int(getattr(ev, "host_time_ns", self.clock.now()))
        self.recording.log("/device/connection", connection_json(ev.connected, self.connection["url"], self.connection["reason"], t), t)
        log.info("device %s: %s", "connected" if ev.connected else "gone", self.connection["reason"])
        self.notes.dirty.set()

    def status(self, now: int) -> dict:
        """The status message's ``device`` object."""
        with self._lock:
            device = dict(self.connection)
        try:
            if self.reader is not None and now - self._stats[0] >= DEVICE_STATS_EVERY_NS:
                self._stats = (now, dict(self.reader.stats()))
            device["stats"] = self._stats[1]
            device["connected"] = bool(getattr(self.reader, "connected", device["connected"]))
            if not device["connected"] and device["stats"].get("last_error"):
                device["reason"] = str(device["stats"]["last_error"])   # why it cannot be opened
            device_health.apply(device, self.reader)
        except Exception:
            device["stats"] = {}
        return device
