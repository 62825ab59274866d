"""The daemon's XR input streams: zenoh's callbacks take the bytes, the worker parses them.

``XrInput.take`` runs on zenoh's callback threads: it stamps the arrival, refuses an oversize
payload unread, applies the per-key budget (``ingest``) and leaves the bytes in a bounded inbox;
the worker's ``drain`` parses them in batches, checks them (``payloads``, ``plausible``), files
them in the station core's buffers, tells the calibration keeper each HMD sample's world and
records them.
Parsing in the callback, one sample per wake-up of zenoh's thread, cost several times more.
Every refusal is counted per reason and key (``Malformed``) and, up to a cap, recorded.
"""
from __future__ import annotations

import threading

from hapticalign.daemon.wire import ingest
from hapticalign.daemon.wire import payloads
from hapticalign.daemon.wire import plausible
from hapticalign.daemon.wire.payloads import PayloadError, WorldSample
from hapticalign.daemon.service.shell import FRAMES
from hapticalign.recording.topics import LazyPose, sample_quat

# A flood of garbage must not fill the disk: malformed payloads recorded per session at most.
MAX_MALFORMED_RECORDED = 1000
# Stream payloads waiting for the worker, at most (a flood beyond it is counted and dropped).
MAX_INBOX_BYTES = 16 * 1024 * 1024
_RATE_ERR = PayloadError("rate", f"over the per-key budget ({ingest.PER_KEY_PER_S}/s, "
                                 f"{ingest.PER_KEY_BYTES_PER_S // 1048576} MiB/s); dropped unread")
# stream -> (recorded topic, parser, Foxglove frame of its pose)
_STREAMS = {"hmd": ("/xr/hmd", payloads.parse_hmd, "hmd"),
            "fingertip": ("/xr/fingertip", payloads.parse_fingertip, "fingertip"),
            "/xr/ground_truth": ("/xr/ground_truth", payloads.parse_hmd, "xr_ground_truth"),
            "/sim/truth": ("/sim/truth", payloads.parse_hmd, "sim_truth")}


class Malformed:
    """Counts refused payloads per reason and per key (thread-safe)."""

    def __init__(self):
        self._lock = threading.Lock()
        self.total = 0
        self.by_reason: dict[str, int] = {r: 0 for r in payloads.REASONS}
        self.by_key: dict[str, int] = {}
        self.last_error: str | None = None

    def add(self, key: str, err: PayloadError) -> None:
        with self._lock:
            self.total += 1
            self.by_reason[err.reason] = self.by_reason.get(err.reason, 0) + 1
            self.by_key[key] = self.by_key.get(key, 0) + 1
            self.last_error = f"{key}: {err.reason}: {str(err)[:200]}"

    def to_json(self) -> dict:
        with self._lock:
            return {"total": self.total, "by_reason": dict(self.by_reason), "by_key": dict(self.by_key), "last_error": self.last_error}


