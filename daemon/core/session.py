"""The calibration state machine and its guidance; no threads, no I/O (the service serialises calls).

States: ``idle`` -> ``collecting`` -> ``finished`` | ``cancelled`` (-> ``collecting`` again on
start, -> ``idle`` on reset). From the ``min_presses``-th accepted press on, every accepted press
is followed by an estimate; the session finishes by itself at ``finish_count`` accepted presses or
as soon as every per-axis position σ is below ``sigma_target_mm``, and on the finish command or
gesture once enough presses are in.

Guidance (paper §4): the z axis of {D} (depth, toward the user) has the smallest spread of
presses and the largest error, and likewise the stylus roll about its own axis; so the next-press
advice asks first for whatever of depth spread, roll spread and press count falls furthest short.
"""
from __future__ import annotations

import time
import uuid
from dataclasses import dataclass, field

import numpy as np

from hapticalign.core import Estimate, Press
from hapticalign.daemon.core.capture import CaptureResult
from hapticalign.daemon.wire.config import SessionConfig
from hapticalign.errors import EstimationError, InputError

STATES = ("idle", "collecting", "finished", "cancelled")
# Measured Touch reach along {D} z (m; docs/simulation.md: z −123…95 mm), shrunk to where a
# press is comfortable; used only to say "closer" or "farther".
_DEPTH_FRONT_M = 0.095 * 0.7
_DEPTH_BACK_M = -0.123 * 0.7


def roll_deg(press: Press) -> float:
    """Roll of the stylus about its own axis ({P} z), degrees: the last angle of intrinsic XYZ."""
    return float(np.degrees(press.pen_orientation.as_euler("XYZ")[2]))


def circular_spread_deg(angles_deg) -> float:
    """Width (deg) of the smallest arc holding every angle."""
    a = np.sort(np.mod(np.asarray(angles_deg, dtype=float), 360.0))
    if len(a) < 2:
        return 0.0
    gaps = np.diff(np.concatenate([a, [a[0] + 360.0]]))
    return float(360.0 - gaps.max())


@dataclass
class Outcome:
    """What one accepted or rejected capture did to the session."""

    result: CaptureResult
    estimate: Estimate | None = None
    estimate_error: str | None = None
    finished: bool = False
    finish_reason: str | None = None


@dataclass
class Rejection:
    index: int
    reason: str
    detail: str
    host_time_ns: int

    def to_json(self) -> dict:
        return {"index": self.index, "reason": self.reason, "detail": self.detail, "host_time_ns": self.host_time_ns}


