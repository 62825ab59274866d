"""The daemon process: the station core (``station.StationCore``) wrapped with threads, zenoh and
the session recording.

Threads: the device reader calls ``_on_device`` for every StylusState / ButtonEdge / ButtonEvent
/ ConnectionEvent; zenoh calls the stream callbacks (``xr_input``) and the queryables
(``queries``); one worker thread owns the station core's session side: it parses the streams,
runs presses, commands and the lifecycle's check presses, speculates (``speculation``), and
applies the core's outputs (``session_outputs``) and the status (``status_report``). Nothing a
peer sends can stop it: every callback catches everything, malformed payloads are counted per
reason and key and shown in status, and a failing recorder only turns into a status line.

Zenoh keys (docs/zenoh-api.md), prefix ``hapticalign/<station>``: in ``xr/hmd``, ``xr/fingertip``
(and, recorded only, ``xr/ground_truth``, ``sim/truth``); out ``base_pose`` (+ queryable),
``status`` (+ queryable), ``stylus``; queryable ``cmd/<start|cancel|finish|reset>``; liveliness
token ``alive``. Every sample carries encoding application/json.
"""
from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import zenoh

from hapticalign.core import StylusState
from hapticalign.daemon import device_health, payloads
from hapticalign.daemon.calibration_life import CurrentCalibration
from hapticalign.daemon.config import DaemonConfig
from hapticalign.daemon.foxglove_live import LiveView
from hapticalign.daemon.heap import HeapTrimmer
from hapticalign.daemon.queries import QueryMixin
from hapticalign.daemon.recording_pipe import RecordingPipe
from hapticalign.daemon.service_lifecycle import LifecycleMixin
from hapticalign.daemon.session_outputs import SessionOutputsMixin
from hapticalign.daemon.speculation import EstimateMemo, Speculator
from hapticalign.daemon.station import StationCore
from hapticalign.daemon.status_report import StatusMixin
from hapticalign.daemon.xr_input import XrInputMixin
from hapticalign.zenoh_config import UNAUTHENTICATED_WARNING, build_config, security, zenoh_words
from hapticalign.drivers.events import ButtonEdge
from hapticalign.drivers.decoded_state import fill_quats, rotation_cm
from hapticalign.errors import ConfigError, HapticAlignError
from hapticalign.models.estimators import TRACKER_METHODS, get_estimator
from hapticalign.recording.topics import (PREROLL_TOPICS, TOPICS, XR_TOPICS, LazyPose, button_json, connection_json,
                                         sample_json, state_json, state_quat)
from hapticalign.threads import named_thread

log = logging.getLogger("hapticalign.daemon")

STYLUS_POSE_RECORD_HZ = 50.0
MIN_STATUS_GAP_NS = 50_000_000
# The worker's longest sleep: also how long stream payloads wait to be parsed, at most, so a press
# finds few of them still to parse (the systemd watchdog's pulse comes at least this often too).
WORKER_IDLE_S = 0.05
# The device reader thread's nice value: ahead of zenoh's, the worker's and any local flooder's.
READER_NICE = -10
LIVE_TOPICS = {**TOPICS, **{f"/pose/{f}": "foxglove.PoseInFrame" for f in ("base", "stylus", "hmd", "fingertip")},
               "/tf": "foxglove.FrameTransform"}


@dataclass
class _Job:
    kind: str                     # "speculate", "button", "command", "wake"
    payload: object = None
    source: str = ""
    done: threading.Event = field(default_factory=threading.Event)
    reply: dict | None = None
    args: dict | None = None      # a command's parsed payload


# Queued by the stream callbacks while a press is pending, so the worker looks at it at once.
_WAKE = _Job("wake")


