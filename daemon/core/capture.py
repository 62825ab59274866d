"""One capture: a button-1 press turned into a core.Press, or rejected with a reason.

Times are host-clock ns (XR samples mapped onto it, see streams.ClockOffset); positions are in
the internal world frame {W}, metres. At a press at host time T the stylus state is the one at T
(the button event carries it) unless ``before`` pairs another (below). Hand tracking shows the
hand ``hand_lag`` late: the fingertip sample stamped t shows the hand at t - hand_lag.
``capture.align`` picks which samples describe the fingertip at the press, and which stylus state
is paired with them:

- ``before`` (default): no sample after T is needed, so the pose follows the press by the
  debounce and the estimate. The fingertip and HMD samples are those stamped in [T - window, T];
  they show the hand over [T - hand_lag - window, T - hand_lag], not at T. The stylus pose that
  goes with them is therefore the one at the median time those samples show (their median stamp
  minus hand_lag), not the button event's: the finger holds the stylus, so fingertip and stylus
  seen at one instant are a true pair even while the hand drifts (at 2 cm/s, pairing with the
  stylus at T instead would be off by 2 cm/s × (hand_lag + window/2) = 1.8 mm). Where frames were
  lost and the history's state at that instant is further from it than T is, the press's state
  stays. The stylus must
  be still over [T - hand_lag - window, T], everything those fingertip samples show up to the
  press (or [T - speed_window, T] when that is longer).
- ``centred``: the fingertip is the median of the tracked samples stamped within ±window/2 of
  T + hand_lag (they show the hand at T ± window/2); the HMD likewise around T + hmd_lag; the
  stylus speed is checked within ±speed_window of T. The capture can only be judged once samples
  from after the press are in (≈ T + hand_lag + window/2 and T + speed_window: ~100 ms).

Every window is a (start, end) pair from ``Capturer.windows``; its target time, for ``stale`` and
the record, is its centre. A capture is rejected, never silently used, when (checked in this
order):

- ``stale``: no fingertip or HMD sample within ``stale_ms`` of its target time (stream stopped,
  or a clock that does not fit), or no stylus states around the press;
- ``hand_untracked``: fewer than half the fingertip samples in the window are tracked (with
  confidence >= min_confidence);
- ``moving``: the stylus moved faster than ``max_speed_m_s`` within the speed interval (the
  paper's §5 failure: a hand moving during the press spoils fingertip tracking);
- ``too_close``: the fingertip is closer than ``min_separation_m`` (3.2 cm, paper §3.4) to an
  accepted press.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import Press, StylusState
from hapticalign.daemon.wire.config import CaptureConfig, XrConfig
from hapticalign.daemon.wire.payloads import WorldSample
from hapticalign.daemon.core.clock_guard import ClockRules
from hapticalign.daemon.core.streams import ClockOffset, SampleBuffer
from hapticalign.drivers.history import StylusHistory

REJECT_REASONS = ("stale", "hand_untracked", "moving", "too_close")


@dataclass
class PressTrigger:
    """A button-1 press waiting to be captured (host / device clocks, ns)."""

    host_time_ns: int
    device_time_ns: int
    state: StylusState | None


@dataclass
class CaptureResult:
    """The decision for one press: ``press`` when accepted, ``reason`` / ``detail`` when not.

    ``info`` holds what was measured (sample counts, speeds, distances, window times) for the
    session record.
    """

    trigger: PressTrigger
    accepted: bool
    press: Press | None = None
    reason: str | None = None
    detail: str = ""
    info: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        out = {
            "host_time_ns": int(self.trigger.host_time_ns),
            "device_time_ns": int(self.trigger.device_time_ns),
            "accepted": self.accepted,
            "reason": self.reason,
            "detail": self.detail,
            "info": self.info,
        }
        if self.press is not None:
            out["press"] = self.press.to_json()
        return out


@dataclass(frozen=True)
class CaptureWindows:
    """For one press: the host-time spans (start, end; ns, both included) whose fingertip and HMD
    samples are taken, and the one the stylus must be still over."""

    fingertip: tuple[int, int]
    hmd: tuple[int, int]
    speed: tuple[int, int]


class Capturer:
    """Turns PressTriggers into CaptureResults from the stream buffers (internal {W}, metres)."""

    def __init__(self, capture: CaptureConfig, xr: XrConfig, *, fingertip: SampleBuffer, hmd: SampleBuffer, stylus: StylusHistory):
        self.cfg = capture
        self.xr = xr
        self.fingertip = fingertip
        self.hmd = hmd
        self.stylus = stylus

    @classmethod
    def from_config(cls, cfg) -> "Capturer":
        """A capturer over fresh stream histories sized and clocked from a ``DaemonConfig``
        (``xr.clock``, ``xr.buffer_seconds``, ``device.ring_seconds``): the daemon's and replay's."""
        fixed = 0 if cfg.xr.clock == "host" else None
        # a sample later than any capture waits for (capture.max_wait_ms) is refused as late
        rules = ClockRules(late_s=max(ClockRules.late_s, cfg.capture.max_wait_ms / 1000.0))
        return cls(cfg.capture, cfg.xr,
                   fingertip=SampleBuffer("fingertip", keep_s=cfg.xr.buffer_seconds, clock=ClockOffset(fixed_ns=fixed, rules=rules)),
                   hmd=SampleBuffer("hmd", keep_s=cfg.xr.buffer_seconds, clock=ClockOffset(fixed_ns=fixed, rules=rules)),
                   stylus=StylusHistory(keep_s=max(cfg.device.ring_seconds, 2.0)))

    def windows(self, t_ns: int) -> CaptureWindows:
        """The fingertip, HMD and stylus-speed intervals for a press at host time ``t_ns``."""
        lag_f, lag_h = int(self.xr.hand_lag_ms * 1e6), int(self.xr.hmd_lag_ms * 1e6)
        sw = int(self.cfg.speed_window_ms * 1e6)
        if self.cfg.align == "before":
            w = int(self.cfg.window_ms * 1e6)
            return CaptureWindows(fingertip=(t_ns - w, t_ns), hmd=(t_ns - w, t_ns),
                                  speed=(t_ns - max(lag_f + w, sw), t_ns))
        half = int(self.cfg.window_ms * 0.5e6)
        tf, th = t_ns + lag_f, t_ns + lag_h
        return CaptureWindows(fingertip=(tf - half, tf + half), hmd=(th - half, th + half),
                              speed=(t_ns - sw, t_ns + sw))

    def targets(self, t_ns: int) -> tuple[int, int]:
        """Host times the fingertip and HMD windows are centred on."""
        win = self.windows(t_ns)
        return _centre(win.fingertip), _centre(win.hmd)

    def ready(self, trigger: PressTrigger, now_ns: int) -> bool:
        """True once every window is complete or the wait ran out.

        A stream's window is complete when a sample past its end is in, or when the newest sample
        is so close to the end that the stream's next one (a period later, see ``_complete``)
        must fall after it: waiting for that next sample would add up to a whole period (33 ms
        for 30 Hz hand tracking) without adding anything to the window. The stylus must reach
        the end of the speed interval.
        """
        if now_ns >= self.deadline_ns(trigger):
            return True
        win = self.windows(trigger.host_time_ns)
        ns = self.stylus.newest_host_ns()
        return (ns is not None and ns >= win.speed[1]) and _complete(self.fingertip, win.fingertip[1]) and _complete(self.hmd, win.hmd[1])

    def stylus_due_ns(self, trigger: PressTrigger) -> int:
        """Host time of the last stylus state the speed check needs (the speed interval's end)."""
        return self.windows(trigger.host_time_ns).speed[1]

    def deadline_ns(self, trigger: PressTrigger) -> int:
        """Host time after which the capture is judged with whatever samples are in."""
        win = self.windows(trigger.host_time_ns)
        return max(win.fingertip[1], win.hmd[1]) + int(self.cfg.max_wait_ms * 1e6)

    def _window(self, buf: SampleBuffer, span: tuple[int, int]) -> tuple[list[WorldSample], int | None]:
        samples = buf.window(*span)
        if samples:
            return samples, 0
        near, dist = buf.nearest(_centre(span))
        if near is not None and dist <= int(self.cfg.stale_ms * 1e6):
            return [near], dist
        return [], dist

    def capture(self, trigger: PressTrigger, accepted: Sequence[Press]) -> CaptureResult:
        t = trigger.host_time_ns
        win = self.windows(t)
        info: dict = {"fingertip_target_ns": _centre(win.fingertip), "hmd_target_ns": _centre(win.hmd)}
        info["align"] = self.cfg.align

        def reject(reason: str, detail: str) -> CaptureResult:
            return CaptureResult(trigger, False, reason=reason, detail=detail, info=info)

        fing, fdist = self._window(self.fingertip, win.fingertip)
        hmd, hdist = self._window(self.hmd, win.hmd)
        info.update(fingertip_samples=len(fing), hmd_samples=len(hmd))
        if not fing:
            return reject("stale", _stale_text("fingertip", fdist, self.cfg.stale_ms))
        if not hmd:
            return reject("stale", _stale_text("HMD", hdist, self.cfg.stale_ms))
        state = trigger.state or self.stylus.state_at(t)
        speed = self.stylus.max_speed(*win.speed)
        if state is None or speed is None:
            return reject("stale", "no stylus states around the press")

        good = [s for s in fing if s.tracked and (s.confidence is None or s.confidence >= self.xr.min_confidence)]
        info["fingertip_tracked"] = len(good)
        if len(good) * 2 < len(fing) or not good:
            return reject("hand_untracked", f"hand not tracked at the press: {len(good)} of {len(fing)} fingertip samples tracked; keep the hand in view")

        info["max_speed_m_s"] = round(speed, 5)
        if speed > self.cfg.max_speed_m_s:
            return reject("moving", f"stylus moved at {speed * 100:.1f} cm/s around the press (limit {self.cfg.max_speed_m_s * 100:.1f} cm/s); hold still while pressing")

        if self.cfg.align == "before":
            # the stylus as it was when the hand looked as these samples show it (module docstring)
            off = self.fingertip.clock.offset_ns or 0
            shown = int(np.median([s.source_time_ns + off for s in good])) - int(self.xr.hand_lag_ms * 1e6)
            paired = self.stylus.state_at(shown)
            # a gap in the stylus stream (frames lost) can leave only a state further from that
            # instant than the press itself is: then the press's own state is the nearer one
            if paired is not None and abs(shown - paired.host_time_ns) <= abs(t - shown):
                state = paired

        fingertip = np.median(np.array([s.position for s in good]), axis=0)
        hmd_pos = np.median(np.array([s.position for s in hmd]), axis=0)
        oris = [s.orientation for s in good if s.orientation is not None]
        f_ori = Rotation.concatenate(oris).mean() if oris else None

        if accepted:
            d = np.linalg.norm(np.array([p.fingertip_position for p in accepted]) - fingertip, axis=1)
            k = int(np.argmin(d))
            info["nearest_accepted_m"] = round(float(d[k]), 5)
            if d[k] < self.cfg.min_separation_m:
                return reject("too_close", f"{d[k] * 100:.1f} cm from accepted press {k + 1} (at least {self.cfg.min_separation_m * 100:.1f} cm); press somewhere else")

        press = Press(
            hmd_position=hmd_pos,
            fingertip_position=fingertip,
            pen_position=np.asarray(state.position, dtype=float),
            pen_orientation=state.orientation,
            fingertip_orientation=f_ori,
            device_time_ns=int(trigger.device_time_ns or state.device_time_ns),
            host_time_ns=int(t),
        )
        return CaptureResult(trigger, True, press=press, info=info)


# The next sample counts as certain to fall past a window's end when the newest lies within this
# fraction of a period of it: real frame times jitter by a small part of a period, not by three quarters.
_PERIOD_MARGIN = 0.25
# Source-time span (ns) of recent samples the period is taken from (median interval).
_PERIOD_SPAN_NS = 300_000_000


def _complete(buf: SampleBuffer, end_ns: int) -> bool:
    """True when no sample still to come can fall at or before ``end_ns`` (host clock).

    Either a sample past the end is in, or the newest is within ``_PERIOD_MARGIN`` of a period of
    the end: samples come in source-time order at the stream's period (median interval of the
    recent ones), so the next one lands past the end. A stream that stalled or has fewer than
    three recent samples waits for a sample past the end, as before.
    """
    newest = buf.newest_host_ns()
    if newest is None:
        return False
    if newest > end_ns:
        return True
    recent = buf.window(newest - _PERIOD_SPAN_NS, newest)
    if len(recent) < 3:
        return False
    period = float(np.median(np.diff([s.source_time_ns for s in recent])))
    return period > 0 and newest + (1.0 - _PERIOD_MARGIN) * period > end_ns


def _centre(span: tuple[int, int]) -> int:
    return (span[0] + span[1]) // 2


def _stale_text(what: str, dist_ns: int | None, stale_ms: float) -> str:
    if dist_ns is None:
        return f"no {what} samples received yet; is the XR app publishing?"
    return f"nearest {what} sample is {dist_ns / 1e6:.0f} ms from the press (limit {stale_ms:.0f} ms); stream stopped or late"
