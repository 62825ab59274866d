"""The scripted, time-continuous calibration shared by the simulated Touch and headset."""
import json
import subprocess
import sys

import numpy as np
import pytest

from scipy.spatial.transform import Rotation

from hapticalign.core import Pose
from hapticalign.errors import InputError
from hapticalign.sim_devices.physical import BUTTON_1, BUTTON_2, NoiseProfile, Scenario, SimUser


def _speed(sc: Scenario, t: float, dt: float = 0.01) -> float:
    a, b = sc.stylus_pose(t - dt / 2).translation, sc.stylus_pose(t + dt / 2).translation
    return float(np.linalg.norm(b - a) / dt)


def test_the_hand_drifts_slowly_through_each_press_with_button_1_down_about_150_ms():
    sc = Scenario(1, n_presses=8)
    assert len(sc.press_times_s) == 8 and np.all(np.diff(sc.press_times_s) > 0.5)
    assert 0 < sc.press_times_s[0] and sc.press_times_s[-1] < sc.duration_s
    for i, tp in enumerate(sc.press_times_s):
        assert sc.buttons(tp) & BUTTON_1 and sc.buttons(tp + 0.14) & BUTTON_1
        assert not sc.buttons(tp - 0.01) & BUTTON_1 and not sc.buttons(tp + 0.16) & BUTTON_1
        # 2 cm/s at the press (PRESS_DRIFT_M_S), slower either side, nearly still at +-0.24 s
        assert _speed(sc, tp, dt=0.002) == pytest.approx(0.02, rel=0.02)
        assert _speed(sc, tp - 0.14) < 0.012 and _speed(sc, tp + 0.24) < 0.001
        assert np.allclose(sc.stylus_pose(tp).translation, sc.targets[i].T_D_P.translation)
    still = Scenario(1, n_presses=8, press_drift_m_s=0.0)
    for tp in still.press_times_s:
        for dt in (-0.24, 0.0, 0.24):
            assert _speed(still, tp + dt) < 1e-9
    # the drift does not change the rest of the world
    assert np.allclose(still.press_times_s, sc.press_times_s) and np.allclose(still.truth.translation, sc.truth.translation)
    # it moves in between
    mids = 0.5 * (sc.press_times_s[1:] + sc.press_times_s[:-1])
    assert all(_speed(sc, t) > 0.02 for t in mids)


def test_button_2_tap_at_the_end_unless_disabled():
    sc = Scenario(2)
    t = sc.end_tap_time_s
    assert t > sc.press_times_s[-1] and t < sc.duration_s
    assert sc.buttons(t + 0.05) == BUTTON_2
    assert all(not sc.buttons(x) & BUTTON_2 for x in np.arange(0, t, 0.01))
    assert Scenario(2, end_tap=False).end_tap_time_s is None


def test_moving_presses_pass_through_the_press_pose_at_speed():
    sc = Scenario(3, moving_press_indices=(2,))
    tp = sc.press_times_s[2]
    assert _speed(sc, tp) > 0.1  # m/s, twice the daemon's 5 cm/s "moving" limit
    # By hand: the pass swings the arm joints 0.12 rad either side of the press in 0.35 s on a
    # minimum-jerk profile, so at the press, its midpoint, the joints move at 1.875 × 0.24 / 0.35
    # rad/s, and the profile is point-symmetric about it.
    dt = 1e-4
    rate = np.linalg.norm(sc.joints(tp + dt / 2) - sc.joints(tp - dt / 2)) / dt
    assert rate == pytest.approx(1.875 * 0.24 / 0.35, rel=1e-4)
    for u in (0.05, 0.1, 0.17):
        np.testing.assert_allclose(sc.joints(tp - u) + sc.joints(tp + u), 2 * sc.joints(tp), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(sc.joints(tp + 0.175) - sc.joints(tp - 0.175)), 0.24, rtol=1e-9)
    assert np.allclose(sc.stylus_pose(tp).translation, sc.targets[2].T_D_P.translation, atol=1e-12)
    assert sc.buttons(tp) & BUTTON_1
    assert _speed(sc, sc.press_times_s[1]) < 0.03   # a held press only drifts