@dataclass
class CalibrationSession:
    """One station's calibration state; ``estimate_fn(presses) -> Estimate`` is the configured estimator."""

    cfg: SessionConfig
    estimate_fn: object
    state: str = "idle"
    session_id: str | None = None
    presses: list[Press] = field(default_factory=list)
    rejections: list[Rejection] = field(default_factory=list)
    estimate: Estimate | None = None
    estimate_error: str | None = None
    finish_reason: str | None = None
    captures: int = 0

    # --- commands -------------------------------------------------------------------------
    def start(self) -> str:
        if self.state == "collecting":
            raise InputError(f"session {self.session_id} is already collecting; cancel or finish it first")
        self.state = "collecting"
        self.session_id = time.strftime("%Y%m%dT%H%M%S") + "-" + uuid.uuid4().hex[:6]
        self.presses, self.rejections = [], []
        self.estimate, self.estimate_error, self.finish_reason = None, None, None
        self.captures = 0
        return self.session_id

    def cancel(self) -> None:
        if self.state != "collecting":
            raise InputError(f"nothing to cancel: state is {self.state}")
        self.state = "cancelled"
        self.finish_reason = "cancelled"

    def finish(self, reason: str = "command") -> Estimate:
        """Finish now; needs ``min_presses`` accepted presses and an estimate."""
        if self.state != "collecting":
            raise InputError(f"nothing to finish: state is {self.state}")
        n = len(self.presses)
        if n < self.cfg.min_presses:
            raise InputError(f"cannot finish with {n} accepted presses; at least {self.cfg.min_presses} are needed")
        if self.estimate is None:
            self._estimate()
            if self.estimate is None:
                raise EstimationError(f"no estimate from {n} presses: {self.estimate_error}")
        self.state = "finished"
        self.finish_reason = reason
        return self.estimate

    def reset(self) -> None:
        self.state = "idle"
        self.session_id = None
        self.presses, self.rejections = [], []
        self.estimate, self.estimate_error, self.finish_reason = None, None, None
        self.captures = 0

    # --- captures -------------------------------------------------------------------------
    def add(self, result: CaptureResult) -> Outcome:
        """Record one capture decision; estimate from the min_presses-th accepted press on."""
        if self.state != "collecting":
            raise InputError(f"no session collecting (state {self.state})")
        self.captures += 1
        out = Outcome(result)
        if not result.accepted:
            self.rejections.append(Rejection(self.captures, result.reason or "rejected", result.detail, result.trigger.host_time_ns))
            return out
        self.presses.append(result.press)
        if len(self.presses) >= self.cfg.min_presses:
            self._estimate()
            out.estimate, out.estimate_error = self.estimate, self.estimate_error
            if self.estimate is not None:
                reason = self._finish_reason()
                if reason:
                    self.state = "finished"
                    self.finish_reason = reason
                    out.finished, out.finish_reason = True, reason
        return out

    def _estimate(self) -> None:
        try:
            self.estimate = self.estimate_fn(list(self.presses))
            self.estimate_error = None
        except (InputError, EstimationError) as exc:
            self.estimate_error = str(exc)

    def _finish_reason(self) -> str | None:
        if len(self.presses) >= self.cfg.finish_count:
            return "count"
        target = self.cfg.sigma_target_mm
        if target > 0 and self.estimate is not None:
            std = np.asarray(self.estimate.position_std_m, dtype=float)
            if np.all(np.isfinite(std)) and float(std.max()) * 1000.0 < target:
                return "sigma"
        return None

    # --- guidance -------------------------------------------------------------------------
    def guidance(self) -> dict:
        """What the next press should do (paper §4), as ``{"next": text, "hints": [...], ...}``."""
        n = len(self.presses)
        hints = []
        depth = roll = 0.0
        if self.state != "collecting":
            # Outside a session button 2 has nothing to finish or cancel. What button 1 does depends on
            # session.auto_start here, and on the drift watch's check presses, which the daemon's
            # lifecycle overrides this with (service_lifecycle.CalibrationKeeper.guidance).
            start = ("press button 1 (grey) with the index fingertip on it, or send cmd/start (`hapticalign cmd start`)"
                     if self.cfg.auto_start else
                     "send cmd/start (`hapticalign cmd start`; button 1 starts nothing: session.auto_start is off)")
            text = {
                "idle": f"to start a calibration: {start}",
                "finished": f"calibrated. To calibrate again: {start}",
                "cancelled": f"cancelled. To begin again: {start}",
            }[self.state] + "; button 2 does nothing until a session runs"
            return {"next": text, "hints": [], "presses_needed": 0}
        if n >= 1:
            z = np.array([p.pen_position[2] for p in self.presses])
            depth = float(np.ptp(z))
            roll = circular_spread_deg([roll_deg(p) for p in self.presses])
            if depth < self.cfg.depth_spread_target_m:
                closer = (_DEPTH_FRONT_M - z.max()) >= (z.min() - _DEPTH_BACK_M)
                where = "closer to you" if closer else "farther from you"
                hints.append({
                    "code": "depth",
                    "shortfall": 1.0 - depth / self.cfg.depth_spread_target_m if self.cfg.depth_spread_target_m else 0.0,
                    "text": f"press {where}: presses span {depth * 100:.1f} cm in depth so far, aim for {self.cfg.depth_spread_target_m * 100:.0f} cm",
                })
            if roll < self.cfg.roll_spread_target_deg:
                hints.append({
                    "code": "roll",
                    "shortfall": 1.0 - roll / self.cfg.roll_spread_target_deg if self.cfg.roll_spread_target_deg else 0.0,
                    "text": f"roll the stylus about its axis before the next press: rolls span {roll:.0f}° so far, aim for {self.cfg.roll_spread_target_deg:.0f}°",
                })
        needed = max(0, self.cfg.min_presses - n)
        if needed:
            hints.append({"code": "count", "shortfall": needed / self.cfg.min_presses,
                          "text": f"{needed} more press{'es' if needed > 1 else ''} needed before the first estimate"})
        hints.sort(key=lambda h: -h["shortfall"])
        if self.rejections and self.rejections[-1].index == self.captures:
            last = self.rejections[-1]
            lead = f"last press rejected ({last.reason}): {last.detail}"
        else:
            lead = None
        parts = [h["text"] for h in hints[:2]] or [f"press at another spot ({n} accepted, finishing at {self.cfg.finish_count})"]
        text = "; ".join(([lead] if lead else []) + parts)
        return {"next": text, "hints": hints, "presses_needed": needed,
                "depth_spread_m": round(depth, 4), "roll_spread_deg": round(roll, 1)}

    def snapshot(self) -> dict:
        return {
            "state": self.state,
            "session_id": self.session_id,
            "presses": {
                "accepted": len(self.presses),
                "rejected": len(self.rejections),
                "needed": max(0, self.cfg.min_presses - len(self.presses)),
                "finish_count": self.cfg.finish_count,
            },
            "rejections": [r.to_json() for r in self.rejections],
            "finish_reason": self.finish_reason,
            "estimate_error": self.estimate_error,
        }