class Daemon(LifecycleMixin, XrInputMixin, QueryMixin, StatusMixin, SessionOutputsMixin):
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
        self.model_sha256: str | None = None

        self._lock = threading.RLock()          # session, calibration, status fields
        self.memo: EstimateMemo | None = None   # the estimator, with one speculative answer kept aside
        self.core = StationCore(cfg, lambda presses: self.memo(presses), check_press=self._life_check_press)
        self.speculator = Speculator(self.core, None, self._lock, cfg.capture.speculate_wait_ms)
        self._jobs: queue.Queue[_Job] = queue.Queue()
        self.heap = HeapTrimmer()
        self._stop = threading.Event()
        self._stopped = False
        self._started = False
        self._status_dirty = threading.Event()
        self._worker: threading.Thread | None = None
        # Stamped on every turn of the worker loop (at most ~WORKER_IDLE_S apart): the systemd watchdog's pulse.
        self.heartbeat_ns: int = time.monotonic_ns()

        self.current = CurrentCalibration()   # replaced only by _set_current
        self._device = {"connected": False, "url": cfg.device.url, "reason": "not started"}
        self._device_stats: tuple[int, dict] = (-(10**18), {})
        self._next_stylus_pub = 0
        self._last_stylus_rec = 0
        self.last_error: str | None = None
        self.internal_errors = 0
        self.stylus_states = 0
        self.stylus_published = 0
        self.button_events = 0

        # [foxglove] listen: every recorded message also goes to a live foxglove-sdk server
        self.live = LiveView(cfg.foxglove.listen, name=f"hapticalign {cfg.station}") if cfg.foxglove.listen else None
        if self.live is not None:
            recorder_factory = self.live.wrap(recorder_factory)
        self.recording = RecordingPipe(
            schemas=dict(TOPICS), preroll_topics=PREROLL_TOPICS, pre_roll_s=cfg.recording.pre_roll_s,
            flush_interval_s=cfg.recording.flush_interval_s, enabled=cfg.recording.enabled, factory=recorder_factory,
            prepare={"/stylus/state": fill_quats, **{t: payloads.fill_world_quats for t in XR_TOPICS}},
            encoders={"/stylus/state": state_json, **{t: sample_json for t in XR_TOPICS}})

        self._zs = None
        self.zenoh_security: dict | None = None   # zenoh_config.security(): how peers are admitted
        self._pubs: dict[str, object] = {}
        self._decls: list = []
        self._xr_init()
        self._life_init()

    # the station core's parts, as the lifecycle, the status and tests read them
    session = property(lambda self: self.core.session)
    capturer = property(lambda self: self.core.capturer)
    hmd = property(lambda self: self.core.hmd)
    fingertip = property(lambda self: self.core.fingertip)
    stylus = property(lambda self: self.core.stylus)

    # ------------------------------------------------------------------ life cycle
    def start(self) -> "Daemon":
        if self._started:
            return self
        if self.live is not None:
            self.live.start(LIVE_TOPICS)
        if self._estimator is None:
            method = self.cfg.session.method
            self._estimator = get_estimator(method, **({"tracker": self.cfg.session.tracker}
                                                       if method in TRACKER_METHODS else {}))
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
            raise ConfigError(f"zenoh: cannot open a session with this configuration: {zenoh_words(exc)}") from None
        zs, p = self._zs, self.prefix
        for name in ("base_pose", "status", "stylus"):
            self._pubs[name] = zs.declare_publisher(f"{p}/{name}", encoding=payloads.JSON_ENCODING)
        self.memo = self.speculator.memo = EstimateMemo(self._estimator.estimate)
        self._session_est = self._estimator
        self._life_start()   # before the queryables: the first status already says what was restored
        self._decls += [
            zs.declare_subscriber(f"{p}/xr/hmd", self._on_hmd),
            zs.declare_subscriber(f"{p}/xr/fingertip", self._on_fingertip),
            zs.declare_subscriber(f"{p}/xr/ground_truth", lambda s: self._take(s, "/xr/ground_truth")),
            zs.declare_subscriber(f"{p}/sim/truth", lambda s: self._take(s, "/sim/truth")),
            zs.declare_queryable(f"{p}/base_pose", self._on_query_base_pose),
            zs.declare_queryable(f"{p}/status", self._on_query_status),
            zs.declare_queryable(f"{p}/cmd/*", self._on_query_cmd),
        ]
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
        for d in [*reversed(self._decls), *self._pubs.values()]:
            try:
                d.undeclare()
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

    # ------------------------------------------------------------------ device side (reader thread)
    def _on_device(self, event) -> None:
        try:
            if isinstance(event, StylusState):
                self._on_state(event)
            elif isinstance(event, ButtonEdge):
                trigger = self.core.on_edge(event.button, event.pressed, event.device_time_ns, event.host_time_ns, event.state)
                cap = self.cfg.capture
                if trigger is not None and cap.speculate and cap.align == "before":
                    self._jobs.put(_Job("speculate", trigger))
            elif hasattr(event, "button"):
                self._on_button(event)
            elif hasattr(event, "connected"):
                self._on_connection(event)
        except Exception as exc:  # the reader thread must never die on us
            self._internal_error("device event", exc)

    def _on_state(self, s: StylusState) -> None:
        t = self.core.on_state(s)
        self.stylus_states += 1
        self._record("/stylus/state", s, t)
        if t - self._last_stylus_rec >= 1e9 / STYLUS_POSE_RECORD_HZ:
            self._last_stylus_rec = t
            self._record_pose("/pose/stylus", LazyPose(s, state_quat), "device", "stylus", t)
        proj = self.current.projector
        if proj is not None and t >= self._next_stylus_pub:
            # Due times on a fixed grid: the average rate is the configured one whatever the device rate.
            period = int(1e9 / self.cfg.publish.stylus_rate_hz)
            self._next_stylus_pub += period
            if self._next_stylus_pub <= t:
                self._next_stylus_pub = t + period
            R_D_P = np.array(rotation_cm(s), dtype=float).reshape(3, 3, order="F")
            msg = proj.project_matrix(s.position, R_D_P, host_time_ns=t,
                                      device_time_ns=int(s.device_time_ns), buttons=int(s.buttons))
            self._pubs["stylus"].put(payloads.encode(msg))
            self.stylus_published += 1

    def _on_button(self, ev) -> None:
        self.button_events += 1
        t = self.core.button_time(ev.device_time_ns, ev.host_time_ns)
        self._record("/stylus/button", button_json(ev, t), t)
        if ev.button in (1, 2):
            self._jobs.put(_Job("button", (int(ev.button), bool(ev.pressed), t, int(ev.device_time_ns), getattr(ev, "state", None)),
                                source=f"button {ev.button}"))

    def _on_connection(self, ev) -> None:
        self.core.on_connection(bool(ev.connected))
        with self._lock:
            self._device = {"connected": bool(ev.connected), "url": str(getattr(ev, "url", self.cfg.device.url)),
                            "reason": str(getattr(ev, "reason", ""))}
        t = int(getattr(ev, "host_time_ns", self._now()))
        self._record("/device/connection", connection_json(ev.connected, self._device["url"], self._device["reason"], t), t)
        log.info("device %s: %s", "connected" if ev.connected else "gone", self._device["reason"])
        self._status_dirty.set()

    # ------------------------------------------------------------------ the worker
    def _submit(self, kind: str, payload, *, source: str = "", args: dict | None = None) -> _Job:
        job = _Job(kind, payload, source=source, args=args)
        self._jobs.put(job)
        return job

    def _wake(self) -> None:
        self._jobs.put(_WAKE)

    def _run_job(self, job: _Job) -> None:
        now = self._now()
        if job.kind == "speculate":
            self.speculator.edge(job.payload, now)
        elif job.kind == "button":
            button, pressed, t, device_ns, state = job.payload
            if button == 1 and pressed:
                self.speculator.confirmed(device_ns)   # confirmed before its speculative capture was ready
            with self._lock:
                outputs = self.core.on_button(button, pressed, t, device_ns, state, now)
            self._apply(outputs)
        elif job.kind == "command":
            with self._lock:
                job.reply, outputs = self.core.command(str(job.payload), job.source, job.args, now)
            self._apply(outputs)
        job.done.set()

    def _advance(self, force: bool = False) -> None:
        with self._lock:
            outputs = self.core.advance(self._now(), force=force)
        self._apply(outputs)

    def _work(self) -> None:
        last_status = 0
        interval = int(self.cfg.publish.status_interval_s * 1e9)
        stalled = False
        while not self._stop.is_set():
            self.heartbeat_ns = self._now()
            if device_health.is_stalled(self._reader) != stalled:
                stalled = not stalled
                self._status_dirty.set()   # a hung device shows at once, not at the next interval
            waiting = self.core.pending[0] if self.core.pending else self.speculator.waiting
            timeout = self._pending_wait_s(waiting) if waiting is not None else WORKER_IDLE_S
            if waiting is not None and not self.core.pending:
                timeout = self.speculator.wait_s(timeout, self._now())
            try:
                job = self._jobs.get(timeout=timeout)
            except queue.Empty:
                job = None
            try:
                self._drain_inbox()
                if job is not None and job is not _WAKE:
                    self._run_job(job)
                self._advance()
                self._life_process_checks()
                self.speculator.process(self._now())
                self.heap.maybe_trim(idle=not self._inbox and not self.core.pending)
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
            self._advance(force=True)
            self._life_process_checks(force=True)
        except Exception as exc:
            self._internal_error("worker shutdown", exc)

    def _pending_wait_s(self, trig) -> float:
        """How long the worker may sleep with a press ``trig`` pending (s).

        HMD / fingertip samples wake it themselves (``_WAKE``); the stylus does not, so until the
        speed window's end it sleeps up to that time, then polls every 0.5 ms for the state that
        closes it (it comes within a device read, ~1 ms), every 2 ms once that state is over 5 ms
        late (a stalled reader: faster polls would only take the GIL from it). At most 50 ms: the
        heartbeat.
        """
        now = self._now()
        newest = self.core.stylus.newest_host_ns()
        due = self.core.capturer.stylus_due_ns(trig)
        if newest is None or newest < due:
            wait_ns = due - now if now < due else (500_000 if now - due < 5_000_000 else 2_000_000)
        else:
            wait_ns = self.core.capturer.deadline_ns(trig) - now
        return min(0.05, max(0.0005, wait_ns / 1e9))

    def _status_note(self, text: str) -> None:
        with self._lock:
            self.last_error = text
        log.info("%s", text)

    def _internal_error(self, where: str, exc: BaseException) -> None:
        self.internal_errors += 1
        self.last_error = f"{where}: {type(exc).__name__}: {exc}"
        log.warning("internal error in %s: %s", where, exc, exc_info=not isinstance(exc, HapticAlignError))
