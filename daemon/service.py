"""The daemon process: device reader + zenoh front + capture worker + publishers + session recording.

Threads: the device reader calls ``_on_device`` for every StylusState / ButtonEvent /
ConnectionEvent; zenoh calls ``_on_hmd`` / ``_on_fingertip`` / ``_on_query_*``; one worker
thread owns the calibration session (captures, estimates, commands, status). Nothing a peer
sends can stop it: every callback catches everything, malformed payloads are counted per reason
and key and shown in status, and a failing recorder only turns into a status line.

Zenoh keys (docs/zenoh-api.md), prefix ``hapticalign/<station>``: in ``xr/hmd``, ``xr/fingertip``
(and, recorded only, ``xr/ground_truth``, ``sim/truth``); out ``base_pose`` (+ queryable),
``status`` (+ queryable), ``stylus``; queryable ``cmd/<start|cancel|finish|reset>``; liveliness
token ``alive``. Every sample carries encoding application/json.
"""
from __future__ import annotations

import logging
import math
import queue
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hapticalign import __version__
from hapticalign.conventions import FRAME_CONTRACT_VERSION
from hapticalign.core import Estimate, Pose, StylusState
from hapticalign.daemon import device_health, ingest, payloads, plausible
from hapticalign.daemon.capture import Capturer, PressTrigger
from hapticalign.daemon.config import DaemonConfig
from hapticalign.daemon.heap import HeapTrimmer
from hapticalign.daemon.controls import COMMANDS, Button2Gesture, run_command
from hapticalign.daemon.foxglove_live import LiveView
from hapticalign.recording.foxglove_scene import MARKERS_TOPIC, SCENE_UPDATE, press_markers
from hapticalign.daemon.payloads import JSON_ENCODING, PayloadError, WorldSample, fill_world_quats
from hapticalign.daemon.recording_pipe import RecordingPipe
from hapticalign.daemon.service_lifecycle import LifecycleMixin
from hapticalign.daemon.session import CalibrationSession
from hapticalign.daemon.speculation import EstimateMemo
from hapticalign.daemon.streams import ClockOffset, SampleBuffer
from hapticalign.zenoh_config import UNAUTHENTICATED_WARNING, build_config, security
from hapticalign.drivers.events import ButtonEdge
from hapticalign.drivers.protocol import fill_quats, rotation_cm
from hapticalign.errors import ConfigError, EstimationError, HapticAlignError, InputError
from hapticalign.threads import named_thread

log = logging.getLogger("hapticalign.daemon")

# MCAP topics (docs/daemon.md) and the schema each is registered with.
TOPICS = {
    "/stylus/state": "hapticalign.StylusState",
    "/stylus/button": "hapticalign.ButtonEvent",
    "/device/connection": "hapticalign.ConnectionEvent",
    "/xr/hmd": "hapticalign.XrSample",
    "/xr/fingertip": "hapticalign.XrSample",
    "/xr/ground_truth": "hapticalign.XrSample",
    "/sim/truth": "hapticalign.XrSample",
    "/xr/malformed": "hapticalign.Malformed",
    "/capture": "hapticalign.Capture",
    "/network/input": "hapticalign.NetworkInput",
    "/base_pose": "hapticalign.BasePose",
    "/status": "hapticalign.Status",
    "/command": "hapticalign.CommandRecord",
    MARKERS_TOPIC: SCENE_UPDATE,
}
# Foxglove frame names for the 3D view.
FRAMES = {"world": "world", "device": "device", "stylus": "stylus", "hmd": "hmd", "fingertip": "fingertip",
          "sim_truth": "device_sim_truth", "xr_ground_truth": "device_ground_truth"}
# A flood of garbage must not fill the disk: malformed payloads recorded per session at most.
MAX_MALFORMED_RECORDED = 1000
STYLUS_POSE_RECORD_HZ = 50.0
MIN_STATUS_GAP_NS = 50_000_000
# The worker's longest sleep: also how long stream payloads wait to be parsed, at most, so a press
# finds few of them still to parse (the systemd watchdog's pulse comes at least this often too).
WORKER_IDLE_S = 0.05
# Stream payloads waiting for the worker, at most (a flood beyond it is counted and dropped).
MAX_INBOX_BYTES = 16 * 1024 * 1024
# The device reader thread's nice value: ahead of zenoh's, the worker's and any local flooder's.
READER_NICE = -10
_RATE_ERR = PayloadError("rate", f"over the per-key budget ({ingest.PER_KEY_PER_S}/s, "
                                 f"{ingest.PER_KEY_BYTES_PER_S // 1048576} MiB/s); dropped unread")


def _quat(s: StylusState) -> tuple:
    q = getattr(s, "quat_xyzw", None)   # a decoded state keeps it once computed
    return q if q is not None else tuple(s.orientation.as_quat().tolist())


def _state_json(s: StylusState) -> dict:
    """The /stylus/state record (schema hapticalign.StylusState): T_D_P (m, quaternion x,y,z,w), ns times."""
    out = {
        "device_time_ns": int(s.device_time_ns),
        "host_time_ns": int(s.host_time_ns),
        "position": np.asarray(s.position, dtype=float).tolist(),
        "orientation": list(_quat(s)),
        "buttons": int(s.buttons),
        "flags": int(s.flags),
        "sequence": int(s.sequence),
    }
    if s.joints_rad is not None:
        out["joints_rad"] = np.asarray(s.joints_rad, dtype=float).tolist()
    return out


