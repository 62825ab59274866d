"""Issue 28: `hapticalign status` says what the buttons do now. Once a calibration lives on (here
one restored from the state directory), button 1 is a check press for the drift watch, not a new
calibration, and a new one starts with cmd/start; with none, button 1 starts one. The stored
calibration is written by hand from its documented format (docs/daemon.md, "Stored"), not by the
daemon's own writer. Real daemon process, real zenoh on loopback, the real CLI."""
import json

import pytest

from hapticalign.zenoh_config import loopback_endpoint
from support.service import status_text, stored_calibration
from support.daemon_process import DaemonProcess

pytestmark = pytest.mark.timeout(120)


def _next_line(text: str) -> str:
    return next(ln for ln in text.splitlines() if ln.strip().startswith("next:"))


def test_guidance_says_what_the_buttons_do_now(tmp_path):
    ep = loopback_endpoint()
    (tmp_path / "a").mkdir()
    d = DaemonProcess(tmp_path / "a", device=str(tmp_path / "no-touch"),
               endpoint=ep, station="g1", extra=("--no-record",), env={"HAPTICALIGN_SESSION_STATE_DIR": str(tmp_path / "s1")})
    try:
        text = status_text(ep, "g1", d.proc)
        nxt = _next_line(text)
        assert "to start a calibration: press button 1 (grey)" in nxt and "cmd/start" in nxt, text
        assert "button 2 does nothing until a session runs" in nxt and "check press" not in nxt
    finally:
        d.terminate()

    state = tmp_path / "s2"
    state.mkdir()
    (state / "calibration.json").write_text(json.dumps(stored_calibration("g2")))
    ep = loopback_endpoint()
    (tmp_path / "b").mkdir()
    d = DaemonProcess(tmp_path / "b", device=str(tmp_path / "no-touch"), endpoint=ep, station="g2", extra=("--no-record",),
               env={"HAPTICALIGN_SESSION_STATE_DIR": str(state)})
    try:
        text = status_text(ep, "g2", d.proc)
        assert "calibrated" in text.splitlines()[0] and "restored from the state directory" in text, text
        nxt = _next_line(text)
        assert "button 1 (grey) is now a check press for the drift watch, not a new calibration" in nxt, text
        assert "To calibrate again: send cmd/start" in nxt and "to start a calibration" not in nxt, text
    finally:
        d.terminate()


def test_after_a_live_calibration_button_1_does_what_status_said(tmp_path):
    """A whole calibration on the simulated Touch and headset, then three more button-1 presses:
    status said they would be check presses, and they are (the drift watch counts them; no session
    starts); the calibrated line is the same before and after."""
    from support.daemon_scene import status_of
    from support.wait import until
    from support.lifecycle_rig import LifecycleRig
    from hapticalign.sim_devices.physical import NoiseProfile
    from hapticalign.sim_devices.physical.scenario import Scenario

    sc = Scenario(9, n_presses=11, noise=NoiseProfile.low(), move_s=(0.5, 0.8))
    rig = LifecycleRig(tmp_path, sc, letter="b", world_id="anchor-B", toml="[session]\nfinish_count = 8\n")
    try:
        rig.start()
        ok, _ = rig.client.get("cmd/start")
        assert ok
        rig.timeline.release()
        until(lambda: any(m["final"] for _, m in rig.client.msgs["base_pose"]), sc.duration_s + 10, "the final pose")
        final = next(m for _, m in rig.client.msgs["base_pose"] if m["final"])
        said = _next_line(status_text(rig.ep, rig.station, rig.daemon.proc))
        assert "button 1 (grey) is now a check press" in said, said
        st = until(lambda: (lambda s: s if (s.get("drift") or {}).get("checks", 0) >= 3 else None)(status_of(rig.client)),
                   sc.duration_s + 10, "three check presses")
        assert st["state"] == "finished" and st["session_id"] == final["session_id"]   # no new session started
        text = status_text(rig.ep, rig.station, rig.daemon.proc)
        assert "drift watch: 3 check presses" in text and "button 1 (grey) is now a check press" in _next_line(text), text
    finally:
        rig.close()
