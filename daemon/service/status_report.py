"""The daemon's status message (schema ``status``): what a peer, ``hapticalign status`` and the
systemd STATUS line read. ``StatusReport.status()`` may run on any thread and reads the session
under the daemon's lock; ``publish()`` puts it on zenoh and into the file (worker thread)."""
from __future__ import annotations

from hapticalign import __version__
from hapticalign.daemon.wire import payloads
from hapticalign.daemon.service.retention import free_space


class StatusReport:
    """The status message, from the parts it reports on: the station ``core`` (session, streams),
    ``device`` (the device side's connection and counters), ``xr`` (the inbox and refusals),
    ``keeper`` (the current calibration and its life), ``memo`` (speculation), ``recording``,
    ``heap``, ``notes``; ``zenoh_security`` says how peers are admitted."""

    def __init__(self, cfg, *, clock, lock, core, device, xr, keeper, memo, recording, heap, notes, pubs: dict,
                 zenoh_security: dict | None):
        self.cfg, self.clock, self._lock, self.core, self.device, self.xr = cfg, clock, lock, core, device, xr
        self.keeper, self.memo, self.recording, self.heap, self.notes, self.pubs = keeper, memo, recording, heap, notes, pubs
        self.zenoh_security = zenoh_security

    def _recording_status(self) -> dict:
        """The recorder's state, and the room left for it (retention.free_space)."""
        out = self.recording.status()
        if out.get("enabled"):
            out.update(free_space(self.cfg.recording.dir, self.cfg.recording.warn_free_mb))
        return out

    def status(self) -> dict:
        """The status message (schema status)."""
        now = self.clock.now()
        session = self.core.session
        keeper, xr, device = self.keeper, self.xr, self.device
        with self._lock:
            snap = session.snapshot()
            guidance = keeper.guidance(session.guidance())
            current = keeper.current
            life = keeper.status_json()
            last_error, internal_errors = self.notes.last_error, self.notes.internal_errors
        return {
            "t_ns": now,
            "unix_time_ns": self.clock.unix(now),
            "station": self.cfg.station,
            "software_version": __version__,
            "method": self.cfg.session.method,
            "state": snap["state"],
            "session_id": snap["session_id"],
            "calibrated": current.estimate is not None,
            "device": device.status(now),
            "streams": {"hmd": self.core.hmd.stats(now), "fingertip": self.core.fingertip.stats(now),
                        "stylus": {"received": device.stylus_states, "published": device.stylus_published,
                                   "buttons": device.button_events},
                        "waiting": len(xr.inbox), "dropped_overload": xr.inbox_dropped,
                        "rate_limited": xr.ingest.stats()["dropped"], "heap_trims": self.heap.trims},
            "presses": snap["presses"],
            "rejections": snap["rejections"],
            "finish_reason": snap.get("finish_reason"),
            "guidance": guidance,
            "estimate": current.message,
            "malformed": xr.malformed.to_json(),
            "speculation": self.memo.stats() if self.memo is not None else None,
            "recording": self._recording_status(),
            "zenoh": self.zenoh_security,
            "internal_errors": internal_errors,
            "last_error": last_error,
            **life,
        }

    def publish(self) -> None:
        msg = self.status()
        self.pubs["status"].put(payloads.encode(msg))
        self.recording.log("/status", msg, msg["t_ns"])
