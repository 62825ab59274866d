"""The daemon's status message (schema ``status``): what a peer, ``hapticalign status`` and the
systemd STATUS line read. A mixin of ``service.Daemon``; ``status()`` may run on any thread and
reads the session under the daemon's lock."""
from __future__ import annotations

from hapticalign import __version__
from hapticalign.daemon import device_health, payloads
from hapticalign.daemon.retention import free_space

# The reader's counters walk its ring buffer: refreshed at most this often, not per status.
DEVICE_STATS_EVERY_NS = 500_000_000


class StatusMixin:
    def _state(self) -> str:
        return self.core.session.state

    def _device_status(self, now: int) -> dict:
        with self._lock:
            device = dict(self._device)
        try:
            if self._reader is not None and now - self._device_stats[0] >= DEVICE_STATS_EVERY_NS:
                self._device_stats = (now, dict(self._reader.stats()))
            device["stats"] = self._device_stats[1]
            device["connected"] = bool(getattr(self._reader, "connected", device["connected"]))
            if not device["connected"] and device["stats"].get("last_error"):
                device["reason"] = str(device["stats"]["last_error"])   # why it cannot be opened
            device_health.apply(device, self._reader)
        except Exception:
            device["stats"] = {}
        return device

    def _recording_status(self) -> dict:
        """The recorder's state, and the room left for it (retention.free_space)."""
        out = self.recording.status()
        if out.get("enabled"):
            out.update(free_space(self.cfg.recording.dir, self.cfg.recording.warn_free_mb))
        return out

    def status(self) -> dict:
        """The status message (schema status)."""
        now = self._now()
        session = self.core.session
        with self._lock:
            snap = session.snapshot()
            guidance = self._life_guidance(session.guidance())
            est = self.current.message
        return {
            "t_ns": now,
            "unix_time_ns": self._unix(now),
            "station": self.cfg.station,
            "software_version": __version__,
            "method": self.cfg.session.method,
            "state": snap["state"],
            "session_id": snap["session_id"],
            "calibrated": self.current.estimate is not None,
            "device": self._device_status(now),
            "streams": {"hmd": self.core.hmd.stats(now), "fingertip": self.core.fingertip.stats(now),
                        "stylus": {"received": self.stylus_states, "published": self.stylus_published, "buttons": self.button_events},
                        "waiting": len(self._inbox), "dropped_overload": self.inbox_dropped,
                        "rate_limited": self.ingest.stats()["dropped"], "heap_trims": self.heap.trims},
            "presses": snap["presses"],
            "rejections": snap["rejections"],
            "finish_reason": snap.get("finish_reason"),
            "guidance": guidance,
            "estimate": est,
            "malformed": self.malformed.to_json(),
            "speculation": self.memo.stats() if self.memo is not None else None,
            "recording": self._recording_status(),
            "zenoh": self.zenoh_security,
            "internal_errors": self.internal_errors,
            "last_error": self.last_error,
            **self._life_status(),
        }

    def _publish_status(self) -> None:
        msg = self.status()
        self._pubs["status"].put(payloads.encode(msg))
        self._record("/status", msg, msg["t_ns"])
