"""The daemon records a user's grip rotation R_F_P (what ``deterministic`` needs) in their grip
profile: two ``geometric`` sessions of one simulated user whose grip is written out here, the
simulated Touch on a real pty, the headset on real zenoh, the profile read back as JSON.

The user's grip is set by hand: the fingertip frame {F} turned from the pen's {P} by the rotation
vector (15°, −6°, 10°) (R_P_F), so the grip rotation the profile must hold is its inverse, R_F_P =
the rotation vector (−15°, 6°, −10°); 19° from the identity the paper's chain assumes. With low
hand-tracking noise (1° orientation jitter, no orientation bias) and 1.5° of grip change per
press, 16 presses pin it to about 0.5° per axis, plus the calibrations' own rotation error."""
import json
import uuid

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from support.daemon_scene import XrFeeder
from support.daemon_process import DaemonProcess
from support.wait import until
from hapticalign.sim_devices.physical import NoiseProfile
from hapticalign.sim_devices.physical.scenario import Scenario
from hapticalign.sim_devices.physical.user import SimUser
from hapticalign.sim_devices.timeline import Timeline, TimelineScenario
from hapticalign.sim_devices.touch import SimTouch
from hapticalign.zenoh_config import loopback_endpoint
from support.daemon_scene import TOUCH_HZ, wait_ready
from support.station_client import StationClient

pytestmark = pytest.mark.timeout(180)

GRIP_ROTVEC_DEG = np.array([15.0, -6.0, 10.0])          # R_P_F of the simulated user
EXPECTED_R_F_P_ROTVEC_DEG = np.array([-15.0, 6.0, -10.0])   # its inverse: the same axis, the other way
USER = SimUser(head_height_m=0.46, arm_length_m=0.70, hmd_offset_H=np.array([0.010, 0.0, 0.020]),
               fingertip_offset_P=np.array([0.002, 0.019, -0.040]),
               fingertip_rotation_P=Rotation.from_rotvec(np.radians(GRIP_ROTVEC_DEG)),
               press_offset_std_m=0.001, press_rotation_std_deg=1.5)


def test_two_sessions_of_a_user_store_their_grip_rotation(tmp_path):
    ep, link = loopback_endpoint(), tmp_path / "touch"
    station = "g" + uuid.uuid4().hex[:8]
    prefix = f"hapticalign/{station}"
    daemon = DaemonProcess(tmp_path, device=str(link), endpoint=ep, station=station,
                           toml="[session]\nfinish_count = 8\n")
    client = StationClient(ep, prefix)
    touch = feeder = None
    profile = tmp_path / "records" / "grip" / "ada.json"
    try:
        for k, seed in enumerate((31, 32)):
            sc = Scenario(seed, n_presses=8, noise=NoiseProfile.low(), user=USER, move_s=(0.5, 0.8))
            timeline = Timeline(sc.duration_s)
            view = TimelineScenario(sc, timeline, 0)
            if touch is not None:        # the next session's scene on the same pty
                touch.stop()
                feeder.stop()
            touch = SimTouch(view, rate_hz=TOUCH_HZ, clock="monotonic", loop=False, link=str(link))
            touch.start()
            view.origin_ns = touch.started_ns
            feeder = XrFeeder(sc, prefix, ep, timeline=timeline, world_id="anchor-G", run_on=True).start()
            wait_ready(client, daemon)
            n_final = sum(m["final"] for _, m in client.msgs["base_pose"])
            ok, reply = client.get("cmd/start", payload=json.dumps({"user": "ada"}))
            assert ok, reply
            timeline.release()
            until(lambda: sum(m["final"] for _, m in client.msgs["base_pose"]) > n_final, sc.duration_s + 15,
                   f"session {k + 1}'s final pose")
            until(lambda: profile.exists() and len(json.loads(profile.read_text())["sessions"]) == k + 1, 5,
                   f"session {k + 1} in the profile")
        grip = json.loads(profile.read_text())
        assert grip["n_rotation_sessions"] == 2 and all(s.get("rotation_F_P") for s in grip["sessions"]), grip
        got = Rotation.from_quat(grip["rotation_F_P"])
        expected = Rotation.from_rotvec(np.radians(EXPECTED_R_F_P_ROTVEC_DEG))
        err_deg = np.degrees((got * expected.inv()).magnitude())
        assert err_deg < 2.0, (err_deg, got.as_rotvec(degrees=True))
        # each session alone: within 3° of it, and its σ no smaller than the per-press spread allows
        for s in grip["sessions"]:
            one = np.degrees((Rotation.from_quat(s["rotation_F_P"]) * expected.inv()).magnitude())
            assert one < 3.0 and min(s["rotation_std_deg"]) > 0.2, s
        # the profile's σ says at least what differs between sessions (τ_R = 3°, over √2 sessions)
        assert min(grip["rotation_std_deg"]) >= 3.0 / np.sqrt(2) * 0.99
        ok, st = client.get("status")
        assert ok and st["grip_profile"]["n_sessions"] == 2
    finally:
        if feeder is not None:
            feeder.stop()
        if touch is not None:
            touch.stop()
        client.close()
        if daemon.proc.poll() is None:
            assert daemon.terminate() == 0, daemon.log_text()[-3000:]


