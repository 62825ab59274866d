"""The daemon process: the station core (``station.StationCore``) wrapped with threads, zenoh and
the session recording. ``Daemon`` is the composition root: it builds each part with the parts it
needs, explicitly, and owns the threads.

Parts: the device side (``device_input.DeviceInput``, the reader's listener), the XR streams'
inbox (``xr_input.XrInput``), the queryables (``queries.Queryables``), the current calibration and
its life (``service_lifecycle.CalibrationKeeper``), the status (``status_report.StatusReport``),
one handler per output of the core (``session_outputs``), the speculative estimates
(``speculation``), the recorder (``recording_pipe.RecordingPipe``), and the small shared parts in
``shell`` (clock, status notes).

Threads: the device reader calls the device side for every StylusState / ButtonEdge / ButtonEvent
/ ConnectionEvent; zenoh calls the stream callbacks and the queryables; one worker thread owns the
station core's session side: it parses the streams, runs presses, commands and the keeper's check
presses, speculates, and applies the core's outputs and the status. Nothing a peer sends can stop
it: every callback catches everything, malformed payloads are counted per reason and key and shown
in status, and a failing recorder only turns into a status line.

Zenoh keys (docs/zenoh-api.md), prefix ``hapticalign/<station>``: in ``xr/hmd``, ``xr/fingertip``
(and, recorded only, ``xr/ground_truth``, ``sim/truth``); out ``base_pose`` (+ queryable),
``status`` (+ queryable), ``stylus``; queryable ``cmd/<start|cancel|finish|reset>``; liveliness
token ``alive``. Every sample carries encoding application/json.
"""
from __future__ import annotations

import logging
import queue
import threading

import zenoh

from hapticalign.daemon.core import device_health
from hapticalign.daemon.wire import payloads
from hapticalign.daemon.service import outputs
from hapticalign.daemon.calibration.life import CalibrationLife
from hapticalign.daemon.wire.config import DaemonConfig
from hapticalign.daemon.service.device_input import DeviceInput
from hapticalign.daemon.service.foxglove_live import LiveView
from hapticalign.daemon.service.heap import HeapTrimmer
from hapticalign.daemon.service.queries import Queryables
from hapticalign.daemon.service.recording_pipe import RecordingPipe
from hapticalign.daemon.calibration.keeper import CalibrationKeeper, state_dir
from hapticalign.daemon.service.shell import HostClock, Job, StatusNotes
from hapticalign.daemon.core.speculation import EstimateMemo, Speculator
from hapticalign.daemon.core.station import (Captured, CheckCaptured, CheckPress, CommandDone, Note, Published, Reset,
                                        SessionEnded, SessionOpened, StationCore)
from hapticalign.daemon.service.status_report import StatusReport
from hapticalign.daemon.service.xr_input import XrInput
from hapticalign.zenoh_config import UNAUTHENTICATED_WARNING, build_config, security, zenoh_words
from hapticalign.drivers.decoded_state import fill_quats
from hapticalign.errors import ConfigError
from hapticalign.models.estimators import TRACKER_METHODS, get_estimator
from hapticalign.recording.topics import PREROLL_TOPICS, TOPICS, XR_TOPICS, sample_json, state_json
from hapticalign.threads import named_thread

log = logging.getLogger("hapticalign.daemon")

MIN_STATUS_GAP_NS = 50_000_000
# The worker's longest sleep: also how long stream payloads wait to be parsed, at most, so a press
# finds few of them still to parse (the systemd watchdog's pulse comes at least this often too).
WORKER_IDLE_S = 0.05
# The device reader thread's nice value: ahead of zenoh's, the worker's and any local flooder's.
READER_NICE = -10
LIVE_TOPICS = {**TOPICS, **{f"/pose/{f}": "foxglove.PoseInFrame" for f in ("base", "stylus", "hmd", "fingertip")},
               "/tf": "foxglove.FrameTransform"}


# Queued by the stream callbacks while a press is pending, so the worker looks at it at once.
_WAKE = Job("wake")


def configured_estimator(cfg: DaemonConfig):
    """The estimator ``session.method`` names (with ``session.tracker`` where it takes one)."""
    method = cfg.session.method
    return get_estimator(method, **({"tracker": cfg.session.tracker} if method in TRACKER_METHODS else {}))


