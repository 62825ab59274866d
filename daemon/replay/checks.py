"""Offline replay of a calibration's life after its session: its check presses, judged and folded in.

After a session the daemon keeps its calibration alive (docs/daemon.md, "A calibration that lives
on"): each button-1 press outside a session is a check press, recorded in
``<recording.dir>/checks/<station>-<session>-check-<UTC>-<random>.mcap`` (metadata ``mode:
"check"``, ``session_id`` the calibration it checks, ``first_check`` its first check number),
judged by the drift watch and perhaps folded into a refined pose published on ``/base_pose``
(``refined_by_checks: n``).

``replay_checks`` replays them after the session's own replay (``session.replay``): the raw
streams of every check file, merged in log-time order (a file's pre-roll repeats the end of the one
before: a message in two files is fed once), after the session file's own streams (the daemon's
core had heard them: its clocks learnt from them), go through a ``StationCore`` as in the daemon, each
button-1 press that is not one of the session's is a check press, and each ``CheckCaptured`` goes
through ``calibration.check_judge.CheckJudge``: the daemon's own drift watch and refiner, built
from the *replayed* session (its final estimate as the watch's reference, its accepted presses and
estimator for the refits) and the session's configuration (``[drift]``, ``session.check_presses``).
The calibration's world follows the HMD samples' ``world_id`` through ``CalibrationLife``, as in the
daemon. It then compares with what the daemon recorded: per check press the capture decision,
``judged``, gated and alarm (exactly), the alarm's check number, each refinement (its
``refined_by_checks``, ``n_presses`` and pose within the tolerance) and the final published pose.

What replay cannot reproduce, and refuses (``RecordingError``, exit 2): a check file of another
station or session, check files spanning a daemon restart (its watch counts from 1 again and its
refiner starts from the stored file) or with a check file missing (``first_check`` out of
sequence), a calibration the session replay did not finish. A truncated check file (a killed
daemon) is replayed up to its cut, with a warning, and only what it recorded is compared.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from hapticalign.daemon.calibration.check_judge import CheckJudge
from hapticalign.daemon.calibration.life import CalibrationLife
from hapticalign.daemon.core.station import CheckCaptured, StationCore
from hapticalign.daemon.replay.report import difference, estimate_json, recorded_base_pose
from hapticalign.daemon.replay.session import LazyStates
from hapticalign.errors import RecordingError
from hapticalign.recording.reader import Recording, read_recording
from hapticalign.recording.topics import sample_from_json, state_from_json

CHECKS_DIR = "checks"
_STREAMS = ("/stylus/state", "/xr/hmd", "/xr/fingertip")


def load_check(path: str | Path) -> Recording:
    """Read a check-press recording; RecordingError naming the file and what is wrong otherwise."""
    rec = read_recording(path, allow_truncated=True, require_session=True)
    meta = rec.session
    if meta.get("mode") != "check":
        raise RecordingError(f"{rec.path}: not a check-press recording (its metadata says mode "
                             f"{meta.get('mode', 'session')!r}, a check file says 'check')")
    if not meta.get("session_id"):
        raise RecordingError(f"{rec.path}: check recording names no calibration session (no 'session_id' in its metadata)")
    if rec.complete and rec.count("/stylus/button") == 0:
        raise RecordingError(f"{rec.path}: no /stylus/button messages; a check recording holds its check press")
    return rec


def bound_to(check: Recording, session: Recording) -> str | None:
    """Why ``check`` does not check ``session`` (station or session id), or None when it does."""
    c, s = check.session, session.session
    if c.get("station") != s.get("station"):
        return (f"{check.path}: a check recording of station {c.get('station')!r}, not of {session.path}'s station "
                f"{s.get('station')!r}")
    if c.get("session_id") != s.get("session_id"):
        return (f"{check.path}: checks calibration session {c.get('session_id')!r}, not {session.path}'s "
                f"session {s.get('session_id')!r}")
    return None


def check_files_in(directory: str | Path) -> list[Path]:
    """The check recordings in ``directory``/checks (any name: their metadata says what they check)."""
    d = Path(directory) / CHECKS_DIR
    return sorted(d.glob("*.mcap")) if d.is_dir() else []


def discover(session: Recording, candidates: list[Recording] | None = None) -> list[Recording]:
    """The check recordings of ``session``: those in ``candidates`` (default: every file in the
    ``checks/`` folder beside the session file) whose metadata names its station and session."""
    if candidates is None:
        candidates = [load_check(p) for p in check_files_in(Path(session.path).parent)]
    return [c for c in candidates if bound_to(c, session) is None]


def _first_log_ns(rec: Recording) -> int:
    return next((m.log_time_ns for m in rec.messages()), 0)


def order(checks: list[Recording]) -> list[Recording]:
    """Check recordings in the order the daemon wrote them (``first_check``, then the first log time),
    refused (RecordingError) where the sequence shows a daemon restart or a missing file."""
    ordered = sorted(checks, key=lambda c: (int(c.session.get("first_check") or 0), _first_log_ns(c)))
    judged = 0   # check presses the watch judged in the files before: the next file's first_check - 1
    for i, c in enumerate(ordered):
        if not c.complete and i < len(ordered) - 1:
            raise RecordingError(f"{c.path}: truncated (the daemon was killed while writing it), yet more check "
                                 "recordings follow it: the daemon restarted, and replay covers one daemon process")
        first = c.session.get("first_check")
        if first is not None and int(first) != judged + 1:
            why = ("the daemon restarted before it (a restored calibration's watch counts from 1 again, and its "
                   "refiner starts from the stored file: replay covers one daemon process)") if int(first) <= judged else (
                   f"check recordings are missing: the ones before it judged {judged} check presses")
            raise RecordingError(f"{c.path}: its first check is number {first}, not {judged + 1}: {why}")
        judged += sum(1 for m in c.messages("/capture") if m.message.get("check") and "drift" in m.message)
    return ordered


def _key(m) -> tuple:
    msg = m.message
    return (m.topic, m.log_time_ns, msg.get("device_time_ns"), msg.get("t_ns"), msg.get("seq"), msg.get("button"),
            msg.get("pressed"))


def merged(checks: list[Recording]):
    """(file, message) in log-time order over every check file, each message once."""
    seen, out = set(), []
    for c in checks:
        for m in c.messages():
            k = _key(m)
            if k in seen:
                continue
            seen.add(k)
            out.append((c.path, m))
    out.sort(key=lambda fm: fm[1].log_time_ns)
    return out


@dataclass
class CheckOutcome:
    """One replayed check press next to the recorded one (``recorded`` None when the file has none)."""

    index: int
    file: str
    press_time_ns: int
    device_time_ns: int
    accepted: bool
    reason: str | None
    detail: str
    judged: bool
    drift: dict | None
    recorded: dict | None

    def decision(self) -> dict:
        d = self.drift or {}
        return {"index": self.index, "accepted": self.accepted, "reason": self.reason, "judged": self.judged,
                "gated": d.get("gated"), "alarm": d.get("alarm")}

    @staticmethod
    def recorded_decision(r: dict) -> dict:
        d = r.get("drift") or {}
        return {"index": r.get("index"), "accepted": bool(r.get("accepted")), "reason": r.get("reason"),
                "judged": "drift" in r, "gated": d.get("gated"), "alarm": d.get("alarm")}

    @property
    def matches(self) -> bool:
        return self.recorded is not None and self.decision() == self.recorded_decision(self.recorded)

    def to_json(self) -> dict:
        return {"index": self.index, "file": Path(self.file).name, "press_time_ns": self.press_time_ns,
                "accepted": self.accepted, "reason": self.reason, "detail": self.detail, "judged": self.judged,
                "drift": self.drift,
                "recorded": None if self.recorded is None else self.recorded_decision(self.recorded),
                "match": self.matches}


@dataclass
class ChecksReport:
    """What the replay of a session's check presses found; ``to_json()`` is the ``checks`` object
    of ``hapticalign replay --json``."""

    files: list[str]
    presses: list[CheckOutcome]
    refinements: list[dict]            # replayed: after_check, refined_by_checks, n_presses, estimate, pose
    recorded_refinements: list[dict]   # the /base_pose messages of the check files
    recorded_after: list               # the check each was published after (the last /capture logged before it)
    alarm: dict | None
    session_final: object               # the session's replayed final Estimate
    recorded_session_final: dict | None
    tolerance: object
    complete: bool = True
    compares_methods: bool = False
    warnings: list[str] = field(default_factory=list)

    def recorded_alarm_at(self) -> int | None:
        return next((p.recorded["index"] for p in self.presses
                     if p.recorded is not None and (p.recorded.get("drift") or {}).get("alarm")), None)

    def final(self):
        """The pose published last: the last refinement, else the session's."""
        return self.refinements[-1]["pose"] if self.refinements else (
            None if self.session_final is None else self.session_final.pose)

    def recorded_final(self):
        if self.recorded_refinements:
            return recorded_base_pose(self.recorded_refinements[-1])
        return None if self.recorded_session_final is None else recorded_base_pose(self.recorded_session_final)

    def _pose_problems(self, what: str, a, b) -> list[str]:
        if a is None or b is None:
            return []
        d = difference(a, b)
        out = []
        if d["position_mm"] > self.tolerance.position_mm:
            out.append(f"{what}: position differs by {d['position_mm']:.4f} mm (tolerance {self.tolerance.position_mm} mm)")
        if d["rotation_deg"] > self.tolerance.rotation_deg:
            out.append(f"{what}: rotation differs by {d['rotation_deg']:.5f}° (tolerance {self.tolerance.rotation_deg}°)")
        return out

    def problems(self) -> list[str]:
        """Every way the replayed check presses disagree with the recording; empty when they agree."""
        out = []
        for p in self.presses:
            if p.recorded is None:
                if self.complete or p is not self.presses[-1]:
                    out.append(f"check press at {p.file}: replay judged it (check {p.index}); the recording has no capture for it")
            elif not p.matches:
                want, got = CheckOutcome.recorded_decision(p.recorded), p.decision()
                if self.compares_methods:   # another estimator: only the capture decision must agree
                    want, got = ({k: d[k] for k in ("accepted", "reason")} for d in (want, got))
                    if want == got:
                        continue
                diffs = ", ".join(f"{k} {got[k]!r} (recorded {want[k]!r})" for k in want if want[k] != got[k])
                out.append(f"check {p.recorded.get('index')} ({Path(p.file).name}): replay differs: {diffs}")
        if self.compares_methods:
            return out
        rec_alarm, alarm = self.recorded_alarm_at(), (self.alarm or {}).get("at_check")
        if rec_alarm != alarm:
            out.append(f"drift alarm at check {alarm} in replay, at check {rec_alarm} in the recording")
        rec_ref = self.recorded_refinements
        if len(rec_ref) != len(self.refinements) and (self.complete or len(rec_ref) > len(self.refinements)):
            out.append(f"{len(self.refinements)} refined poses in replay, {len(rec_ref)} recorded")
        for i, (mine, theirs, after) in enumerate(zip(self.refinements, rec_ref, self.recorded_after), 1):
            if mine["after_check"] != after:
                out.append(f"refinement {i}: published after check {mine['after_check']} in replay, after check {after} "
                           "in the recording")
            for k in ("refined_by_checks", "n_presses"):
                if mine[k] != theirs.get(k):
                    out.append(f"refinement {i}: {k} {mine[k]} in replay, {theirs.get(k)} recorded")
            out += self._pose_problems(f"refinement {i} (refined_by_checks {mine['refined_by_checks']})",
                                       mine["pose"], recorded_base_pose(theirs))
        if self.complete:   # a truncated check file lost what the daemon published after its cut
            out += self._pose_problems("final published pose", self.final(), self.recorded_final())
        return out

    @property
    def ok(self) -> bool:
        return not self.problems()

    def to_json(self) -> dict:
        rec_final, final = self.recorded_final(), self.final()
        refinements = []
        for i, r in enumerate(self.refinements):
            theirs = self.recorded_refinements[i] if i < len(self.recorded_refinements) else None
            refinements.append({k: v for k, v in r.items() if k != "pose"} | {
                "recorded": None if theirs is None else {"refined_by_checks": theirs.get("refined_by_checks"),
                                                         "n_presses": theirs.get("n_presses"),
                                                         "after_check": self.recorded_after[i]},
                "difference": None if theirs is None else difference(r["pose"], recorded_base_pose(theirs))})
        return {
            "files": [Path(f).name for f in self.files],
            "complete": self.complete,
            "warnings": list(self.warnings),
            "presses": [p.to_json() for p in self.presses],
            "judged": sum(p.judged for p in self.presses),
            "alarm": self.alarm,
            "recorded_alarm_at_check": self.recorded_alarm_at(),
            "refinements": refinements,
            "recorded_refinements": len(self.recorded_refinements),
            "refined_by_checks": self.refinements[-1]["refined_by_checks"] if self.refinements else 0,
            "final_difference": None if final is None or rec_final is None else difference(final, rec_final),
            "problems": self.problems(),
            "ok": self.ok,
        }