def test_a_deterministic_session_runs_with_the_users_stored_grip(tmp_path):
    from hapticalign.daemon.calibration import grip_profile
    from hapticalign.daemon.wire.config import load_config
    from hapticalign.daemon.service.daemon import Daemon
    from hapticalign.models.estimators.deterministic import DeterministicEstimator

    # ada's profile: one session, offset o = (10, 20, 30) mm, R_F_P = 90° about z of {P}
    s = np.sqrt(0.5)
    grip_profile.add_session(tmp_path, "ada", [0.010, 0.020, 0.030], [0.003] * 3, "s1",
                             [0.0, 0.0, s, s], [2.0, 2.0, 2.0])
    f = tmp_path / "d.toml"
    f.write_text(f'[session]\nmethod = "deterministic"\nstate_dir = "{tmp_path}"\n[recording]\nenabled = false\n')
    est = DeterministicEstimator()
    d = Daemon(load_config(f, environ={}), estimator=est)
    try:
        d.keeper.start_session({"user": "ada"})
        ada = d.keeper.session_estimator
        # T_F_P = (R_F_P, −R_F_P o): 90° about z takes (10, 20, 30) mm to (−20, 10, 30) mm
        assert np.allclose(ada.T_F_P.rotation.as_quat(), [0.0, 0.0, s, s], atol=1e-9)
        assert np.allclose(ada.T_F_P.translation, [0.020, -0.010, -0.030], atol=1e-9)
        # and its σ is the profile's prior, not the nominal grip's 12°: one session of 2° with τ_R = 3°
        # between sessions is a profile of √(2² + 3²) = 3.606°, a prior of √(3.606² + 3²) = 4.690° for the
        # next session; the offset likewise: 3 mm, τ = 1.5 mm: √(3² + 1.5² + 1.5²) = 3.674 mm
        assert np.degrees(np.sqrt(ada.grip_var)) == pytest.approx(np.sqrt(2.0**2 + 3.0**2 + 3.0**2), rel=1e-6)
        assert np.allclose(np.sqrt(ada.offset_var), np.sqrt(3.0**2 + 1.5**2 + 1.5**2) * 1e-3)
        # a user with no profile: the paper's pen grip again (R_F_P = I, the nominal offset)
        d.keeper.start_session({"user": "bob"})
        bob = d.keeper.session_estimator
        assert np.allclose(bob.T_F_P.rotation.as_quat(), [0, 0, 0, 1]) and np.allclose(bob.offset_P, [0.0, 0.014, -0.036])   # 6 mm stylus radius + 8 mm
    finally:
        d.recording.stop()
