"""What the daemon does with the station core's outputs: one small handler per output type, each
built with only the parts it needs (as python-can's listeners each get a bus message, or PlusLib's
commands each their own context), and ``Outputs`` handing each output to its handler on the worker
thread.

- ``Captured``: the ``/capture`` record and, when accepted, the press markers for Foxglove's 3D panel;
- ``Published``: the ``base_pose`` message (with the press's timing), its record, the Foxglove
  pose, the network's input tensor; a final one becomes the calibration (``CalibrationKeeper``:
  stylus projection, lifecycle binding, stored after it was put);
- ``CommandDone``: the ``/command`` record; ``SessionOpened``: the keeper's session start and a
  new recording; ``SessionEnded``: the last status into the file, then the file closed;
- ``Note``: the status's ``last_error`` and the log; ``Reset``: the calibration forgotten.
"""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Callable

import numpy as np

from hapticalign.daemon.wire import payloads
from hapticalign.daemon.service.shell import FRAMES
from hapticalign.daemon.core.station import Captured, CommandDone, Note, Published, Reset, SessionEnded, SessionOpened
from hapticalign.recording.foxglove_scene import MARKERS_TOPIC, press_markers
from hapticalign.recording.metadata import session_metadata

log = logging.getLogger("hapticalign.daemon")


class Outputs:
    """Applies a list of the core's outputs, each by the handler of its type; any output marks the status changed."""

    def __init__(self, handlers: dict[type, Callable], notes):
        self.handlers, self.notes = handlers, notes

    def apply(self, outputs: list) -> None:
        for o in outputs:
            self.handlers[type(o)](o)
        if outputs:
            self.notes.dirty.set()


def record_captured(recording, clock) -> Callable[[Captured], None]:
    def captured(o: Captured) -> None:
        result = o.result
        recording.log("/capture", {"index": o.index, **result.to_json()}, o.ready_ns)
        if result.accepted:     # each press drawn in Foxglove's 3D panel, with its residual once estimated
            est = o.estimate
            recording.log(MARKERS_TOPIC, press_markers(list(o.presses), frame_id=FRAMES["world"], time_ns=clock.unix(o.ready_ns),
                                                       T_W_D=None if est is None else est.pose,
                                                       residuals_m=None if est is None else est.residuals_m), o.ready_ns)
        else:
            log.info("press %d rejected (%s): %s", o.index, result.reason, result.detail)
    return captured


def record_command(recording) -> Callable[[CommandDone], None]:
    def command_done(o: CommandDone) -> None:
        recording.log("/command", {"command": o.command, "source": o.source, "ok": o.ok, "error": o.error,
                                   "host_time_ns": o.t_ns}, o.t_ns)
    return command_done


def take_note(notes) -> Callable[[Note], None]:
    return lambda o: notes.note(o.text)


def forget(keeper) -> Callable[[Reset], None]:
    return lambda o: keeper.forget()


def end_session(recording, publish_status: Callable[[], None]) -> Callable[[SessionEnded], None]:
    def session_ended(o: SessionEnded) -> None:
        publish_status()
        recording.close(o.reason)
    return session_ended


class SessionOpener:
    """``SessionOpened``: the keeper's session start (its user and prior), then the session's own recording."""

    def __init__(self, cfg, *, session, keeper, recording, clock, xr, model_sha256: str | None):
        self.cfg, self.session, self.keeper, self.recording, self.clock, self.xr = cfg, session, keeper, recording, clock, xr
        self.model_sha256 = model_sha256

    def __call__(self, o: SessionOpened) -> None:
        self.keeper.start_session(o.args)
        sid = self.session.session_id
        self.xr.new_recording()
        meta = session_metadata(self.cfg, log_time_offset_ns=self.clock.wall_offset, model_sha256=self.model_sha256 or "",
                                method=self.cfg.session.method, session_id=sid or "")
        self.recording.open(Path(self.cfg.recording.dir) / f"{self.cfg.station}-{sid}.mcap", meta)


class PosePublisher:
    """``Published``: the base pose out on zenoh and into the file; a final one made the calibration."""

    def __init__(self, cfg, *, session, keeper, pubs: dict, recording, clock, memo, lock, estimator, notes,
                 model_sha256: str | None):
        self.cfg, self.session, self.keeper, self.pubs, self.recording, self.clock = cfg, session, keeper, pubs, recording, clock
        self.memo, self._lock, self.estimator, self.notes, self.model_sha256 = memo, lock, estimator, notes, model_sha256

    def __call__(self, o: Published) -> None:
        est, final = o.estimate, o.final
        now = self.clock.now()
        session = self.session
        with self._lock:
            msg = payloads.base_pose_message(
                est, convention=self.cfg.xr.world_convention, station=self.cfg.station,
                session_id=session.session_id or "", n_presses=len(session.presses), final=final,
                t_ns=now, unix_time_ns=self.clock.unix(now),
                model_sha256=(est.extras or {}).get("model_sha256") or self.model_sha256)
            timing = self._timing(o)
            if timing:
                msg["timing"] = timing
            self.keeper.published(est, msg, final=final)
        self.pubs["base_pose"].put(payloads.encode(msg))
        if final:
            self.keeper.store()
        self.recording.log("/base_pose", msg, now)
        self.recording.pose("/pose/base", est.pose, FRAMES["world"], FRAMES["device"], now)
        tensor = self.network_input(list(session.presses))
        if tensor is not None:
            self.recording.log("/network/input", {"shape": list(tensor.shape), "values": tensor.tolist(),
                                                  "model_sha256": self.model_sha256, "n_presses": len(session.presses)}, now)
        log.info("base pose published (%d presses, final=%s)", msg["n_presses"], final)

    def _timing(self, o: Published) -> dict | None:
        if o.press is None:
            return None
        memo = self.memo
        return {"press_t_ns": int(o.press.host_time_ns), "ready_t_ns": int(o.ready_ns),
                "estimate_started_t_ns": int(memo.last_started_ns), "estimate_ms": round(memo.last_ms, 3),
                "estimate_cpu_ms": round(memo.last_cpu_ms, 3), "speculative": memo.last_hit}

    def network_input(self, presses) -> np.ndarray | None:
        """The tensor the network ran on (its own public encoder), None for other methods."""
        input_tensor = getattr(self.estimator, "input_tensor", None)
        if input_tensor is None or not presses:
            return None
        try:
            return input_tensor(presses)
        except Exception as exc:
            self.notes.internal_error("network input for the record", exc)
            return None
