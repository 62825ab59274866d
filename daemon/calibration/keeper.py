"""The daemon's keeper of a calibration that lives on (issue 17): stored and restored, bound to
the headset's world, watched for drift by check presses, a grip profile per user; and the current
calibration itself (``CurrentCalibration``), which only ``CalibrationKeeper._set_current`` replaces.

``CalibrationKeeper`` runs on the daemon's worker thread (``restore`` in ``start()``, before the
worker exists), with the parts it is handed; the logic lives in the pure modules
``calibration_store``, ``calibration_life``, ``drift_watch``, ``check_refine``, ``grip_profile`` and
``check_judge`` (a check press's judgement and refinement, the sequence offline replay runs too).
"""
from __future__ import annotations

import logging
import os
import time
import uuid
from dataclasses import replace
from pathlib import Path

import numpy as np

from hapticalign.core import Estimate, press_from_json
from hapticalign.errors import InputError
from hapticalign.daemon.calibration import grip_profile
from hapticalign.daemon.wire import payloads
from hapticalign.daemon.calibration.life import CalibrationLife, CurrentCalibration
from hapticalign.daemon.calibration.check_judge import CheckJudge
from hapticalign.daemon.calibration.check_refine import CheckRefiner
from hapticalign.daemon.calibration.drift_model import TrackerError
from hapticalign.daemon.calibration.drift_watch import DriftWatch
from hapticalign.daemon.core.station import CheckCaptured, CheckPress
from hapticalign.recording.metadata import session_metadata

log = logging.getLogger("hapticalign.daemon")


def state_dir(cfg) -> Path:
    """Where the stored calibration and grip profiles live: ``session.state_dir``, else systemd's
    ``$STATE_DIRECTORY`` (StateDirectory=; the first when it lists several), else the records directory."""
    if cfg.session.state_dir:
        return Path(cfg.session.state_dir)
    env = os.environ.get("STATE_DIRECTORY", "")
    if env:
        return Path(env.split(":")[0])
    return Path(cfg.recording.dir)


def check_recording_path(recording_dir, station: str, calibration_session_id: str) -> Path:
    """``<recording_dir>/checks/<station>-<calibration session>-check-<UTC time>-<random>.mcap``: a
    name of its own per file, as a session's is. Check numbers start again at 1 after a restart (a
    new drift watch on the restored pose), so they cannot name a file: the writer never overwrites
    one, and a repeated name would lose that check press's recording."""
    stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime()) + "-" + uuid.uuid4().hex[:6]
    return Path(recording_dir) / "checks" / f"{station}-{calibration_session_id}-check-{stamp}.mcap"


def session_estimator(estimator, grip: dict | None):
    """``estimator`` as a session of the user whose grip profile is ``grip`` runs it: the profile
    is ``geometric``'s offset prior, or ``deterministic``'s grip (offset and rotation R_F_P, once the
    profile has a rotation); without one, or for the network, the estimator as configured. A new
    estimator where the profile changes it; ``estimator`` itself never changes."""
    have = bool(grip and grip.get("n_sessions"))
    if hasattr(estimator, "T_F_P"):   # deterministic: a fixed grip, and how well it is known (its σ)
        if have and grip.get("rotation_F_P") is not None:
            return estimator.with_grip(offset_P=grip["mean_m"], rotation_F_P=grip["rotation_F_P"],
                                       grip_rotation_std_deg=float(max(grip["prior_rotation_std_deg"])),
                                       offset_std_m=grip["prior_std_m"])
        return estimator
    if hasattr(estimator, "o_prior") and have:
        return estimator.with_offset_prior(np.array(grip["mean_m"]), np.array(grip["prior_std_m"]))
    return estimator


