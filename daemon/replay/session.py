"""Offline replay of a recorded calibration session through the daemon's own station core.

A session file (``hapticalign.recording``; the daemon's MCAP) holds the raw streams — stylus
states, button events, HMD and fingertip samples, device connection events, zenoh commands — and
what the daemon decided: one ``/capture`` per press (accepted or rejected and why) and every
``/base_pose`` it published. ``replay`` feeds the raw streams, in log-time order (host monotonic
ns, the daemon's arrival clock), into ``station.StationCore``: the very rules the daemon runs
(see that module for them), with the recorded press times and the state of each press's device
sample; recorded zenoh commands run at their log time; a press whose wait ran out before a
message is judged without it; at the end of the file pending presses are judged on what is
there (as at daemon stop).

It then re-estimates (the recorded method, or another one) and compares with the recording: per
press accepted/rejected and the reason, and the final pose. **Tolerance** (``Tolerance``): the
decisions must be identical; the final pose must agree within 0.1 mm and 0.01° (replay uses the
recorded samples bit for bit, so a deterministic estimator reproduces the pose to ~1e-9 m; the
slack only absorbs float summation order). ``ReplayReport.ok`` is False beyond that.

Frames and units: poses are T_W_D in internal {W} (metres, quaternion x, y, z, w); the recorded
base_pose messages, published in the station's world convention, are converted back under the
frame contract they carry (``recorded_base_pose``: v2 ``payloads.pose_from_message``, or v1).
"""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from hapticalign.core import Estimate, StylusState
from hapticalign.daemon.core.capture import CaptureResult
from hapticalign.daemon.wire.config import DaemonConfig, apply_overrides, check
from hapticalign.daemon.replay.report import PressOutcome, ReplayReport, Tolerance, estimate_json
from hapticalign.daemon.core.station import Captured, CommandDone, Published, StationCore
from hapticalign.errors import ConfigError, RecordingError
from hapticalign.models.estimators import TRACKER_METHODS, get_estimator
from hapticalign.recording.reader import Recording, read_recording
from hapticalign.recording.topics import sample_from_json, state_from_json

log = logging.getLogger(__name__)

# The topics replay needs from a calibration session, and the ones it only compares against.
RAW_TOPICS = ("/stylus/state", "/stylus/button", "/xr/hmd", "/xr/fingertip")
_STREAM_TOPICS = frozenset(RAW_TOPICS)
CONFIG_SOURCES = ("recorded", "current")


def load_session(path: str | Path) -> Recording:
    """Read a session file; RecordingError naming what is wrong when it is not a usable calibration session.

    A truncated file (a killed daemon) is read up to its last complete record, with a warning
    (``Recording.warnings``); a corrupt or foreign file raises.
    """
    rec = read_recording(path, allow_truncated=True, require_session=True)
    meta = rec.session
    if meta.get("mode") == "collect":
        raise RecordingError(f"{rec.path}: a collect-mode recording (training data), not a calibration session; "
                             "use `hapticalign dataset build --recordings` on it")
    if meta.get("mode") == "check":
        raise RecordingError(f"{rec.path}: a check-press recording (the drift watch's presses after calibration "
                             f"{meta.get('session_id')!r}), not a calibration session; replay it with its session: "
                             "`hapticalign replay SESSION.mcap --checks FILE...` or `hapticalign replay RECORD_DIR`")
    if not isinstance(meta.get("config"), dict):
        raise RecordingError(f"{rec.path}: session metadata has no daemon configuration ('config'); not a daemon session")
    missing = [t for t in RAW_TOPICS if rec.count(t) == 0]
    if missing and rec.complete:
        raise RecordingError(f"{rec.path}: no {', '.join(missing)} messages; replay needs the raw stylus and XR streams")
    if missing:
        rec.warnings.append(f"{rec.path}: nothing readable on {', '.join(missing)} before the cut")
    return rec


# Settings added after recordings existed whose default differs from what their absence meant:
# a recording without the key was made by a daemon that behaved like this value.
ABSENT_MEANS = {"capture": {"align": "centred"}}