class _RecordedPose:
    """A stylus state's T_D_P or an XR sample's pose in {W} as the recorder's pose writer reads it
    (``translation`` m, ``quat_xyzw``), worked out there: on the writer thread, where ``fill_quats``
    / ``fill_world_quats`` have given the whole drained batch its quaternions in one scipy call.
    Nothing of it runs on the device reader thread (50 Hz) or in the stream parsing (90 Hz)."""

    __slots__ = ("_source", "_quat")

    def __init__(self, source, quat):
        self._source, self._quat = source, quat

    @property
    def translation(self) -> np.ndarray:
        return np.asarray(self._source.position, dtype=float)

    @property
    def quat_xyzw(self) -> tuple:
        return self._quat(self._source)


def _sample_quat(ws: WorldSample) -> tuple:
    """An XR sample's orientation as (x, y, z, w); the identity when none was sent."""
    q = getattr(ws, "quat_xyzw", None)
    if q is None and ws.orientation is not None:
        q = tuple(ws.orientation.as_quat().tolist())
    return q if q is not None else (0.0, 0.0, 0.0, 1.0)


_STATE_FMT = ('{"device_time_ns":%d,"host_time_ns":%d,"position":[%r,%r,%r],"orientation":[%r,%r,%r,%r],'
              '"buttons":%d,"flags":%d,"sequence":%d')
_JOINTS6_FMT = ',"joints_rad":[%r,%r,%r,%r,%r,%r]}'


def _floats(v) -> list:
    return v.tolist() if type(v) is np.ndarray and v.dtype == np.float64 else np.asarray(v, dtype=float).tolist()


def _state_record(s: StylusState):
    """``_state_json(s)`` already encoded: the very bytes the recorder's compact json.dumps gives, built
    by one %-format (json.dumps was the largest cost of recording 1 kHz states). Anything not finite
    goes back to the dict, for the recorder to refuse with its usual error."""
    pos = _floats(s.position)
    q = _quat(s)
    j = s.joints_rad
    jl = None if j is None else _floats(j)
    if len(pos) != 3 or len(q) != 4:
        return _state_json(s)
    # a NaN or inf anywhere makes the sum NaN or inf (so may a huge finite value: the slow path then)
    total = pos[0] + pos[1] + pos[2] + q[0] + q[1] + q[2] + q[3] + (sum(jl) if jl else 0.0)
    if not math.isfinite(total):
        return _state_json(s)
    text = _STATE_FMT % (s.device_time_ns, s.host_time_ns, pos[0], pos[1], pos[2], q[0], q[1], q[2], q[3],
                         s.buttons, s.flags, s.sequence)
    if jl is None:
        return (text + "}").encode()
    if len(jl) == 6:
        return (text + _JOINTS6_FMT % tuple(jl)).encode()
    return (text + ',"joints_rad":[' + ",".join(map(repr, jl)) + "]}").encode()


@dataclass
class _Job:
    kind: str                     # "press", "command", "button2"
    payload: object = None
    source: str = ""
    done: threading.Event = field(default_factory=threading.Event)
    reply: dict | None = None
    args: dict | None = None      # a command's parsed payload


# Queued by the stream callbacks while a press is pending, so the worker looks at it at once.
_WAKE = _Job("wake")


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


