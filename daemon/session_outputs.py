"""What the daemon does with the station core's outputs: publish on zenoh, record, tell the
lifecycle. A mixin of ``service.Daemon``, run on the worker thread.

- ``Captured``: the ``/capture`` record and, when accepted, the press markers for Foxglove's 3D panel;
- ``Published``: the ``base_pose`` message (with the press's timing), its record, the Foxglove
  pose, the network's input tensor; a final one becomes the calibration (stylus projection,
  lifecycle binding, stored after it was put);
- ``CommandDone``: the ``/command`` record; ``SessionOpened``: the lifecycle's start and a new
  recording; ``SessionEnded``: the last status into the file, then the file closed;
- ``Note``: the status's ``last_error`` and the log; ``Reset``: the calibration forgotten.
"""
from __future__ import annotations

import logging
from dataclasses import replace
from pathlib import Path

import numpy as np

from hapticalign.core import Estimate, Pose
from hapticalign.daemon import payloads
from hapticalign.daemon.calibration_life import CurrentCalibration
from hapticalign.daemon.station import Captured, CommandDone, Note, Published, Reset, SessionEnded, SessionOpened
from hapticalign.recording.foxglove_scene import MARKERS_TOPIC, press_markers
from hapticalign.recording.metadata import session_metadata

log = logging.getLogger("hapticalign.daemon")

# Foxglove frame names for the 3D view.
FRAMES = {"world": "world", "device": "device", "stylus": "stylus", "hmd": "hmd", "fingertip": "fingertip",
          "sim_truth": "device_sim_truth", "xr_ground_truth": "device_ground_truth"}


class SessionOutputsMixin:
    def _apply(self, outputs: list) -> None:
        for o in outputs:
            if isinstance(o, Captured):
                self._on_captured(o)
            elif isinstance(o, Published):
                self._publish_estimate(o.estimate, final=o.final, timing=self._timing(o))
            elif isinstance(o, CommandDone):
                self._record("/command", {"command": o.command, "source": o.source, "ok": o.ok, "error": o.error,
                                          "host_time_ns": o.t_ns}, o.t_ns)
            elif isinstance(o, SessionOpened):
                self._life_start_session(o.args)
                self._open_recording()
            elif isinstance(o, SessionEnded):
                self._publish_status()
                self.recording.close(o.reason)
            elif isinstance(o, Note):
                self._status_note(o.text)
            elif isinstance(o, Reset):
                self._set_current(CurrentCalibration())
                self._life_reset()
        if outputs:
            self._status_dirty.set()

    def _on_captured(self, o: Captured) -> None:
        result = o.result
        self._record("/capture", {"index": o.index, **result.to_json()}, o.ready_ns)
        if result.accepted:     # each press drawn in Foxglove's 3D panel, with its residual once estimated
            est = o.estimate
            self._record(MARKERS_TOPIC, press_markers(list(o.presses), frame_id=FRAMES["world"], time_ns=self._unix(o.ready_ns),
                                                      T_W_D=None if est is None else est.pose,
                                                      residuals_m=None if est is None else est.residuals_m), o.ready_ns)
        else:
            log.info("press %d rejected (%s): %s", o.index, result.reason, result.detail)

    def _timing(self, o: Published) -> dict | None:
        if o.press is None:
            return None
        memo = self.memo
        return {"press_t_ns": int(o.press.host_time_ns), "ready_t_ns": int(o.ready_ns),
                "estimate_started_t_ns": int(memo.last_started_ns), "estimate_ms": round(memo.last_ms, 3),
                "estimate_cpu_ms": round(memo.last_cpu_ms, 3), "speculative": memo.last_hit}

    def _publish_estimate(self, est: Estimate, *, final: bool, timing: dict | None) -> None:
        now = self._now()
        session = self.core.session
        with self._lock:
            msg = payloads.base_pose_message(
                est, convention=self.cfg.xr.world_convention, station=self.cfg.station,
                session_id=session.session_id or "", n_presses=len(session.presses), final=final,
                t_ns=now, unix_time_ns=self._unix(now),
                model_sha256=(est.extras or {}).get("model_sha256") or self.model_sha256)
            if timing:
                msg["timing"] = timing
            if final:
                self._life_final(est, msg)
                self._set_current(CurrentCalibration(est, msg, payloads.StylusProjector(est.pose, self.cfg.xr.world_convention)))
            else:
                self._set_current(replace(self.current, message=msg))
        self._pubs["base_pose"].put(payloads.encode(msg))
        if final:
            self._life_store()
        self._record("/base_pose", msg, now)
        self._record_pose("/pose/base", est.pose, "world", "device", now)
        tensor = self._network_input(list(session.presses))
        if tensor is not None:
            self._record("/network/input", {"shape": list(tensor.shape), "values": tensor.tolist(),
                                            "model_sha256": self.model_sha256, "n_presses": len(session.presses)}, now)
        log.info("base pose published (%d presses, final=%s)", msg["n_presses"], final)

    def _network_input(self, presses) -> np.ndarray | None:
        """The tensor the network ran on (its own public encoder), None for other methods."""
        input_tensor = getattr(self._estimator, "input_tensor", None)
        if input_tensor is None or not presses:
            return None
        try:
            return input_tensor(presses)
        except Exception as exc:
            self._internal_error("network input for the record", exc)
            return None

    # ------------------------------------------------------------------ recording
    def _open_recording(self) -> None:
        sid = self.core.session.session_id
        self._malformed_recorded = 0
        meta = session_metadata(self.cfg, log_time_offset_ns=self._wall_offset, model_sha256=self.model_sha256 or "",
                                method=self.cfg.session.method, session_id=sid or "")
        self.recording.open(Path(self.cfg.recording.dir) / f"{self.cfg.station}-{sid}.mcap", meta)

    def _record(self, topic: str, msg, t_ns: int) -> None:
        self.recording.log(topic, msg, t_ns)

    def _record_pose(self, topic: str, pose: Pose, parent: str, child: str, t_ns: int) -> None:
        self.recording.pose(topic, pose, FRAMES[parent], FRAMES[child], t_ns)