def test_fingertip_truth_follows_device_pen_and_grip_and_the_head_looks_at_it():
    sc = Scenario(4)
    for i, tp in enumerate(sc.press_times_s):
        f = sc.fingertip_pose_true(tp)
        assert np.allclose(f.translation, sc.targets[i].T_W_F.translation, atol=1e-9)
        h = sc.hmd_pose(tp)
        gaze = h.rotation.apply([0.0, 0.0, -1.0])   # {H} is the OpenXR view: it looks along its -z
        to_f = (f.translation - h.translation) / np.linalg.norm(f.translation - h.translation)
        assert gaze @ to_f > np.cos(np.radians(5))
        assert h.rotation.apply([0.0, 1.0, 0.0])[2] > 0.5   # its +y is roughly up
        assert np.linalg.norm(h.translation) < 0.15
    q = sc.joints(sc.press_times_s[0])
    assert np.allclose(sc.kin.forward(q).translation, sc.stylus_pose(sc.press_times_s[0]).translation)
    # starts docked in the inkwell
    assert np.allclose(sc.stylus_pose(0.0).translation * 1000, [0.0, -65.51, -88.11], atol=0.01)


# Hand-written world for the outside checks: the Touch 0.45 m ahead of the eyes, 0.40 m below, facing
# the user ({D}'s x right = −y_W, y up = +z_W, z toward the user = −x_W), and a user whose tracked
# fingertip point is the gimbal centre itself, the same at every press.
R_W_D = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
T_W_D = np.array([0.45, -0.05, -0.40])
POINT_USER = SimUser(head_height_m=0.45, arm_length_m=0.70, hmd_offset_H=np.array([0.01, 0.0, 0.02]),
                     fingertip_offset_P=np.zeros(3), fingertip_rotation_P=Rotation.identity(),
                     press_offset_std_m=0.0, press_rotation_std_deg=0.0)


def _min_jerk(s):
    """Flash & Hogan's minimum-jerk position profile, 0 → 1 (peak speed 1.875 × mean at s = ½)."""
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def test_latency_shows_as_the_distance_the_hand_drifted_in_that_time():
    """Physics, by hand: at a press the hand drifts on a minimum-jerk sweep of ``hold`` (0.5 s) whose
    peak speed, at the press, is the drift speed v asked for; so the sweep is v·hold/1.875 long and
    the tracker, showing the hand τ ago, reports it (v·hold/1.875)·(x(½) − x(½ − τ/hold)) short of
    the Touch's gimbal centre (≈ v·τ). For v = 2 cm/s, τ = 40 ms: 0.787 mm."""
    hold = 0.5
    for v, tau in ((0.02, 0.040), (0.05, 0.040), (0.02, 0.080)):
        sc = Scenario(5, noise=NoiseProfile.noise_free().replace(latency_s=tau), user=POINT_USER,
                      placement=Pose(Rotation.from_matrix(R_W_D), T_W_D), press_drift_m_s=v)
        want = v * hold / 1.875 * (_min_jerk(0.5) - _min_jerk(0.5 - tau / hold))
        rng = np.random.default_rng(0)
        for tp in sc.press_times_s:
            meas, tracked = sc.measure_fingertip(tp, rng)
            touch = R_W_D @ sc.stylus_pose(tp).translation + T_W_D    # where the Touch says the point is
            assert tracked
            assert np.linalg.norm(meas.translation - touch) == pytest.approx(want, rel=0.01), (v, tau)
    assert 0.02 * hold / 1.875 * (0.5 - _min_jerk(0.42)) == pytest.approx(0.000787, abs=1e-6)