def config_from_recording(rec: Recording, source: str = "recorded") -> tuple[DaemonConfig, list[str]]:
    """The configuration to replay with: the recorded one, or this version's built-in defaults.

    Keys the recording has but this version does not know are skipped with a warning (a newer
    or older daemon wrote it); a recorded value this version refuses raises ConfigError.
    """
    if source not in CONFIG_SOURCES:
        raise ConfigError(f"config source {source!r} is not one of {', '.join(CONFIG_SOURCES)}")
    cfg = DaemonConfig()
    notes: list[str] = []
    if source == "current":
        return check(cfg), notes
    recorded = rec.session.get("config") or {}
    for section, values in ABSENT_MEANS.items():
        for key, value in values.items():
            if isinstance(recorded.get(section), dict) and key not in recorded[section]:
                apply_overrides(cfg, {section: {key: value}}, source="absent from an older recording")
    known = cfg.to_dict()
    for section, values in recorded.items():
        if section not in known:
            notes.append(f"recorded setting {section!r} unknown to this version; ignored")
            continue
        if not isinstance(values, dict):
            apply_overrides(cfg, {section: values}, source=f"{rec.path} metadata")
            continue
        for key, value in values.items():
            if key not in known[section]:
                notes.append(f"recorded setting {section}.{key} unknown to this version; ignored")
                continue
            apply_overrides(cfg, {section: {key: value}}, source=f"{rec.path} metadata")
    return check(cfg), notes


# ---------------------------------------------------------------------------------- decoding


def _press_json(result: CaptureResult) -> dict | None:
    p = result.press
    if p is None:
        return None
    return {"fingertip_W": np.asarray(p.fingertip_position).tolist(), "hmd_W": np.asarray(p.hmd_position).tolist(),
            "pen_position_D": np.asarray(p.pen_position).tolist(), "pen_orientation_D": p.pen_orientation.as_quat().tolist()}


# ---------------------------------------------------------------------------------- the replay


class _Replayer:
    """The station core driven by recorded messages instead of threads (see the module doc); it
    keeps what the core decided, for the report."""

    def __init__(self, cfg: DaemonConfig, estimator, states_by_device_time):
        self.cfg = cfg
        self.core = StationCore(cfg, estimator.estimate)
        self.session = self.core.session
        self.states = states_by_device_time
        self.results: list[tuple[int, CaptureResult]] = []
        self.estimates: list[dict] = []
        self.commands: list[dict] = []

    def on_state(self, m: dict) -> None:
        self.core.on_state(state_from_json(m))

    def on_sample(self, stream: str, m: dict) -> None:
        (self.core.hmd if stream == "hmd" else self.core.fingertip).add(sample_from_json(m))

    def on_button(self, m: dict, now: int) -> None:
        device_ns = int(m["device_time_ns"])
        t = int(m.get("press_time_ns", m["host_time_ns"]))
        self._take(self.core.on_button(int(m["button"]), bool(m["pressed"]), t, device_ns, self.states.get(device_ns), now))

    def command(self, name: str, source: str, now: int) -> None:
        self._take(self.core.command(name, source, None, now)[1])

    def advance(self, now: int) -> None:
        self._take(self.core.advance(now))

    def finish(self) -> None:
        self._take(self.core.advance(0, force=True))

    def _take(self, outputs: list) -> None:
        for o in outputs:
            if isinstance(o, Captured):
                self.results.append((o.index, o.result))
            elif isinstance(o, Published):
                self._note_estimate(o.estimate)
            elif isinstance(o, CommandDone):
                self.commands.append({"command": o.command, "source": o.source, "ok": o.ok, "error": o.error, "t_ns": o.t_ns})

    def _note_estimate(self, est: Estimate) -> None:
        n = len(self.session.presses)
        if not self.estimates or self.estimates[-1]["n_presses"] != n or self.estimates[-1]["position"] != est.pose.translation.tolist():
            self.estimates.append(estimate_json(est, n))


