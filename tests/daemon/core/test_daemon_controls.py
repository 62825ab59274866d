"""The shared session controls: the button-2 gesture and the four commands, as service and replay use them."""
from collections import deque

import pytest

from hapticalign.daemon.wire.config import SessionConfig
from hapticalign.daemon.core.controls import Button2Gesture, run_command
from hapticalign.daemon.core.session import CalibrationSession
from hapticalign.errors import InputError


def test_click_finishes_hold_cancels_and_a_reload_applies_at_the_next_release():
    cfg = SessionConfig(cancel_hold_s=1.5)
    g = Button2Gesture(cfg)
    assert g.update(False, 5) is None                      # release without a press seen: nothing
    assert g.update(True, 0) is None
    assert g.update(False, 400_000_000) == ("finish", "button 2 (click 0.40 s)")
    g.update(True, 0)
    assert g.update(False, 1_500_000_000) == ("cancel", "button 2 (held 1.50 s)")
    cfg.cancel_hold_s = 0.3                                # what SIGHUP does to the live config
    g.update(True, 0)
    assert g.update(False, 400_000_000)[0] == "cancel"


def test_commands_follow_the_session_rules_and_name_what_cannot_be_done():
    session = CalibrationSession(SessionConfig(), lambda presses: None)
    pending, judged = deque(["press"]), []

    def process(force):
        judged.append(force)
        pending.clear()

    assert run_command("start", "zenoh", session, pending, process) is None
    assert session.state == "collecting" and not pending
    with pytest.raises(InputError, match="already collecting"):
        run_command("start", "zenoh", session, pending, process)
    pending.append("press")
    with pytest.raises(InputError, match="at least 6"):
        run_command("finish", "zenoh", session, pending, process)
    assert judged == [True]                                # presses still waiting were judged first
    run_command("cancel", "zenoh", session, pending, process)
    assert session.state == "cancelled"
    with pytest.raises(InputError, match="nothing to finish"):
        run_command("finish", "button 2 (click 0.20 s)", session, pending, process)
    run_command("reset", "zenoh", session, pending, process)
    assert session.state == "idle"
    with pytest.raises(InputError, match="unknown command 'explode'"):
        run_command("explode", "zenoh", session, pending, process)