def test_latency_is_visible_in_measured_fingertips():
    """A guard beside the test above: the sample is the simulator's truth 40 ms before."""
    noise = NoiseProfile.noise_free().replace(latency_s=0.040)
    sc = Scenario(5, noise=noise)
    rng = np.random.default_rng(0)
    t = 0.5 * (sc.press_times_s[0] + sc.press_times_s[1])  # mid-move
    meas, tracked = sc.measure_fingertip(t, rng)
    assert tracked
    assert np.allclose(meas.translation, sc.fingertip_pose_true(t - 0.040).translation, atol=1e-12)
    assert np.linalg.norm(meas.translation - sc.fingertip_pose_true(t).translation) > 0.002
    # while the stylus is held still, latency does not matter
    still = Scenario(5, noise=noise, press_drift_m_s=0.0)
    tp = still.press_times_s[0]
    assert np.allclose(still.measure_fingertip(tp, rng)[0].translation, still.fingertip_pose_true(tp).translation)


def test_untracked_presses_drop_out_and_listed_gross_presses_are_off_by_1_to_3_cm():
    noise = NoiseProfile.noise_free()
    sc = Scenario(6, noise=noise, untracked_press_indices=(1,), gross_press_indices=(3,))
    rng = np.random.default_rng(0)
    assert sc.measure_fingertip(sc.press_times_s[1], rng) == (None, False)
    assert sc.measure_fingertip(sc.press_times_s[0], rng)[1]
    tp = sc.press_times_s[3]
    off = np.linalg.norm(sc.measure_fingertip(tp, rng)[0].translation - sc.fingertip_pose_true(tp).translation)
    assert 0.01 <= off <= 0.03


def test_random_dropouts_happen_between_presses_only():
    sc = Scenario(7, noise=NoiseProfile.default().replace(dropout_rate_hz=2.0))
    assert sc.dropouts
    for a, b in sc.dropouts:
        assert np.all((sc.press_times_s < a - 0.3) | (sc.press_times_s > b + 0.3))
    rng = np.random.default_rng(1)
    a, b = sc.dropouts[0]
    assert sc.measure_fingertip(0.5 * (a + b) + sc.noise.latency_s, rng) == (None, False)
    assert all(sc.measure_fingertip(tp, rng)[1] for tp in sc.press_times_s)


def test_hmd_measurement_error_is_small():
    sc = Scenario(8)
    rng = np.random.default_rng(2)
    t = sc.press_times_s[2]
    errs = [np.linalg.norm(sc.measure_hmd(t, rng).translation - sc.hmd_pose(t).translation) for _ in range(200)]
    assert 0 < np.mean(errs) < 0.003


def test_bad_indices_are_input_errors():
    with pytest.raises(InputError, match="moving_press_indices"):
        Scenario(0, n_presses=6, moving_press_indices=(6,))


SCRIPT = """
import json, sys, numpy as np
from hapticalign.sim_devices.physical import Scenario
sc = Scenario(int(sys.argv[1]), moving_press_indices=(1,))
rng = np.random.default_rng(0)
ts = np.linspace(0, sc.duration_s, 37)
print(json.dumps({
    "press_times": sc.press_times_s.tolist(),
    "truth": sc.truth.to_json(),
    "stylus": [sc.stylus_pose(t).to_json() for t in ts],
    "buttons": [sc.buttons(t) for t in ts],
    "hmd": [sc.hmd_pose(t).to_json() for t in ts],
    "tip": [(lambda m: None if m[0] is None else m[0].to_json())(sc.measure_fingertip(t, rng)) for t in ts],
}))
"""


def test_same_seed_gives_the_same_world_in_two_processes():
    outs = [subprocess.run([sys.executable, "-c", SCRIPT, "42"], capture_output=True, text=True, check=True).stdout
            for _ in range(2)]
    assert outs[0] == outs[1]
    other = subprocess.run([sys.executable, "-c", SCRIPT, "43"], capture_output=True, text=True, check=True).stdout
    assert json.loads(other)["truth"] != json.loads(outs[0])["truth"]