def replay(rec: Recording, *, estimator=None, method: str | None = None, model: str | None = None,
           config_source: str = "recorded", cfg: DaemonConfig | None = None,
           tolerance: Tolerance = Tolerance()) -> ReplayReport:
    """Replay ``rec`` (from ``load_session``) and compare with what it recorded (see the module doc).

    ``method`` / ``model`` pick another estimator than the recorded one (``model``: an ONNX file
    for ``network``); ``estimator`` may be injected. ``config_source`` ``current`` replays with this
    version's defaults instead of the recorded configuration (what the golden tests do, so a
    changed default shows); ``cfg`` overrides both.
    """
    warnings = list(rec.warnings)
    if "frame_contract" not in rec.session and rec.session.get("world_convention_published", "internal") != "internal":
        warnings.append("recorded under frame contract v1 (before 2026-12): its base_pose messages are read by the "
                        "v1 rule; its XR orientations are taken as recorded (docs/conventions.md)")
    if cfg is None:
        cfg, notes = config_from_recording(rec, config_source)
        warnings += notes
    else:
        config_source = "given"
    recorded_method = str(rec.session.get("method") or cfg.session.method)
    name = method or recorded_method
    if estimator is None:
        opts = {"model": model} if model else {}
        if name in TRACKER_METHODS:
            opts["tracker"] = cfg.session.tracker      # the tracker model the session was configured with
        estimator = get_estimator(name, **opts)

    # A button event carries the state of its first sample; that state may be logged after it.
    raw_states = {}
    for m in rec.messages("/stylus/state"):
        raw_states.setdefault(int(m.message.get("device_time_ns", -1)), m.message)
    r = _Replayer(cfg, estimator, LazyStates(raw_states))

    recorded_captures: dict[int, dict] = {}
    base_poses: list[dict] = []
    truth = None
    for m in rec.messages():
        now = m.log_time_ns
        topic, msg = m.topic, m.message
        try:
            if topic in _STREAM_TOPICS:
                r.advance(now)   # presses whose wait ran out before this message are judged without it
            if topic == "/stylus/state":
                r.on_state(msg)
            elif topic in ("/xr/hmd", "/xr/fingertip"):
                r.on_sample(topic[4:], msg)
            elif topic == "/stylus/button":
                r.on_button(msg, now)
            elif topic == "/device/connection":
                r.core.on_connection(bool(msg.get("connected")))
            elif topic == "/command" and msg.get("source") == "zenoh" and msg.get("ok"):
                r.advance(now)
                r.command(str(msg["command"]), "zenoh", now)
            elif topic == "/capture" and not msg.get("check"):
                recorded_captures[int(msg["index"])] = msg
            elif topic == "/base_pose":
                base_poses.append(msg)
            elif topic in ("/sim/truth", "/xr/ground_truth") and truth is None:
                truth = {"source": topic, "position": msg["position"], "orientation": msg["orientation"]}
        except (KeyError, TypeError, ValueError) as exc:
            raise RecordingError(f"{rec.path}: message on {topic} at log time {now} ns is not what the daemon writes: "
                                 f"{type(exc).__name__}: {exc}") from None
        if topic in ("/stylus/state", "/xr/hmd", "/xr/fingertip"):
            r.advance(now)
    r.finish()

    finals = [b for b in base_poses if b.get("final")]
    recorded_final = finals[-1] if finals else None
    presses = []
    for idx, res in r.results:
        presses.append(PressOutcome(idx, int(res.trigger.host_time_ns), res.accepted, res.reason, res.detail,
                                    dict(res.info), _press_json(res), recorded_captures.get(idx)))
    s = r.session
    return ReplayReport(
        path=rec.path, complete=rec.complete, warnings=warnings, config_source=config_source,
        method=getattr(estimator, "name", name), recorded_method=recorded_method, presses=presses,
        estimates=r.estimates, state=s.state, finish_reason=s.finish_reason,
        estimate=s.estimate,
        estimate_error=s.estimate_error, recorded_final=recorded_final, recorded_captures=len(recorded_captures),
        truth=truth, tolerance=tolerance, session=rec.session,
        config=cfg, estimator=estimator, session_presses=list(s.presses))


class LazyStates:
    """device time -> StylusState, decoded on first use (a press needs only a handful)."""

    def __init__(self, raw: dict[int, dict]):
        self._raw = raw
        self._done: dict[int, StylusState] = {}

    def get(self, key: int):
        if key not in self._done:
            m = self._raw.get(key)
            if m is None:
                return None
            self._done[key] = state_from_json(m)
        return self._done[key]


def replay_file(path: str | Path, **kwargs) -> ReplayReport:
    """``load_session`` + ``replay``."""
    return replay(load_session(path), **kwargs)
