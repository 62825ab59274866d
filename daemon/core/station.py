"""The station's rules in one synchronous core: no threads, no I/O, no clock of its own.

It takes what the station hears — stylus states, button edges and events, XR samples, session
commands — and ``advance(now)``; it returns what the station must do about it, as outputs
(``Captured``, ``Published``, ``CommandDone``, ``SessionOpened``, ``SessionEnded``, ``Note``,
``Reset``, ``CheckPress``, ``CheckCaptured``). It never calls the host back: what the host knows
and the core needs (whether a button-1 press outside a session is a check press) comes in as an
argument. The daemon (``service.Daemon``) wraps it with threads, zenoh and the recorder; replay
(``replay.replay``) feeds it a recording. So a recorded session replays under the very rules that
made it, and a golden test tests the daemon's own logic.

The rules:
- a stylus state is filed under its device time on the host clock (``streams.DeviceClock``:
  min-delay offset, never later than its read, never more than 1 s earlier; reset on reconnect);
- button 1 down is a press at its edge's mapped time; while no session collects, it is a check
  press when the host says presses now are (``check_presses``: a calibration the drift watch
  watches), else it starts a session (``session.auto_start``), else it is ignored with a note;
- button 2 clicked finishes the session, held ``cancel_hold_s`` cancels it (``Button2Gesture``);
- a press is captured once its windows are complete (``Capturer.ready``) or its wait ran out,
  in press order, and judged at the earlier of ``now`` and its deadline; a finish first judges
  the presses still pending; ``advance(now, force=True)`` judges them on what is there (stop);
- check presses wait in a queue of their own, are captured the same way once ready (after the
  session's presses, against no accepted press) and handed out as ``CheckCaptured`` for the host's
  drift watch to judge; a session start captures those still waiting first, a reset drops them.

Times are host CLOCK_MONOTONIC ns (int); poses are T_W_D in internal {W}, metres.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Callable

from hapticalign.core import Estimate, Press, StylusState
from hapticalign.daemon.core.capture import Capturer, CaptureResult, PressTrigger
from hapticalign.daemon.core.controls import Button2Gesture, run_command
from hapticalign.daemon.core.session import CalibrationSession
from hapticalign.daemon.core.streams import DeviceClock
from hapticalign.errors import EstimationError, InputError


# ----------------------------------------------------------------------------- outputs

@dataclass(frozen=True)
class Captured:
    """Press ``index`` of the session was judged at ``ready_ns``; ``presses``: the accepted ones
    since (this one included when accepted), ``estimate`` the estimate it led to (or None)."""

    index: int
    result: CaptureResult
    presses: tuple[Press, ...]
    estimate: Estimate | None
    ready_ns: int


@dataclass(frozen=True)
class Published:
    """An estimate to publish as the base pose. ``press`` is the trigger that led to it (None for a
    finish command's estimate); ``ready_ns`` when that press's capture was taken."""

    estimate: Estimate
    final: bool
    press: PressTrigger | None = None
    ready_ns: int | None = None


@dataclass(frozen=True)
class CommandDone:
    """A session command ran (``ok``) or was refused (``error``), at ``t_ns``."""

    command: str
    source: str
    ok: bool
    error: str
    t_ns: int


@dataclass(frozen=True)
class SessionOpened:
    """A session started (``session_id``); ``args`` are its start command's (e.g. ``user``)."""

    session_id: str
    args: dict | None


@dataclass(frozen=True)
class SessionEnded:
    """The session ended: finished (``count``, ``sigma``, a finish's source), ``cancel`` or ``reset``."""

    reason: str


@dataclass(frozen=True)
class Note:
    """Something the operator should read in the status (and the log)."""

    text: str


@dataclass(frozen=True)
class Reset:
    """The calibration is forgotten (``reset``): nothing may be published from it any more."""


@dataclass(frozen=True)
class CheckPress:
    """A button-1 press outside a session was taken as a check press; it waits for its samples."""

    trigger: PressTrigger


@dataclass(frozen=True)
class CheckCaptured:
    """A check press was captured (``result``); ``waiting``: the check presses still waiting after it."""

    result: CaptureResult
    waiting: int


# ----------------------------------------------------------------------------- the core

class StationCore:
    """One station's calibration rules (see the module doc).

    ``estimate`` turns accepted presses into an Estimate (an estimator's ``estimate``, or the
    daemon's ``EstimateMemo``).

    Threads: ``on_state``, ``on_edge``, ``button_time`` and ``on_connection`` belong to the device
    reader's side; everything else to one other thread (the daemon's worker). The stylus history
    and the sample buffers take care of their own locking.
    """

    def __init__(self, cfg, estimate: Callable[[list], Estimate]):
        self.cfg = cfg
        self.capturer = Capturer.from_config(cfg)
        self.hmd, self.fingertip, self.stylus = self.capturer.hmd, self.capturer.fingertip, self.capturer.stylus
        self.device_clock = DeviceClock(window_s=10.0)
        self.session = CalibrationSession(cfg.session, estimate)
        self.pending: deque[PressTrigger] = deque()
        self.checks: deque[PressTrigger] = deque()   # check presses waiting for their samples
        self.button2 = Button2Gesture(cfg.session)
        self._edge: tuple[int, int] | None = None   # (device ns, host ns) of the last button-1 edge

    # --------------------------------------------------------------- device side
    def on_state(self, s: StylusState) -> int:
        """File a stylus state; returns its device time on the host clock (ns)."""
        t = self.device_clock.observe(s.device_time_ns, s.host_time_ns)
        self.stylus.add(s, t)
        return t

    def on_connection(self, connected: bool) -> None:
        if connected:
            self.device_clock.reset()   # a replugged device may restart its clock

    def on_edge(self, button: int, pressed: bool, device_time_ns: int, host_time_ns: int, state=None) -> PressTrigger | None:
        """A raw (not yet debounced) edge: for button 1 down, the press it will be (to speculate on)."""
        if button != 1 or not pressed:
            return None
        t = self.device_clock.to_host(int(device_time_ns), int(host_time_ns))
        self._edge = (int(device_time_ns), t)
        return PressTrigger(t, int(device_time_ns), state)

    def button_time(self, device_time_ns: int, host_time_ns: int) -> int:
        """A button event's time on the host clock: its edge's, when the edge was seen."""
        edge = self._edge
        if edge is not None and edge[0] == int(device_time_ns):
            return edge[1]   # the time its edge was given: a speculative capture then matches
        return self.device_clock.to_host(int(device_time_ns), int(host_time_ns))

    # --------------------------------------------------------------- worker side
    def on_button(self, button: int, pressed: bool, t_ns: int, device_time_ns: int, state, now: int, *,
                  check_presses: bool = False) -> list:
        """A debounced button event at host time ``t_ns`` (``button_time``); ``check_presses``:
        a button-1 press outside a session is a check press."""
        if button == 1 and pressed:
            return self.press(PressTrigger(int(t_ns), int(device_time_ns), state), now, check_presses=check_presses)
        if button == 2:
            gesture = self.button2.update(bool(pressed), int(t_ns))
            if gesture is not None:
                return self.command(gesture[0], gesture[1], None, now)[1]
        return []

    def press(self, trigger: PressTrigger, now: int, *, check_presses: bool = False) -> list:
        out: list = []
        if self.session.state != "collecting":
            if check_presses:
                self.checks.append(trigger)
                return [CheckPress(trigger)]
            if not self.cfg.session.auto_start:
                return [Note("press ignored: no session; send cmd/start first")]
            out += self.command("start", "auto-start (button 1)", None, now)[1]
        self.pending.append(trigger)
        return out

    def command(self, name: str, source: str, args: dict | None, now: int) -> tuple[dict, list]:
        """Run one session command; returns (reply, outputs)."""
        out: list = []
        err = None
        s = self.session
        try:
            est = run_command(name, source, s, self.pending, lambda force: out.extend(self.advance(now, force=force)))
            if name == "start":
                out.extend(self._capture_checks(now, force=True))   # judged before the session's recording opens
                out.append(SessionOpened(s.session_id, args))
            elif name == "finish" and est is not None:
                out.append(Published(est, True))
            elif name == "reset":
                self.checks.clear()
                out.append(Reset())
        except (InputError, EstimationError) as exc:
            err = str(exc)
        reply = {"ok": err is None, "command": name, "state": s.state, "session_id": s.session_id}
        if err:
            reply["error"] = err
        out.append(CommandDone(name, source, err is None, err or "", now))
        if err is None and name in ("cancel", "finish", "reset"):
            out.append(SessionEnded(name if name != "finish" else source))
        elif err:
            out.append(Note(f"{name} ({source}): {err}"))
        return reply, out

    def advance(self, now: int, force: bool = False) -> list:
        """Judge the pending presses that are ready at ``now`` (all of them with ``force``)."""
        out: list = []
        while self.pending:
            trigger = self.pending[0]
            if not force and not self.capturer.ready(trigger, now):
                break
            self.pending.popleft()
            if self.session.state != "collecting":
                continue
            ready_ns = min(now, self.capturer.deadline_ns(trigger))
            result = self.capturer.capture(trigger, self.session.presses)
            outcome = self.session.add(result)
            out.append(Captured(self.session.captures, result, tuple(self.session.presses), outcome.estimate, ready_ns))
            if outcome.estimate is not None:
                out.append(Published(outcome.estimate, outcome.finished, trigger, ready_ns))
            elif outcome.estimate_error:
                out.append(Note(f"estimate failed: {outcome.estimate_error}"))
            if outcome.finished:
                out.append(SessionEnded(outcome.finish_reason or "finished"))
        return out + self._capture_checks(now, force)

    def _capture_checks(self, now: int, force: bool) -> list:
        """Capture the check presses that are ready at ``now`` (all of them with ``force``)."""
        out: list = []
        while self.checks:
            trigger = self.checks[0]
            if not force and not self.capturer.ready(trigger, now):
                break
            self.checks.popleft()
            out.append(CheckCaptured(self.capturer.capture(trigger, []), len(self.checks)))
        return out
