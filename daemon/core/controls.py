"""The session's controls as the daemon runs them and replay re-runs them: the button-2 gesture and
the four session commands (start, cancel, finish, reset).

Both the service (live, on its worker thread) and ``daemon.replay`` (offline, from recorded events)
call these, so a recorded session replays under exactly the rules that produced it; what each adds
around a command (opening a recording, publishing, noting an estimate) stays with it.
"""
from __future__ import annotations

from collections import deque
from typing import Callable

from hapticalign.core import Estimate
from hapticalign.errors import InputError

COMMANDS = ("start", "cancel", "finish", "reset")


class Button2Gesture:
    """Button 2 on the stylus: a click finishes the session, a hold of ``cancel_hold_s`` or more
    cancels it. ``session_cfg`` is read at each release, so a SIGHUP reload takes effect at once."""

    def __init__(self, session_cfg) -> None:
        self.session_cfg = session_cfg
        self.down_ns: int | None = None

    def update(self, pressed: bool, t_ns: int) -> tuple[str, str] | None:
        """Feed one button-2 edge at host time ``t_ns`` (int ns); on release, ``(command, source)``."""
        if pressed:
            self.down_ns = int(t_ns)
            return None
        if self.down_ns is None:
            return None   # a release whose press came before we started listening
        held_s = (int(t_ns) - self.down_ns) * 1e-9
        self.down_ns = None
        cmd = "cancel" if held_s >= self.session_cfg.cancel_hold_s else "finish"
        return cmd, f"button 2 ({'held' if cmd == 'cancel' else 'click'} {held_s:.2f} s)"


def run_command(name: str, source: str, session, pending: deque,
                process_pending: Callable[..., None]) -> Estimate | None:
    """Apply one session command to ``session`` (a ``CalibrationSession``) and its queue of
    ``pending`` presses; ``process_pending(force=True)`` judges those still waiting before a finish.

    Returns the final estimate of a ``finish`` (None for the other commands, and for a button-2
    click that comes after the session finished by itself). Raises InputError (or EstimationError
    from the session) naming why a command cannot be done.
    """
    if name == "start":
        if session.state == "collecting":
            raise InputError(f"session {session.session_id} is already collecting; cancel or finish it first")
        pending.clear()
        session.start()
    elif name == "cancel":
        session.cancel()
        pending.clear()
    elif name == "finish":
        if pending:
            process_pending(force=True)
        if session.state == "finished" and session.finish_reason in ("count", "sigma") and source.startswith("button 2"):
            return None   # the gesture came after the session finished by itself: nothing to do
        return session.finish(source)
    elif name == "reset":
        pending.clear()
        session.reset()
    else:
        raise InputError(f"unknown command {name!r}; expected one of {', '.join(COMMANDS)}")
    return None