class Daemon(LifecycleMixin):
    """One station's daemon. ``start()`` brings everything up; ``stop()`` (idempotent) finishes cleanly.

    ``reader`` (anything with ``add_listener/start/stop/connected/stats``) and ``estimator``
    (``.estimate(presses)``) may be injected; by default they come from hapticalign.drivers and
    hapticalign.models.estimators per the configuration.
    """

    def __init__(self, cfg: DaemonConfig, *, reader=None, estimator=None, zenoh_conf=None, recorder_factory=None):
        self.cfg = cfg
        self.prefix = cfg.prefix
        self._mono = time.monotonic_ns
        self._wall_offset = time.time_ns() - time.monotonic_ns()
        self._reader = reader
        self._estimator = estimator
        self._zconf = zenoh_conf
        self._recorder_factory = recorder_factory
        self.model_sha256: str | None = None

        self.capturer = Capturer.from_config(cfg)
        self.hmd, self.fingertip, self.stylus = self.capturer.hmd, self.capturer.fingertip, self.capturer.stylus
        # Device clock -> host clock. The port delivers frames in bursts stamped with one read time;
        # the device's own tick times mapped through the min-delay offset do not bunch.
        self.device_clock = ClockOffset(window_s=10.0)
        self.session: CalibrationSession | None = None
        self.malformed = Malformed()

        self._lock = threading.RLock()          # session, calibration, status fields
        self._jobs: queue.Queue[_Job] = queue.Queue()
        self._pending: deque[PressTrigger] = deque()
        self._speculative: PressTrigger | None = None   # a button-1 edge awaiting its speculative capture
        self._speculate_by = 0   # host ns: capture the edge by then even if samples are still in flight
        self._speculated: PressTrigger | None = None    # the edge last estimated on the samples then in
        # (stream, key, payload bytes, arrival ns) from the zenoh callbacks, parsed by the worker
        self._inbox: deque = deque()
        self._inbox_bytes = 0
        self._inbox_lock = threading.Lock()
        self.inbox_dropped = 0
        self.ingest = ingest.IngestGate()
        self.heap = HeapTrimmer()
        self._edge: tuple[int, int] | None = None          # (device ns, host ns) of the last button-1 edge
        self.memo: EstimateMemo | None = None
        self._stop = threading.Event()
        self._stopped = False
        self._started = False
        self._status_dirty = threading.Event()
        self._worker: threading.Thread | None = None
        # Stamped on every turn of the worker loop (at most ~WORKER_IDLE_S apart): the systemd watchdog's pulse.
        self.heartbeat_ns: int = time.monotonic_ns()

        self.calibration: Estimate | None = None      # last finished estimate: drives <prefix>/stylus
        self._stylus_projector: payloads.StylusProjector | None = None
        self.last_base_pose: dict | None = None       # last published base_pose message
        self._device = {"connected": False, "url": cfg.device.url, "reason": "not started"}
        self._device_stats: tuple[int, dict] = (-(10**18), {})
        self._button2 = Button2Gesture(cfg.session)
        self._next_stylus_pub = 0
        self._last_stylus_rec = 0
        self.last_error: str | None = None
        self.internal_errors = 0
        self.stylus_states = 0
        self.stylus_published = 0
        self.button_events = 0

        self._malformed_recorded = 0
        # [foxglove] listen: every recorded message also goes to a live foxglove-sdk server
        self.live = LiveView(cfg.foxglove.listen, name=f"hapticalign {cfg.station}") if cfg.foxglove.listen else None
        if self.live is not None:
            recorder_factory = self.live.wrap(recorder_factory)
        self.recording = RecordingPipe(
            schemas={**TOPICS}, preroll_topics=_PREROLL_TOPICS, pre_roll_s=cfg.recording.pre_roll_s,
            flush_interval_s=cfg.recording.flush_interval_s, enabled=cfg.recording.enabled, factory=recorder_factory,
            prepare={"/stylus/state": fill_quats, "/xr/hmd": fill_world_quats, "/xr/fingertip": fill_world_quats,
                     "/xr/ground_truth": fill_world_quats, "/sim/truth": fill_world_quats},
            encoders={"/stylus/state": _state_record, "/xr/hmd": _sample_json, "/xr/fingertip": _sample_json,
                      "/xr/ground_truth": _sample_json, "/sim/truth": _sample_json})

        self._zs = None
        self.zenoh_security: dict | None = None   # zenoh_config.security(): how peers are admitted
        self._pubs: dict[str, object] = {}
        self._decls: list = []
        self._life_init()

    # ------------------------------------------------------------------ life cycle
    def start(self) -> "Daemon":
        import zenoh

        if self._started:
            return self
        if self.live is not None:
            self.live.start({**TOPICS, **{f"/pose/{f}": "foxglove.PoseInFrame" for f in ("base", "stylus", "hmd", "fingertip")},
                             "/tf": "foxglove.FrameTransform"})
        if self._estimator is None:
            from hapticalign.models.estimators import get_estimator

            self._estimator = get_estimator(self.cfg.session.method)
        card = getattr(self._estimator, "card", None)
        self.model_sha256 = getattr(self._estimator, "model_sha256", None) or (card.get("sha256") if isinstance(card, dict) else None)
        if self._reader is None:
            if not self.cfg.device.url:
                raise ConfigError("device.url: not set; give --device URL or [device] url in the config file")
            self._reader = self.cfg.device.make_reader()
        # No zenoh SHM: the daemon's inputs are small, and a local peer's large (or oversize, refused)
        # payloads would otherwise map that peer's 16 MiB pool into the daemon (docs/service.md, soak).
        conf = self._zconf if self._zconf is not None else build_config(
            self.cfg.zenoh.config_file or None, self.cfg.zenoh.connect, self.cfg.zenoh.listen, self.cfg.zenoh.mode,
            shared_memory=False)
        self.zenoh_security = security(conf)
        if not self.zenoh_security["authenticated"]:
            log.warning(UNAUTHENTICATED_WARNING)
        try:
            self._zs = zenoh.open(conf)
        except Exception as exc:
            raise ConfigError(f"zenoh: cannot open a session with this configuration: {exc}") from None
        zs, p = self._zs, self.prefix
        for name in ("base_pose", "status", "stylus"):
            self._pubs[name] = zs.declare_publisher(f"{p}/{name}", encoding=JSON_ENCODING)
        self._life_start()   # before the queryables: the first status already says what was restored
        self._decls += [
            zs.declare_subscriber(f"{p}/xr/hmd", self._on_hmd),
            zs.declare_subscriber(f"{p}/xr/fingertip", self._on_fingertip),
            zs.declare_subscriber(f"{p}/xr/ground_truth", lambda s: self._on_truth(s, "/xr/ground_truth")),
            zs.declare_subscriber(f"{p}/sim/truth", lambda s: self._on_truth(s, "/sim/truth")),
            zs.declare_queryable(f"{p}/base_pose", self._on_query_base_pose),
            zs.declare_queryable(f"{p}/status", self._on_query_status),
            zs.declare_queryable(f"{p}/cmd/*", self._on_query_cmd),
        ]
        self.memo = EstimateMemo(self._estimator.estimate)
        self.session = CalibrationSession(self.cfg.session, self.memo)
        if hasattr(self._reader, "report_edges"):
            self._reader.report_edges = True
        if hasattr(self._reader, "nice"):
            self._reader.nice = READER_NICE   # where the unit allows it (docs/service.md: LimitNICE)
        self._worker = named_thread(self._work, "hapticalign-worker", "ha-worker")
        self._worker.start()
        self._reader.add_listener(self._on_device)
        self._reader.start()
        self._decls.append(zs.liveliness().declare_token(f"{p}/alive"))
        self._started = True
        self._status_dirty.set()
        log.info("hapticalign daemon up: station %s, device %s, method %s", self.cfg.station, self.cfg.device.url, self.cfg.session.method)
        return self

    def stop(self) -> None:
        """Stop everything; the open recording is finished (summary and index written)."""
        if self._stopped:
            return
        self._stopped = True
        self._stop.set()
        if self._reader is not None:
            try:
                self._reader.stop()
            except Exception:
                log.exception("device reader stop failed")
        if self._worker is not None:
            self._worker.join(timeout=2.0)
        if self._pubs:
            try:
                self._publish_status()   # the last word, on zenoh and in the file
            except Exception as exc:
                self._internal_error("final status", exc)
        self.recording.stop()
        if self.live is not None:
            self.live.stop()
        for d in reversed(self._decls):
            try:
                d.undeclare()
            except Exception:
                pass
        for pub in self._pubs.values():
            try:
                pub.undeclare()
            except Exception:
                pass
        if self._zs is not None:
            try:
                self._zs.close()
            except Exception:
                pass
        log.info("hapticalign daemon stopped")

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def run_until(self, stop_event: threading.Event) -> None:
        stop_event.wait()
        self.stop()

    # ------------------------------------------------------------------ time helpers
    def _now(self) -> int:
        return self._mono()

    def _unix(self, mono_ns: int) -> int:
        return int(mono_ns) + self._wall_offset

    # ------------------------------------------------------------------ device side
    def _on_device(self, event) -> None:
        try:
            if isinstance(event, StylusState):
                self._on_state(event)
            elif isinstance(event, ButtonEdge):
                self._on_edge(event)
            elif hasattr(event, "button"):
                self._on_button(event)
            elif hasattr(event, "connected"):
                self._on_connection(event)
        except Exception as exc:  # the reader thread must never die on us
            self._internal_error("device event", exc)

    def _device_to_host(self, device_ns: int, host_ns: int) -> int:
        t = self.device_clock.to_host(device_ns)
        # Never later than the read (a device clock that jumped) and never absurdly earlier.
        return host_ns if t is None or t > host_ns or host_ns - t > 1_000_000_000 else t

    def _on_state(self, s: StylusState) -> None:
        host_ns = s.host_time_ns
        t = self.device_clock.observe_to_host(s.device_time_ns, host_ns)
        # as _device_to_host: never later than the read, never absurdly earlier
        if t > host_ns or host_ns - t > 1_000_000_000:
            t = host_ns
        self.stylus.add(s, t)
        self.stylus_states += 1
        self._record("/stylus/state", s, t)
        if t - self._last_stylus_rec >= 1e9 / STYLUS_POSE_RECORD_HZ:
            self._last_stylus_rec = t
            self._record_pose("/pose/stylus", _RecordedPose(s, _quat), "device", "stylus", t)
        proj = self._stylus_projector
        if proj is not None and t >= self._next_stylus_pub:
            # Due times on a fixed grid: the average rate is the configured one whatever the device rate.
            period = int(1e9 / self.cfg.publish.stylus_rate_hz)
            self._next_stylus_pub += period
            if self._next_stylus_pub <= t:
                self._next_stylus_pub = t + period
            R_D_P = np.array(rotation_cm(s), dtype=float).reshape(3, 3, order="F")
            msg = proj.project_matrix(s.position, R_D_P, host_time_ns=t,
                                      device_time_ns=int(s.device_time_ns), buttons=int(s.buttons))
            self._pubs["stylus"].put(payloads.stylus_payload(msg))
            self.stylus_published += 1

    def _on_edge(self, ev: ButtonEdge) -> None:
        """Button 1 went down (not yet debounced): let the worker capture and estimate it now."""
        if ev.button != 1 or not ev.pressed:
            return
        t = self._device_to_host(int(ev.device_time_ns), int(ev.host_time_ns))
        self._edge = (int(ev.device_time_ns), t)
        cap = self.cfg.capture
        if cap.speculate and cap.align == "before":
            self._jobs.put(_Job("speculate", PressTrigger(t, int(ev.device_time_ns), ev.state)))

    def _on_button(self, ev) -> None:
        self.button_events += 1
        edge = self._edge
        if edge is not None and edge[0] == int(ev.device_time_ns):
            t = edge[1]   # the press time its edge was given: a speculative capture then matches
        else:
            t = self._device_to_host(int(ev.device_time_ns), int(ev.host_time_ns))
        self._record("/stylus/button", {"button": int(ev.button), "pressed": bool(ev.pressed),
                                        "device_time_ns": int(ev.device_time_ns), "host_time_ns": int(ev.host_time_ns),
                                        "press_time_ns": t}, t)
        if ev.button == 1 and ev.pressed:
            self._jobs.put(_Job("press", PressTrigger(t, int(ev.device_time_ns), getattr(ev, "state", None)), source="button 1"))
        elif ev.button == 2:
            gesture = self._button2.update(bool(ev.pressed), t)
            if gesture is not None:
                self._jobs.put(_Job("command", gesture[0], source=gesture[1]))

    def _on_connection(self, ev) -> None:
        if ev.connected:
            self.device_clock = ClockOffset(window_s=10.0)   # a replugged device may restart its clock
        with self._lock:
            self._device = {"connected": bool(ev.connected), "url": str(getattr(ev, "url", self.cfg.device.url)),
                            "reason": str(getattr(ev, "reason", ""))}
        t = int(getattr(ev, "host_time_ns", self._now()))
        self._record("/device/connection", {**self._device, "host_time_ns": t}, t)
        log.info("device %s: %s", "connected" if ev.connected else "gone", self._device["reason"])
        self._status_dirty.set()

    # ------------------------------------------------------------------ zenoh side
    def _on_hmd(self, sample) -> None:
        self._take(sample, "hmd")

    def _on_fingertip(self, sample) -> None:
        self._take(sample, "fingertip")

    def _on_truth(self, sample, topic: str) -> None:
        self._take(sample, topic)

    def _take(self, sample, stream: str) -> None:
        """zenoh's callback for the input streams: stamp the arrival, refuse an oversize payload
        unread, and leave the bytes for the worker, which parses them in batches (``_drain_inbox``).
        Parsing here, one sample per wake-up of zenoh's callback thread, cost several times more."""
        now = self._now()
        try:
            key = str(sample.key_expr)
            size = len(sample.payload)
            self.heap.note(size)
            if size > self.cfg.xr.max_payload_bytes:   # refused before it is even copied out of zenoh
                self._on_malformed(key, PayloadError("too_large", f"payload of {size} bytes exceeds the "
                                                     f"{self.cfg.xr.max_payload_bytes}-byte cap"), size, now)
                return
            if not self.ingest.admit(key, size, now):   # a flood: dropped unread, counted, not recorded
                self.malformed.add(key, _RATE_ERR)
                self._status_dirty.set()
                return
            with self._inbox_lock:   # several zenoh callback threads may add at once
                if self._inbox_bytes + size > MAX_INBOX_BYTES:
                    self.inbox_dropped += 1   # the worker is far behind (a flood): counted, never queued without bound
                    self._status_dirty.set()
                    return
                self._inbox_bytes += size
            self._inbox.append((stream, key, sample.payload.to_bytes(), now))
            if self._pending or self._speculative is not None:
                self._jobs.put(_WAKE)   # a press waits on the streams: judge it now, not at a poll
        except Exception as exc:
            self._internal_error(f"zenoh sample for {stream}", exc)

    def _drain_inbox(self, limit: int = 5000) -> None:
        """Parse and file what the stream callbacks left (worker thread), at most ``limit`` per turn."""
        inbox = self._inbox
        for _ in range(min(limit, len(inbox))):
            stream, key, data, now = inbox.popleft()
            with self._inbox_lock:
                self._inbox_bytes -= len(data)
            if stream == "hmd":
                self._on_world(key, data, now, self.hmd, "/xr/hmd", payloads.parse_hmd, "hmd")
            elif stream == "fingertip":
                self._on_world(key, data, now, self.fingertip, "/xr/fingertip", payloads.parse_fingertip, "fingertip")
            else:
                self._on_world(key, data, now, None, stream, payloads.parse_hmd, stream.strip("/").replace("/", "_"))

    def _on_world(self, key: str, data: bytes, now: int, buf: SampleBuffer | None, topic: str, parse, frame: str) -> None:
        try:
            ws: WorldSample = parse(data, convention=self.cfg.xr.world_convention, host_time_ns=now,
                                    max_bytes=self.cfg.xr.max_payload_bytes)
        except PayloadError as err:
            self._on_malformed(key, err, len(data), now)
            return
        except Exception as exc:
            self._internal_error(key, exc)
            return
        try:
            err = plausible.check_sample(ws)
            if err is not None:
                self._on_malformed(key, err, len(data), now)
                return
            if buf is self.hmd and ws.world_id != self._world_seen:
                self._life_world(ws.world_id)
            err = buf.add(ws) if buf is not None else None
            self._record(topic, ws, now)   # a clock outlier too: a replay judges it again as it was judged here
            if err is not None:
                self._on_malformed(key, err, len(data), now)
                return
            if ws.tracked:
                self._record_pose(f"/pose/{frame}", _RecordedPose(ws, _sample_quat), "world", frame, now)
        except Exception as exc:
            self._internal_error(key, exc)

    def _on_malformed(self, key: str, err: PayloadError, size: int, now: int) -> None:
        self.malformed.add(key, err)
        if self._malformed_recorded < MAX_MALFORMED_RECORDED:
            self._malformed_recorded += 1
            self._record("/xr/malformed", {"key": key, "reason": err.reason, "detail": str(err)[:300], "size": int(size), "host_time_ns": now}, now)
        self._status_dirty.set()

    def _on_query_base_pose(self, query) -> None:
        try:
            msg = self.last_base_pose
            refusal = self._life_query_refusal()
            if refusal is not None:
                query.reply_err(payloads.encode(refusal), encoding=JSON_ENCODING)
            elif msg is None:
                query.reply_err(payloads.encode({"error": "not calibrated yet", "station": self.cfg.station}), encoding=JSON_ENCODING)
            else:
                query.reply(f"{self.prefix}/base_pose", payloads.encode(msg), encoding=JSON_ENCODING)
        except Exception as exc:
            self._internal_error("base_pose query", exc)

    def _on_query_status(self, query) -> None:
        try:
            query.reply(f"{self.prefix}/status", payloads.encode(self.status()), encoding=JSON_ENCODING)
        except Exception as exc:
            self._internal_error("status query", exc)

    def _on_query_cmd(self, query) -> None:
        key = str(query.key_expr)
        name = key.rsplit("/", 1)[-1]
        try:
            if any(c in key for c in "*$") or not key.startswith(f"{self.prefix}/cmd/"):
                # A wildcard query (``**``, ``cmd/*``) must never fire a command: only an exact key does.
                query.reply_err(payloads.encode({"ok": False, "error": "commands need an exact key <prefix>/cmd/<name>"}),
                                encoding=JSON_ENCODING)
                return
            if name not in COMMANDS:
                reply = {"ok": False, "command": name, "state": self._state(), "error": f"unknown command {name!r}; expected one of {', '.join(COMMANDS)}"}
            else:
                try:
                    args = payloads.parse_command(query.payload.to_bytes() if query.payload is not None else None,
                                                  max_bytes=self.cfg.xr.max_payload_bytes)
                except PayloadError as err:
                    self.malformed.add(key, err)
                    self._status_dirty.set()
                    reply = {"ok": False, "command": name, "state": self._state(), "error": f"bad command payload: {err}"}
                else:
                    job = _Job("command", name, source="zenoh", args=args)
                    self._jobs.put(job)
                    if not job.done.wait(5.0):
                        reply = {"ok": False, "command": name, "state": self._state(), "error": "daemon busy; command queued"}
                    else:
                        reply = job.reply
            query.reply(f"{self.prefix}/cmd/{name}", payloads.encode(reply), encoding=JSON_ENCODING)
        except Exception as exc:
            self._internal_error(f"command {key}", exc)
            try:   # a query is never left without an answer
                query.reply_err(payloads.encode({"ok": False, "command": name, "error": f"internal error: {type(exc).__name__}"}),
                                encoding=JSON_ENCODING)
            except Exception:
                pass

    # ------------------------------------------------------------------ the worker
    def _work(self) -> None:
        last_status = 0
        interval = int(self.cfg.publish.status_interval_s * 1e9)
        stalled = False
        while not self._stop.is_set():
            self.heartbeat_ns = self._now()
            if device_health.is_stalled(self._reader) != stalled:
                stalled = not stalled
                self._status_dirty.set()   # a hung device shows at once, not at the next interval
            waiting = self._pending[0] if self._pending else self._speculative
            timeout = self._pending_wait_s(waiting) if waiting is not None else WORKER_IDLE_S
            if waiting is not None and waiting is self._speculative and self._speculated is not waiting:
                # the edge's capture is due at the latest when its wait for samples in flight ends
                timeout = min(timeout, max(0.0005, (self._speculate_by - self._now()) / 1e9))
            try:
                job = self._jobs.get(timeout=timeout)
            except queue.Empty:
                job = None
            try:
                self._drain_inbox()
                if job is not None and job is not _WAKE:
                    self._run_job(job)
                self._process_pending()
                self._life_process_checks()
                self._process_speculation()
                self.heap.maybe_trim(idle=not self._inbox and not self._pending)
                now = self._now()
                # On change, but at most every MIN_STATUS_GAP_NS: a flood of bad payloads marks it dirty each time.
                if (self._status_dirty.is_set() and now - last_status >= MIN_STATUS_GAP_NS) or now - last_status >= interval:
                    self._status_dirty.clear()
                    last_status = now
                    self._publish_status()
            except Exception as exc:
                self._internal_error("worker", exc)
                if job is not None and not job.done.is_set():
                    job.reply = {"ok": False, "command": str(job.payload), "state": self._state(), "error": f"internal error: {exc}"}
                    job.done.set()
        # Presses whose samples never came are judged on what is there, so none is lost silently.
        try:
            self._drain_inbox(limit=len(self._inbox))
            self._process_pending(force=True)
            self._life_process_checks(force=True)
        except Exception as exc:
            self._internal_error("worker shutdown", exc)

    def _pending_wait_s(self, trig: PressTrigger) -> float:
        """How long the worker may sleep with a press ``trig`` pending (s).

        HMD / fingertip samples wake it themselves (``_WAKE``); the stylus does not, so until the
        speed window's end it sleeps up to that time, then polls every 0.5 ms for the state that
        closes it (it comes within a device read, ~1 ms), every 2 ms once that state is over 5 ms
        late (a stalled reader: faster polls would only take the GIL from it). At most 50 ms: the
        heartbeat.
        """
        now = self._now()
        newest = self.stylus.newest_host_ns()
        due = self.capturer.stylus_due_ns(trig)
        if newest is None or newest < due:
            wait_ns = due - now if now < due else (500_000 if now - due < 5_000_000 else 2_000_000)
        else:
            wait_ns = self.capturer.deadline_ns(trig) - now
        return min(0.05, max(0.0005, wait_ns / 1e9))

    def _run_job(self, job: _Job) -> None:
        if job.kind == "speculate":
            with self._lock:
                due = self._estimates_on(self.session.presses)
            self._speculative = job.payload if due else None
            self._speculate_by = self._now() + int(self.cfg.capture.speculate_wait_ms * 1e6)
            job.done.set()
            return
        if job.kind == "press":
            spec = self._speculative
            if spec is not None and spec.device_time_ns == job.payload.device_time_ns:
                self._speculative = None   # confirmed before its speculative capture was ready
            with self._lock:
                if self.session.state != "collecting":
                    if self._life_check_press(job.payload):
                        job.done.set()
                        return
                    if not self.cfg.session.auto_start:
                        self._status_note("press ignored: no session; send cmd/start first")
                        job.done.set()
                        return
                    self._command("start", "auto-start (button 1)")
            self._pending.append(job.payload)
        elif job.kind == "command":
            job.reply = self._command(str(job.payload), job.source, job.args)
        job.done.set()

    def _process_pending(self, force: bool = False) -> None:
        while self._pending:
            trig = self._pending[0]
            if not force and not self.capturer.ready(trig, self._now()):
                return
            self._pending.popleft()
            ready_ns = self._now()
            with self._lock:
                if self.session.state != "collecting":
                    continue
                result = self.capturer.capture(trig, self.session.presses)
                outcome = self.session.add(result)
                index = self.session.captures
                presses = list(self.session.presses)
            self._record("/capture", {"index": index, **result.to_json()}, ready_ns)
            if result.accepted:     # each press drawn in Foxglove's 3D panel, with its residual once estimated
                est = outcome.estimate
                self._record(MARKERS_TOPIC, press_markers(presses, frame_id=FRAMES["world"], time_ns=self._unix(ready_ns),
                                                          T_W_D=None if est is None else est.pose,
                                                          residuals_m=None if est is None else est.residuals_m), ready_ns)
            if not result.accepted:
                log.info("press %d rejected (%s): %s", index, result.reason, result.detail)
            if outcome.estimate is not None:
                timing = {"press_t_ns": int(trig.host_time_ns), "ready_t_ns": int(ready_ns),
                          "estimate_started_t_ns": int(self.memo.last_started_ns),
                          "estimate_ms": round(self.memo.last_ms, 3), "estimate_cpu_ms": round(self.memo.last_cpu_ms, 3),
                          "speculative": self.memo.last_hit}
                self._publish_estimate(outcome.estimate, final=outcome.finished, timing=timing)
            elif outcome.estimate_error:
                self._status_note(f"estimate failed: {outcome.estimate_error}")
            if outcome.finished:
                self._on_finished(outcome.finish_reason)
            self._status_dirty.set()

    def _process_speculation(self) -> None:
        """Capture the waiting button-1 edge as its press would be, and estimate with it (``memo``);
        real presses come first, and nothing in the session changes.

        As soon as the capture is ready (the streams have reached the press), or once
        ``capture.speculate_wait_ms`` has passed since the edge, on the samples then in: a sample
        stamped before the press that is still in flight (the transport's jitter) would otherwise
        change the capture after it was estimated, and the estimate must run again once it comes;
        waiting without bound for the streams could cost up to a quarter of a hand-tracking
        period. A capture taken before it was ready is taken again once it is, and estimated again
        only if it came out different.
        """
        trig = self._speculative
        if trig is None or self._pending:
            return
        now = self._now()
        ready = self.capturer.ready(trig, now)
        first = self._speculated is not trig
        if not ready and (not first or now < self._speculate_by):
            return   # estimated on what was in, or briefly waiting for samples in flight
        self._speculated = trig
        if ready:
            self._speculative = None
        with self._lock:
            if not self._estimates_on(self.session.presses):
                return
            presses = list(self.session.presses)
        result = self.capturer.capture(trig, presses)
        if not result.accepted:
            return
        if not first and self.memo.holds(presses + [result.press]):
            return   # the complete capture is the one already estimated
        self.memo.precompute(presses + [result.press])

    def _estimates_on(self, presses) -> bool:
        """A session is collecting and one more accepted press would be estimated on (the
        ``min_presses``-th on): the presses worth a speculative estimate."""
        return self.session.state == "collecting" and len(presses) + 1 >= self.cfg.session.min_presses

    def _command(self, name: str, source: str, args: dict | None = None) -> dict:
        """Run one session command (worker thread only); returns the command reply."""
        err = None
        with self._lock:
            s = self.session
            try:
                est = run_command(name, source, s, self._pending, self._process_pending)
                if name == "start":
                    self._life_start_session(args)
                    self._open_recording()
                elif name == "finish" and est is not None:
                    self._publish_estimate(est, final=True, timing=None)
                elif name == "reset":
                    self.calibration = None
                    self._stylus_projector = None
                    self.last_base_pose = None
                    self._life_reset()
            except (InputError, EstimationError) as exc:
                err = str(exc)
            reply = {"ok": err is None, "command": name, "state": s.state, "session_id": s.session_id}
            if err:
                reply["error"] = err
        now = self._now()
        self._record("/command", {"command": name, "source": source, "ok": err is None, "error": err or "", "host_time_ns": now}, now)
        if err is None and name in ("cancel", "finish", "reset"):
            self._on_finished(name if name != "finish" else source)
        elif err:
            self._status_note(f"{name} ({source}): {err}")
        self._status_dirty.set()
        return reply

    def _on_finished(self, reason: str | None) -> None:
        """A session ended (finished, cancelled, reset): final status into the file, then close it."""
        self._publish_status()
        self._close_recording(reason or "finished")

    def _status_note(self, text: str) -> None:
        with self._lock:
            self.last_error = text
        log.info("%s", text)

    def _internal_error(self, where: str, exc: BaseException) -> None:
        self.internal_errors += 1
        self.last_error = f"{where}: {type(exc).__name__}: {exc}"
        log.warning("internal error in %s: %s", where, exc, exc_info=not isinstance(exc, HapticAlignError))

    # ------------------------------------------------------------------ publishing
    def _publish_estimate(self, est: Estimate, *, final: bool, timing: dict | None) -> None:
        now = self._now()
        with self._lock:
            msg = payloads.base_pose_message(
                est, convention=self.cfg.xr.world_convention, station=self.cfg.station,
                session_id=self.session.session_id or "", n_presses=len(self.session.presses), final=final,
                t_ns=now, unix_time_ns=self._unix(now),
                model_sha256=(est.extras or {}).get("model_sha256") or self.model_sha256)
            if timing:
                msg["timing"] = timing
            if final:
                self._life_final(est, msg)
            self.last_base_pose = msg
            if final:
                self.calibration = est
                self._stylus_projector = payloads.StylusProjector(est.pose, self.cfg.xr.world_convention)
        self._pubs["base_pose"].put(payloads.encode(msg))
        if final:
            self._life_store()
        self._record("/base_pose", msg, now)
        self._record_pose("/pose/base", est.pose, "world", "device", now)
        tensor = self._network_input(list(self.session.presses))
        if tensor is not None:
            self._record("/network/input", {"shape": list(tensor.shape), "values": tensor.tolist(),
                                            "model_sha256": self.model_sha256, "n_presses": len(self.session.presses)}, now)
        log.info("base pose published (%d presses, final=%s)", msg["n_presses"], final)

    def _network_input(self, presses) -> np.ndarray | None:
        """The tensor the network ran on (its own public encoder), None for other methods."""
        encode = getattr(self._estimator, "encode", None)
        if encode is None or not presses:
            return None
        try:
            from hapticalign.models.network import inputs

            ps = presses[-inputs.MAX_PRESSES:]
            hmd, tip, pen, quat = inputs.press_arrays(ps)
            return np.asarray(encode(hmd[None], tip[None], pen[None], quat[None], np.array([len(ps)])).x, dtype=float)
        except Exception as exc:
            self._internal_error("network input for the record", exc)
            return None

    def _state(self) -> str:
        return self.session.state if self.session else "idle"

    def status(self) -> dict:
        """The status message (schema status)."""
        now = self._now()
        with self._lock:
            snap = self.session.snapshot() if self.session else {"state": "idle", "session_id": None, "presses": {}, "rejections": []}
            guidance = self.session.guidance() if self.session else {"next": "", "hints": []}
            device = dict(self._device)
            est = self.last_base_pose
        try:
            # The reader's counters walk its ring buffer: refreshed at most every 0.5 s, not per status.
            if self._reader is not None and now - self._device_stats[0] >= 500_000_000:
                self._device_stats = (now, dict(self._reader.stats()))
            device["stats"] = self._device_stats[1]
            device["connected"] = bool(getattr(self._reader, "connected", device["connected"]))
            if not device["connected"] and device["stats"].get("last_error"):
                device["reason"] = str(device["stats"]["last_error"])   # why it cannot be opened
            device_health.apply(device, self._reader)
        except Exception:
            device["stats"] = {}
        recording = self.recording.status()
        return {
            "t_ns": now,
            "unix_time_ns": self._unix(now),
            "station": self.cfg.station,
            "software_version": __version__,
            "method": self.cfg.session.method,
            "state": snap["state"],
            "session_id": snap["session_id"],
            "calibrated": self.calibration is not None,
            "device": device,
            "streams": {"hmd": self.hmd.stats(now), "fingertip": self.fingertip.stats(now),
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
            "recording": recording,
            "zenoh": self.zenoh_security,
            "internal_errors": self.internal_errors,
            "last_error": self.last_error,
            **self._life_status(),
        }

    def _publish_status(self) -> None:
        msg = self.status()
        self._pubs["status"].put(payloads.encode(msg))
        self._record("/status", msg, msg["t_ns"])

    # ------------------------------------------------------------------ recording
    def _metadata(self) -> dict:
        return {
            "config": self.cfg.to_dict(),
            "software_version": __version__,
            "model_sha256": self.model_sha256 or "",
            "station": self.cfg.station,
            "host": socket.gethostname(),
            "method": self.cfg.session.method,
            "session_id": self.session.session_id if self.session else "",
            "world_convention_recorded": "internal",
            "world_convention_published": self.cfg.xr.world_convention,
            "frame_contract": FRAME_CONTRACT_VERSION,
            # MCAP log times in Unix-epoch ns (Foxglove shows dates); payload stamps stay monotonic
            "log_time_clock": "Unix epoch ns = host CLOCK_MONOTONIC ns + log_time_offset_ns",
            "log_time_offset_ns": self._wall_offset,
            "wall_minus_monotonic_ns": self._wall_offset,
        }

    def _open_recording(self) -> None:
        sid = self.session.session_id
        self._malformed_recorded = 0
        self.recording.open(Path(self.cfg.recording.dir) / f"{self.cfg.station}-{sid}.mcap", self._metadata())

    def _close_recording(self, reason: str) -> None:
        self.recording.close(reason)

    def _record(self, topic: str, msg, t_ns: int) -> None:
        self.recording.log(topic, msg, t_ns)

    def _record_pose(self, topic: str, pose: Pose, parent: str, child: str, t_ns: int) -> None:
        self.recording.pose(topic, pose, FRAMES[parent], FRAMES[child], t_ns)


def _sample_json(ws: WorldSample) -> dict:
    return ws.to_json()


_PREROLL_TOPICS = frozenset({"/stylus/state", "/stylus/button", "/device/connection", "/xr/hmd", "/xr/fingertip",
                             "/xr/ground_truth", "/sim/truth", "/xr/malformed"})