def _world_life(session: Recording, session_report) -> CalibrationLife:
    """The calibration's world as the daemon held it at the session's end: bound to the world_id its
    HMD samples carried (``CalibrationLife``; nothing is stored: ``save`` is never called)."""
    meta = session.session
    life = CalibrationLife(Path(session.path).parent, str(meta.get("station", "")))
    for m in session.messages("/xr/hmd"):
        life.observe_world(m.message.get("world_id"))
    life.finished(session_report.estimate, station=str(meta.get("station", "")), session_id=str(meta.get("session_id", "")),
                  mcap_path=session.path, world_convention=str(meta.get("world_convention_published") or "openxr"),
                  user=None, unix_time_ns=0, model_sha256=None, n_presses=len(session_report.session_presses))
    return life


def replay_checks(session: Recording, session_report, checks: list[Recording]) -> ChecksReport:
    """Replay ``checks`` (check recordings of ``session``) after ``session_report``, the session's
    replay (``session.replay``); see the module doc."""
    for c in checks:
        why = bound_to(c, session)
        if why:
            raise RecordingError(why)
    checks = order(checks)
    if session_report.estimate is None or session_report.state != "finished":
        raise RecordingError(f"{checks[0].path}: checks calibration {session.session.get('session_id')!r}, but the replay "
                             f"of {session.path} ends with no calibration (state {session_report.state}): nothing to check")
    cfg, estimator = session_report.config, session_report.estimator
    warnings = [w for c in checks for w in c.warnings]
    for c in checks:
        if (c.session.get("config") or {}).get("drift") != (session.session.get("config") or {}).get("drift"):
            warnings.append(f"{c.path}: its recorded [drift] settings differ from the session's; replayed with the session's")
    judge = CheckJudge.for_session(session_report.estimate, session_report.session_presses, estimator.estimate, cfg.drift)
    life = _world_life(session, session_report)
    core = StationCore(cfg, estimator.estimate)
    # a button event carries the state of its first sample (logged perhaps after it), as in the session replay
    states = LazyStates({int(m.message.get("device_time_ns", -1)): m.message
                          for c in reversed(checks) for m in c.messages("/stylus/state")})
    session_buttons = {int(m.message.get("device_time_ns", -1)) for m in session.messages("/stylus/button")}
    recorded = {}
    recorded_refinements, seen_poses, capture_log = [], set(), []
    presses: list[CheckOutcome] = []
    refinements: list[dict] = []
    files: dict[int, str] = {}

    def take(outputs) -> None:
        for o in outputs:
            if not isinstance(o, CheckCaptured):
                continue
            res = o.result
            j = judge.judge(res, usable=life.usable())
            dev = int(res.trigger.device_time_ns)
            presses.append(CheckOutcome(int(j.record["index"]), files.get(dev, ""), int(res.trigger.host_time_ns), dev,
                                        res.accepted, res.reason, res.detail, j.result is not None, j.record.get("drift"),
                                        recorded.get(dev)))
            if j.result is None:
                continue
            est = judge.refine(res.press, j.result)
            if est is None:
                if judge.refiner is not None and judge.refiner.error:
                    warnings.append(f"check {j.record['index']}: refit failed, the pose stays: {judge.refiner.error}")
                    judge.refiner.error = None
                continue
            if life.usable() or life.world_state() == "stale":   # as the keeper publishes it
                refinements.append({"after_check": int(j.record["index"]), "refined_by_checks": len(judge.folded()),
                                    "n_presses": judge.n_presses(), "folded_checks": [k for k, _ in judge.folded()],
                                    "estimate": estimate_json(est, judge.n_presses()), "pose": est.pose})

    for c in checks:   # what the daemon decided: the captures by their press, the refined poses in order
        for m in c.messages(("/capture", "/base_pose")):
            if m.topic == "/capture" and m.message.get("check"):
                if recorded.setdefault(int(m.message.get("device_time_ns", -1)), m.message) is m.message:
                    capture_log.append((m.log_time_ns, m.message.get("index")))
            elif m.topic == "/base_pose" and m.message.get("final") and m.message.get("t_ns") not in seen_poses:
                seen_poses.add(m.message.get("t_ns"))
                recorded_refinements.append((m.log_time_ns, m.message))
    recorded_refinements.sort(key=lambda tm: tm[0])
    capture_log.sort()
    recorded_after = [max((c for c in capture_log if c[0] <= t), default=(0, None))[1] for t, _ in recorded_refinements]
    recorded_refinements = [m for _, m in recorded_refinements]
    # the session's streams first: the daemon's core had heard them (its clocks learnt from them) when
    # the first check came, and a check file's pre-roll may be short (it holds only what came after the session's file closed)
    for path, m in merged([session, *checks]):
        now, topic, msg = m.log_time_ns, m.topic, m.message
        try:
            if topic in _STREAMS:
                take(core.advance(now))
            if topic == "/stylus/state":
                core.on_state(state_from_json(msg))
            elif topic in ("/xr/hmd", "/xr/fingertip"):
                ws = sample_from_json(msg)
                (core.hmd if topic == "/xr/hmd" else core.fingertip).add(ws)
                if topic == "/xr/hmd":
                    life.observe_world(ws.world_id)
            elif topic == "/device/connection":
                core.on_connection(bool(msg.get("connected")))
            elif topic == "/stylus/button" and int(msg["button"]) == 1 and bool(msg["pressed"]):
                dev = int(msg["device_time_ns"])
                if dev in session_buttons:
                    continue   # a press of the session, in a check file's pre-roll
                takes = cfg.session.check_presses and not judge.drift.alarm and life.usable()
                if not takes:
                    warnings.append(f"{path}: a button-1 press at log time {now} ns that the daemon, as replayed, would not "
                                    "take as a check press (alarm raised or the world not usable); skipped")
                    continue
                files[dev] = path
                t = int(msg.get("press_time_ns", msg["host_time_ns"]))
                take(core.on_button(1, True, t, dev, states.get(dev), now, check_presses=True))
        except (KeyError, TypeError, ValueError) as exc:
            raise RecordingError(f"{path}: message on {topic} at log time {now} ns is not what the daemon writes: "
                                 f"{type(exc).__name__}: {exc}") from None
        if topic in _STREAMS:
            take(core.advance(now))
    take(core.advance(0, force=True))
    w = judge.drift
    alarm = None if not w.alarm else {"at_check": w.alarm_at, "reason": w.reason, "change_at_check": w.alarm_change_at,
                                      "change_from_check": w.alarm_change_from, "move": w.move}
    return ChecksReport(files=[c.path for c in checks], presses=presses, refinements=refinements,
                        recorded_refinements=recorded_refinements, recorded_after=recorded_after, alarm=alarm, session_final=session_report.estimate,
                        recorded_session_final=session_report.recorded_final, tolerance=session_report.tolerance,
                        complete=all(c.complete for c in checks), compares_methods=session_report.compares_methods,
                        warnings=warnings)