def model_sha256_of(estimator) -> str | None:
    card = getattr(estimator, "card", None)
    return getattr(estimator, "model_sha256", None) or (card.get("sha256") if isinstance(card, dict) else None)


class Daemon:
    """One station's daemon. ``start()`` brings everything up; ``stop()`` (idempotent) finishes cleanly.

    ``reader`` (anything with ``add_listener/start/stop/connected/stats``) and ``estimator``
    (``.estimate(presses)``) may be injected; by default they come from hapticalign.drivers and
    hapticalign.models.estimators per the configuration. ``zenoh_conf`` replaces the configured
    zenoh configuration, ``recorder_factory`` the recording's writer.
    """

    def __init__(self, cfg: DaemonConfig, *, reader=None, estimator=None, zenoh_conf=None, recorder_factory=None):
        self.cfg = cfg
        self.prefix = cfg.prefix
        self.clock = HostClock()
        self._reader = reader
        self._zconf = zenoh_conf
        self.estimator = estimator if estimator is not None else configured_estimator(cfg)
        self.model_sha256 = model_sha256_of(self.estimator)

        self._lock = threading.RLock()          # session, calibration, status fields
        self.notes = StatusNotes(self._lock)
        self._jobs: queue.Queue[Job] = queue.Queue()
        self.heap = HeapTrimmer()
        self._stop = threading.Event()
        self._stopped = False
        self._started = False
        self._worker: threading.Thread | None = None
        # Stamped on every turn of the worker loop (at most ~WORKER_IDLE_S apart): the systemd watchdog's pulse.
        self.heartbeat_ns: int = self.clock.now()
        self._zs = None
        self._pubs: dict[str, object] = {}
        self._decls: list = []

        # [foxglove] listen: every recorded message also goes to a live foxglove-sdk server
        self.live = LiveView(cfg.foxglove.listen, name=f"hapticalign {cfg.station}") if cfg.foxglove.listen else None
        if self.live is not None:
            recorder_factory = self.live.wrap(recorder_factory)
        self.recording = RecordingPipe(
            schemas=dict(TOPICS), preroll_topics=PREROLL_TOPICS, pre_roll_s=cfg.recording.pre_roll_s,
            flush_interval_s=cfg.recording.flush_interval_s, enabled=cfg.recording.enabled, factory=recorder_factory,
            prepare={"/stylus/state": fill_quats, **{t: payloads.fill_world_quats for t in XR_TOPICS}},
            encoders={"/stylus/state": state_json, **{t: sample_json for t in XR_TOPICS}})

        self.memo = EstimateMemo(self.estimator.estimate)   # the estimator, with one speculative answer kept aside
        self.core = StationCore(cfg, self.memo)
        self.speculator = Speculator(self.core, self.memo, self._lock, cfg.capture.speculate_wait_ms)
        self.life = CalibrationLife(state_dir(cfg), cfg.station)
        self.keeper = CalibrationKeeper(
            cfg, life=self.life, estimator=self.estimator, memo=self.memo, core=self.core, recording=self.recording,
            publish_base_pose=self._publish_base_pose, clock=self.clock, notes=self.notes, lock=self._lock,
            model_sha256=self.model_sha256)
        self.device = DeviceInput(cfg, core=self.core, keeper=self.keeper, recording=self.recording, clock=self.clock,
                                  notes=self.notes, lock=self._lock, jobs=self._jobs)
        self.xr = XrInput(cfg, core=self.core, recording=self.recording, clock=self.clock, notes=self.notes, heap=self.heap,
                          hmd_world=self.keeper.hmd_world, wake=self._wake,
                          press_waiting=lambda: self.speculator.waiting is not None)
        self.zenoh_security: dict | None = None   # zenoh_config.security(): how peers are admitted, once started
        self.report = StatusReport(cfg, clock=self.clock, lock=self._lock, core=self.core, device=self.device, xr=self.xr,
                                   keeper=self.keeper, memo=self.memo, recording=self.recording, heap=self.heap,
                                   notes=self.notes, pubs=self._pubs, zenoh_security=None)
        self.queries = Queryables(cfg, keeper=self.keeper, status=self.report.status, submit=self._submit_command,
                                  state=lambda: self.core.session.state, malformed=self.xr.malformed, notes=self.notes)
        self.outputs = outputs.Outputs({
            Captured: outputs.record_captured(self.recording, self.clock),
            Published: outputs.PosePublisher(cfg, session=self.core.session, keeper=self.keeper, pubs=self._pubs,
                                             recording=self.recording, clock=self.clock, memo=self.memo, lock=self._lock,
                                             estimator=self.estimator, notes=self.notes, model_sha256=self.model_sha256),
            CommandDone: outputs.record_command(self.recording),
            SessionOpened: outputs.SessionOpener(cfg, session=self.core.session, keeper=self.keeper, recording=self.recording,
                                                 clock=self.clock, xr=self.xr, model_sha256=self.model_sha256),
            SessionEnded: outputs.end_session(self.recording, self.report.publish),
            Note: outputs.take_note(self.notes),
            Reset: outputs.forget(self.keeper),
            CheckPress: self.keeper.check_press_taken,
            CheckCaptured: self.keeper.check_captured,
        }, self.notes)

    def status(self) -> dict:
        """The status message (schema status)."""
        return self.report.status()

    # ------------------------------------------------------------------ life cycle
    def start(self) -> "Daemon":
        if self._started:
            return self
        if self.live is not None:
            self.live.start(LIVE_TOPICS)
        if self._reader is None:
            if not self.cfg.device.url:
                raise ConfigError("device.url: not set; give --device URL or [device] url in the config file")
            self._reader = self.cfg.device.make_reader()
        self.device.reader = self._reader
        # No zenoh SHM: the daemon's inputs are small, and a local peer's large (or oversize, refused)
        # payloads would otherwise map that peer's 16 MiB pool into the daemon (docs/service.md, soak).
        conf = self._zconf if self._zconf is not None else build_config(
            self.cfg.zenoh.config_file or None, self.cfg.zenoh.connect, self.cfg.zenoh.listen, self.cfg.zenoh.mode,
            shared_memory=False)
        self.zenoh_security = self.report.zenoh_security = security(conf)
        if not self.zenoh_security["authenticated"]:
            log.warning(UNAUTHENTICATED_WARNING)
        try:
            self._zs = zenoh.open(conf)
        except Exception as exc:
            raise ConfigError(f"zenoh: cannot open a session with this configuration: {zenoh_words(exc)}") from None
        zs, p = self._zs, self.prefix
        for name in ("base_pose", "status", "stylus"):
            self._pubs[name] = zs.declare_publisher(f"{p}/{name}", encoding=payloads.JSON_ENCODING)
        self.device.stylus_pub = self._pubs["stylus"]
        self.keeper.restore()   # before the queryables: the first status already says what was restored
        self._decls += [
            zs.declare_subscriber(f"{p}/xr/hmd", self.xr.on_hmd),
            zs.declare_subscriber(f"{p}/xr/fingertip", self.xr.on_fingertip),
            zs.declare_subscriber(f"{p}/xr/ground_truth", lambda s: self.xr.take(s, "/xr/ground_truth")),
            zs.declare_subscriber(f"{p}/sim/truth", lambda s: self.xr.take(s, "/sim/truth")),
            zs.declare_queryable(f"{p}/base_pose", self.queries.on_base_pose),
            zs.declare_queryable(f"{p}/status", self.queries.on_status),
            zs.declare_queryable(f"{p}/cmd/*", self.queries.on_cmd),
        ]
        if hasattr(self._reader, "report_edges"):
            self._reader.report_edges = True
        if hasattr(self._reader, "nice"):
            self._reader.nice = READER_NICE   # where the unit allows it (docs/service.md: LimitNICE)
        self._worker = named_thread(self._work, "hapticalign-worker", "ha-worker")
        self._worker.start()
        self._reader.add_listener(self.device.on_event)
        self._reader.start()
        self._decls.append(zs.liveliness().declare_token(f"{p}/alive"))
        self._started = True
        self.notes.dirty.set()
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
                self.report.publish()   # the last word, on zenoh and in the file
            except Exception as exc:
                self.notes.internal_error("final status", exc)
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

    def _publish_base_pose(self, msg: dict) -> None:
        """The keeper's own base_pose messages (a restored, refined or withdrawn calibration): out and recorded."""
        self._pubs["base_pose"].put(payloads.encode(msg))
        self.recording.log("/base_pose", msg, msg["t_ns"])

    # ------------------------------------------------------------------ the worker
    def _submit_command(self, name: str, args: dict | None) -> Job:
        job = Job("command", name, source="zenoh", args=args)
        self._jobs.put(job)
        return job

    def _wake(self) -> None:
        self._jobs.put(_WAKE)

    def _run_job(self, job: Job) -> None:
        now = self.clock.now()
        if job.kind == "speculate":
            self.speculator.edge(job.payload, now)
        elif job.kind == "button":
            button, pressed, t, device_ns, state = job.payload
            if button == 1 and pressed:
                self.speculator.confirmed(device_ns)   # confirmed before its speculative capture was ready
            with self._lock:
                checks = button == 1 and pressed and self.keeper.takes_check_presses()
                outputs = self.core.on_button(button, pressed, t, device_ns, state, now, check_presses=checks)
            self.outputs.apply(outputs)
        elif job.kind == "command":
            with self._lock:
                job.reply, outputs = self.core.command(str(job.payload), job.source, job.args, now)
            self.outputs.apply(outputs)
        job.done.set()

    def _advance(self, force: bool = False) -> None:
        with self._lock:
            outputs = self.core.advance(self.clock.now(), force=force)
        if outputs:
            self.outputs.apply(outputs)

    def _work(self) -> None:
        last_status = 0
        interval = int(self.cfg.publish.status_interval_s * 1e9)
        stalled = False
        while not self._stop.is_set():
            self.heartbeat_ns = self.clock.now()
            if device_health.is_stalled(self._reader) != stalled:
                stalled = not stalled
                self.notes.dirty.set()   # a hung device shows at once, not at the next interval
            waiting = self.core.pending[0] if self.core.pending else self.speculator.waiting
            timeout = self._pending_wait_s(waiting) if waiting is not None else WORKER_IDLE_S
            if waiting is not None and not self.core.pending:
                timeout = self.speculator.wait_s(timeout, self.clock.now())
            try:
                job = self._jobs.get(timeout=timeout)
            except queue.Empty:
                job = None
            try:
                self.xr.drain()
                if job is not None and job is not _WAKE:
                    self._run_job(job)
                self._advance()
                self.speculator.process(self.clock.now())
                self.heap.maybe_trim(idle=not self.xr.inbox and not self.core.pending)
                now = self.clock.now()
                # On change, but at most every MIN_STATUS_GAP_NS: a flood of bad payloads marks it dirty each time.
                if (self.notes.dirty.is_set() and now - last_status >= MIN_STATUS_GAP_NS) or now - last_status >= interval:
                    self.notes.dirty.clear()
                    last_status = now
                    self.report.publish()
            except Exception as exc:
                self.notes.internal_error("worker", exc)
                if job is not None and not job.done.is_set():
                    job.reply = {"ok": False, "command": str(job.payload), "state": self.core.session.state, "error": f"internal error: {exc}"}
                    job.done.set()
        # Presses whose samples never came are judged on what is there, so none is lost silently.
        try:
            self.xr.drain(limit=len(self.xr.inbox))
            self._advance(force=True)
        except Exception as exc:
            self.notes.internal_error("worker shutdown", exc)

    def _pending_wait_s(self, trig) -> float:
        """How long the worker may sleep with a press ``trig`` pending (s).

        HMD / fingertip samples wake it themselves (``_WAKE``); the stylus does not, so until the
        speed window's end it sleeps up to that time, then polls every 0.5 ms for the state that
        closes it (it comes within a device read, ~1 ms), every 2 ms once that state is over 5 ms
        late (a stalled reader: faster polls would only take the GIL from it). At most 50 ms: the
        heartbeat.
        """
        now = self.clock.now()
        newest = self.core.stylus.newest_host_ns()
        due = self.core.capturer.stylus_due_ns(trig)
        if newest is None or newest < due:
            wait_ns = due - now if now < due else (500_000 if now - due < 5_000_000 else 2_000_000)
        else:
            wait_ns = self.core.capturer.deadline_ns(trig) - now
        return min(0.05, max(0.0005, wait_ns / 1e9))