class CalibrationKeeper:
    """The current calibration and its life (see the module doc).

    ``life``: the calibration's provenance, world and file (``CalibrationLife``); ``estimator``:
    the configured one, ``memo`` the EstimateMemo the session estimates through; ``core``: the
    station core (its session: what runs, and the presses of a final estimate); ``recording``,
    ``publish_base_pose(msg)``, ``clock``, ``notes``: where its outputs go; ``lock``: the lock the
    session and the current calibration are read under; ``model_sha256``: for the check
    recordings' metadata."""

    def __init__(self, cfg, *, life: CalibrationLife, estimator, memo, core, recording, publish_base_pose,
                 clock, notes, lock, model_sha256: str | None):
        self.cfg, self.life, self.estimator, self.memo, self.core = cfg, life, estimator, memo, core
        self.recording, self.publish_base_pose, self.clock, self.notes, self._lock = recording, publish_base_pose, clock, notes, lock
        self.model_sha256 = model_sha256
        self._set_current(CurrentCalibration())   # nothing current until restored or calibrated
        # the drift watch and refiner of the current calibration (check_judge.py), None before one
        self.judge: CheckJudge | None = None
        self.tracker = TrackerError.from_settings(cfg.drift)
        self._check_file: Path | None = None  # the open recording of the check presses the core holds
        self._final_to_store = None          # (estimate, session id) published, not yet written
        self._world_seen: str | None = None
        self._hmd_without_world = False      # an HMD sample came without a world_id: this headset never confirms one
        self.user: str | None = cfg.session.user or None
        self._session_user: str | None = None
        self.session_estimator = estimator   # built for the session that runs (its user's prior); the configured one before any
        self._session_prior = None        # (mean, σ) of the offset prior of this session (m, {P})
        self.grip: dict | None = None     # the session user's grip profile, as loaded at start

    def _set_current(self, value: CurrentCalibration) -> None:
        """The one place the current calibration is replaced."""
        with self._lock:
            self.current = value

    # ------------------------------------------------------------------ start: restore
    def restore(self) -> None:
        """Read the stored calibration; publish it at once unless it waits for its world."""
        est = self.life.restore()
        if self.life.store_warning:
            log.warning("stored calibration: %s", self.life.store_warning)
            self.notes.note(f"stored calibration: {self.life.store_warning}")
        if est is None:
            return
        log.info("stored calibration restored: session %s, %.0f s old, world %s", self.life.record.get("session_id"),
                 self.life.age_s(self.clock.unix(self.clock.now())) or 0.0, self.life.bound_world_id)
        refiner, carried = self._restored_refiner()
        with self._lock:   # the watch on the session's own pose
            self.judge = CheckJudge(self.life.reference(), tracker=self.tracker, refiner=refiner, carried=carried)
        self._apply(est)

    @property
    def drift(self) -> DriftWatch | None:
        return None if self.judge is None else self.judge.drift

    @property
    def refiner(self) -> CheckRefiner | None:
        return None if self.judge is None else self.judge.refiner

    def _restored_refiner(self) -> tuple[CheckRefiner | None, list]:
        """Refinement goes on after a restart: the stored session presses and the check presses
        already folded in (returned as the carried (check number, Press)) are the new refiner's
        base, refit with the session's stored offset prior. (None, []) (the pose is watched, not
        refined) for a file without them, or not made by ``geometric``."""
        rec = self.life.record or {}
        est = self.estimator
        prior = rec.get("offset_prior")
        # geometric only: its session settings are the offset prior, which the file keeps; deterministic's
        # grip and the network's inputs are not, and a refit without them would not be the session's
        if (not self.cfg.drift.refine or not rec.get("session_presses") or rec.get("method") != est.name
                or not hasattr(est, "o_prior") or prior is None):
            return None, []
        try:
            base = [press_from_json(p, i) for i, p in enumerate(rec["session_presses"])]
            carried = [(int(c["check"]), press_from_json({k: v for k, v in c.items() if k != "check"}, i))
                       for i, c in enumerate(rec.get("check_presses") or [])]
            mean, std = np.asarray(prior["mean_m"], float), np.asarray(prior["std_m"], float)
        except (InputError, KeyError, TypeError, ValueError) as exc:
            log.warning("stored calibration: its presses cannot be read back (%s); it is watched, not refined", exc)
            return None, []
        return CheckRefiner(base + [p for _, p in carried], est.with_offset_prior(mean, std).estimate,
                            confirm=self.cfg.drift.confirm_checks), carried

    def _message(self, est: Estimate) -> dict:
        now = self.clock.now()
        rec = self.life.record or {}
        msg = payloads.base_pose_message(
            est, convention=self.cfg.xr.world_convention, station=self.cfg.station,
            session_id=rec.get("session_id", ""), n_presses=int(rec.get("n_presses", 0)), final=True,
            t_ns=now, unix_time_ns=self.clock.unix(now), model_sha256=rec.get("model_sha256"))
        msg.update(self.life.message_fields(self.clock.unix(now)))
        return msg

    def _apply(self, est: Estimate | None) -> None:
        """Publish calibration ``est`` as it now stands: usable (projector on, queryable answers)
        or not (a stale one withdrawn with ``stale: true``; an unconfirmed one held)."""
        if est is None:
            return
        usable, world = self.life.usable(), self.life.world_state()
        msg = self._message(est)
        self._set_current(CurrentCalibration(est, msg, payloads.StylusProjector(est.pose, self.cfg.xr.world_convention), world)
                          if usable else CurrentCalibration(est, world=world))
        if usable or self.life.world_state() == "stale":
            self.publish_base_pose(msg)
        self.notes.dirty.set()

    # ------------------------------------------------------------------ a session's estimates
    def published(self, est: Estimate, msg: dict, *, final: bool) -> None:
        """A session's estimate ``msg`` is about to be put (under the lock): the current message; a
        final one becomes the calibration, bound to the world, with a new drift watch, and ``msg``
        gets the lifecycle fields. No file I/O here: the pose goes out first, ``store`` writes it after."""
        if not final:
            self._set_current(replace(self.current, message=msg))
            return
        now = self.clock.now()
        presses = list(self.core.session.presses)
        est_now = self.session_estimator
        self.life.finished(
            est, station=self.cfg.station, session_id=msg.get("session_id", ""),
            mcap_path=(self.recording.status() or {}).get("path"), world_convention=self.cfg.xr.world_convention,
            user=self._session_user, unix_time_ns=self.clock.unix(now), model_sha256=msg.get("model_sha256"),
            n_presses=int(msg.get("n_presses", 0)), session_presses=[p.to_json() for p in presses],
            offset_prior={"mean_m": est_now.o_prior, "std_m": est_now.o_std} if hasattr(est_now, "o_prior") else None)
        self.judge = CheckJudge.for_session(est, presses, self.session_estimator.estimate, self.cfg.drift,
                                            tracker=self.tracker)
        self._final_to_store = (est, msg.get("session_id", ""), presses)
        msg.update(self.life.message_fields(self.clock.unix(now)))
        self._set_current(CurrentCalibration(est, msg, payloads.StylusProjector(est.pose, self.cfg.xr.world_convention),
                                             self.life.world_state()))

    def store(self) -> None:
        """After the final pose was put: the calibration file (temp, fsync, rename) and the grip profile."""
        pending, self._final_to_store = self._final_to_store, None
        if pending is None:
            return
        try:
            self.life.save()
        except (OSError, ValueError) as exc:
            self.notes.note(f"calibration not stored in {self.life.state_dir}: {exc}")
        self._grip_update(*pending)

    def forget(self) -> None:
        """``reset``: nothing current, nothing watched, nothing stored to restore."""
        self._set_current(CurrentCalibration())
        self.life.forget()
        self.judge = None
        self._close_check_recording()   # the core dropped the check presses still waiting

    def start_session(self, args: dict | None) -> None:
        """A session starts: its user is the start command's ``user``, else ``session.user``. That
        user's grip profile, when there is one, is ``geometric``'s offset prior for it, or
        ``deterministic``'s grip (offset and rotation R_F_P, once the profile has a rotation)."""
        self._session_user = (args or {}).get("user") or self.user
        self.grip = None
        if self._session_user:
            try:
                self.grip = grip_profile.load(self.life.state_dir, self._session_user)
            except ValueError as exc:
                self.notes.note(f"grip profile: {exc}")
        self.session_estimator = session_estimator(self.estimator, self.grip)
        self._session_prior = ((self.session_estimator.o_prior, self.session_estimator.o_std)
                               if hasattr(self.session_estimator, "o_prior") else None)
        self.memo.use(self.session_estimator.estimate)

    def _grip_update(self, est: Estimate, session_id: str, presses: list) -> None:
        """Add a final geometric estimate's own evidence on the offset to its user's profile, and
        the session's grip rotation R_F_P (what ``deterministic`` needs) from its ``presses``
        through the calibrated pose (``grip_profile.grip_rotation_of``)."""
        extras = est.extras or {}
        if not self._session_user or self._session_prior is None or "fingertip_offset_P" not in extras:
            return
        own = grip_profile.session_evidence(extras["fingertip_offset_P"], extras["fingertip_offset_std_m"], *self._session_prior)
        if own is None:
            self.notes.note(f"grip profile of {self._session_user}: this session's presses added nothing to it "
                            "(too little stylus rotation)")
            return
        try:
            rotation = grip_profile.grip_rotation_of(presses, est)
        except ValueError:
            rotation = None   # a rotation σ that is not finite: the offset alone
        if rotation is not None and not np.all(np.isfinite(rotation[1])):
            rotation = None
        try:
            self.grip = grip_profile.add_session(self.life.state_dir, self._session_user, own[0], own[1], session_id,
                                                 *(rotation or (None, None)))
        except (OSError, ValueError) as exc:
            self.notes.note(f"grip profile of {self._session_user} not stored: {exc}")

    # ------------------------------------------------------------------ world
    def hmd_world(self, world_id: str | None) -> None:
        """An HMD sample's world_id (worker thread)."""
        if world_id != self._world_seen:
            self._new_world(world_id)
        elif world_id is None:
            self._hmd_without_world = True

    def _new_world(self, world_id: str | None) -> None:
        self._world_seen = world_id
        if self.life.observe_world(world_id):
            state = self.life.world_state()
            log.info("calibration %s in world %r", "usable" if self.life.usable() else state, world_id)
            if state == "stale":
                self.notes.note(self.life.guidance())
            self._apply(self.current.estimate)
        elif self.current.world != self.life.world_state():   # e.g. unconfirmed -> stale: still held back
            self._set_current(replace(self.current, world=self.life.world_state()))

    # ------------------------------------------------------------------ check presses
    def takes_check_presses(self) -> bool:
        """Whether a button-1 press now would be a check press (not a new session): the one rule,
        for the press itself and for what status tells the user."""
        # A restored pose waiting for the headset to confirm its world takes check presses too (judged
        # once their samples are in, and only if the world is then confirmed): a press in the second
        # after a restart must not start a new calibration over the one that lives on. Not from a
        # headset that sends no world_id: it never will, and its presses must start sessions again.
        if (not self.cfg.session.check_presses or self.drift is None or self.drift.alarm
                or self.core.session.state == "collecting"):
            return False
        waiting = self.life.world_state() == "unconfirmed" and not self._hmd_without_world
        return self.life.usable() or waiting

    def guidance(self, guidance: dict) -> dict:
        """The session's guidance, made true to a calibration that lives on: once button 1 is a check
        press, say so, and how a new calibration starts instead."""
        if not self.takes_check_presses():
            return guidance
        restored = " (restored)" if self.life.restored else ""
        text = (f"calibrated{restored}: button 1 (grey) is now a check press for the drift watch, not a new "
                "calibration; button 2 does nothing until a session runs. To calibrate again: send cmd/start "
                "(`hapticalign cmd start`)")
        return {**guidance, "next": text}

    def check_press_taken(self, o: CheckPress) -> None:
        """The core took a button-1 press as a check press: its recording opens with it."""
        if self._check_file is None:
            self._open_check_recording()

    def _open_check_recording(self) -> None:
        """Check presses are evidence (they move the drift watch and refine the pose), so they are
        recorded like a session's: a file opened at the press, with the pre-roll of the streams
        before it, closed once every queued check is judged. ``mode: check`` in its metadata; the
        calibration it checks is its ``session_id``; replay refuses it by name."""
        sid = (self.life.record or {}).get("session_id") or "restored"
        first = (self.drift.checks if self.drift is not None else 0) + 1
        self._check_file = check_recording_path(self.cfg.recording.dir, self.cfg.station, sid)
        meta = session_metadata(self.cfg, mode="check", log_time_offset_ns=self.clock.wall_offset,
                                model_sha256=self.model_sha256 or "", method=self.cfg.session.method,
                                session_id=sid, first_check=first)
        self.recording.open(self._check_file, meta)

    def _close_check_recording(self) -> None:
        if self._check_file is not None:
            self._check_file = None
            self.recording.close("check presses judged")

    def check_captured(self, o: CheckCaptured) -> None:
        """A check press captured by the core: judged by the drift watch, recorded on ``/capture``,
        perhaps folded into a refined pose; the check recording closes once none waits."""
        self._judge_check(o.result)
        if not o.waiting:
            self._close_check_recording()

    def _judge_check(self, result) -> None:
        now = self.clock.now()
        judge = self.judge
        if judge is None:
            return
        # a status that shows the alarm shows its note: both change under the lock it is read under
        with self._lock:
            j = judge.judge(result, usable=self.life.usable())
            if j.alarm_raised:
                log.warning("drift watch: %s", judge.drift.status_json()["guidance"])
                self.notes.note("drift watch: device moved or tracking degraded; recalibrate")
        if j.record.get("judged") is False:
            log.info("check press not judged: the calibration's world is %s", self.life.world_state())
        elif not result.accepted:
            log.info("check press rejected (%s): %s", result.reason, result.detail)
        self.recording.log("/capture", j.record, now)
        if j.result is not None and self.refiner is not None:
            refined = judge.refine(result.press, j.result)
            if refined is not None:
                self._refined(refined)
            elif self.refiner.error:
                self.notes.note(f"check presses: refit failed, the pose stays: {self.refiner.error}")
                self.refiner.error = None

    def _refined(self, est: Estimate) -> None:
        """A pose refined by check presses (daemon/calibration/check_refine.py): published as the current
        calibration (``refined_by_checks``), stored; the drift watch keeps its reference."""
        ref = self.life.reference()
        # check numbers restart at 1 with a restored pose's watch: this run's go on after the carried ones
        self.life.refined(est, reference=ref, check_presses=self.judge.folded(),
                          n_presses=self.judge.n_presses(), unix_time_ns=self.clock.unix(self.clock.now()))
        log.info("pose refined by %d check presses", self.refiner.n)
        self._apply(est)
        try:
            self.life.save()
        except (OSError, ValueError) as exc:
            self.notes.note(f"refined calibration not stored in {self.life.state_dir}: {exc}")

    # ------------------------------------------------------------------ status and query
    def status_json(self) -> dict:
        unix = self.clock.unix(self.clock.now())
        return {"calibration": self.life.status_json(unix),
                "drift": None if self.drift is None else self.drift.status_json(),
                "user": self._session_user or self.user,
                "grip_profile": None if not self.grip else {k: self.grip.get(k) for k in
                                                           ("user", "n_sessions", "mean_m", "std_m", "prior_std_m", "rotation_F_P",
                                                            "rotation_std_deg", "n_rotation_sessions")}}

    def query_refusal(self) -> dict | None:
        """Why the base_pose queryable has no current pose to give, when a calibration exists."""
        current = self.current
        if current.estimate is None or current.world in ("valid", "unbound"):
            return None
        return {"error": self.life.guidance(), "stale": current.world == "stale",
                "world": current.world, "station": self.cfg.station}


__all__ = ["CalibrationKeeper", "CurrentCalibration", "session_estimator", "state_dir", "check_recording_path"]