class XrInput:
    """The XR streams' inbox and parser (see the module doc).

    ``core``: the station core (its sample buffers, and whether a press waits on the streams);
    ``press_waiting()``: whether a speculative capture waits on them too; ``wake()``: wakes the
    worker; ``hmd_world(world_id)``: told every HMD sample's world; ``recording``, ``clock``,
    ``notes``, ``heap``: where arrivals are recorded, stamped, counted and noted."""

    def __init__(self, cfg, *, core, recording, clock, notes, heap, hmd_world, wake, press_waiting):
        self.cfg, self.core, self.recording, self.clock, self.notes, self.heap = cfg, core, recording, clock, notes, heap
        self.hmd_world, self.wake, self.press_waiting = hmd_world, wake, press_waiting
        self.malformed = Malformed()
        # (stream, key, payload bytes, arrival ns) from the zenoh callbacks, parsed by the worker
        self.inbox: list = []
        self.inbox_bytes = 0
        self._inbox_lock = threading.Lock()
        self.inbox_dropped = 0
        self.ingest = ingest.IngestGate()
        self._malformed_recorded = 0

    def new_recording(self) -> None:
        """A session's recording opens: it may hold MAX_MALFORMED_RECORDED refusals again."""
        self._malformed_recorded = 0

    def on_hmd(self, sample) -> None:
        self.take(sample, "hmd")

    def on_fingertip(self, sample) -> None:
        self.take(sample, "fingertip")

    def take(self, sample, stream: str) -> None:
        """zenoh's callback for the input streams (see the module doc)."""
        now = self.clock.now()
        try:
            key = str(sample.key_expr)
            size = len(sample.payload)
            self.heap.note(size)
            if size > self.cfg.xr.max_payload_bytes:   # refused before it is even copied out of zenoh
                self.refused(key, PayloadError("too_large", f"payload of {size} bytes exceeds the "
                                               f"{self.cfg.xr.max_payload_bytes}-byte cap"), size, now)
                return
            if not self.ingest.admit(key, size, now):   # a flood: dropped unread, counted, not recorded
                self.malformed.add(key, _RATE_ERR)
                self.notes.dirty.set()
                return
            with self._inbox_lock:   # several zenoh callback threads may add at once
                if self.inbox_bytes + size > MAX_INBOX_BYTES:
                    self.inbox_dropped += 1   # the worker is far behind (a flood): counted, never queued without bound
                    self.notes.dirty.set()
                    return
                self.inbox_bytes += size
                self.inbox.append((stream, key, sample.payload.to_bytes(), now))
            if self.core.pending or self.press_waiting():
                self.wake()   # a press waits on the streams: judge it now, not at a poll
        except Exception as exc:
            self.notes.internal_error(f"zenoh sample for {stream}", exc)

    def drain(self, limit: int = 5000) -> None:
        """Parse and file what the stream callbacks left (worker thread), at most ``limit`` per turn."""
        with self._inbox_lock:
            batch, self.inbox = self.inbox[:limit], self.inbox[limit:]
            self.inbox_bytes -= sum(len(item[2]) for item in batch)
        for stream, key, data, now in batch:
            self._parse(stream, key, data, now)

    def _parse(self, stream: str, key: str, data: bytes, now: int) -> None:
        topic, parse, frame = _STREAMS[stream]
        buf = self.core.hmd if stream == "hmd" else self.core.fingertip if stream == "fingertip" else None
        try:
            ws: WorldSample = parse(data, convention=self.cfg.xr.world_convention, host_time_ns=now,
                                    max_bytes=self.cfg.xr.max_payload_bytes)
        except PayloadError as err:
            self.refused(key, err, len(data), now)
            return
        except Exception as exc:
            self.notes.internal_error(key, exc)
            return
        try:
            err = plausible.check_sample(ws)
            if err is not None:
                self.refused(key, err, len(data), now)
                return
            if stream == "hmd":
                self.hmd_world(ws.world_id)
            err = buf.add(ws) if buf is not None else None
            self.recording.log(topic, ws, now)   # a clock outlier too: a replay judges it again as it was judged here
            if err is not None:
                self.refused(key, err, len(data), now)
                return
            if ws.tracked:
                self.recording.pose(f"/pose/{frame}", LazyPose(ws, sample_quat), FRAMES["world"], FRAMES[frame], now)
        except Exception as exc:
            self.notes.internal_error(key, exc)

    def refused(self, key: str, err: PayloadError, size: int, now: int) -> None:
        """A payload refused: counted per reason and key, recorded up to the cap."""
        self.malformed.add(key, err)
        if self._malformed_recorded < MAX_MALFORMED_RECORDED:
            self._malformed_recorded += 1
            self.recording.log("/xr/malformed", {"key": key, "reason": err.reason, "detail": str(err)[:300], "size": int(size), "host_time_ns": now}, now)
        self.notes.dirty.set()
