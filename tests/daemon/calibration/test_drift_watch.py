"""The drift watch (daemon/calibration/drift_watch.py) on check presses built by hand from a known pose:
fᵢ = R_W_D (pᵢ + Rᵢ o) + t_W_D, plus what the test adds (a tracker bias, white noise drawn here, a
glitch, a move of the device written out as a rotation about a point), never through the watch's
own prediction."""
import numpy as np
from scipy.spatial.transform import Rotation

from support.check_presses import calibration, check_press
from hapticalign.daemon.calibration.drift_watch import DriftWatch
from hapticalign.daemon.calibration.drift_model import TrackerError


def test_exact_presses_are_near_zero_and_never_alarm():
    rng = np.random.default_rng(3)
    w = DriftWatch(calibration())
    for _ in range(60):
        r = w.check(check_press(rng, noise_m=0.0, bias=np.zeros(3)))
        assert r.d2 < 1e-9 and r.residual_m < 1e-9 and not r.gated
    st = w.status_json()
    assert not w.alarm and st["checks"] == 60 and st["guidance"] == "" and st["glr"] < 1e-6


def test_a_tracker_bias_and_jitter_give_a_calibrated_d2_and_no_alarm_in_300_presses():
    # 1 mm white per axis under the model's 1.7-1.9 mm, a 7 mm bias within its 6 mm per axis prior:
    # innovations no larger than χ²₃'s (mean 3), and neither statistic climbs
    rng = np.random.default_rng(4)
    w = DriftWatch(calibration())
    d2 = [w.check(check_press(rng)).d2 for _ in range(300)]
    assert not w.alarm, w.status_json()
    assert 0.5 < np.mean(d2) < 3.5 and w.gated <= 3, (np.mean(d2), w.gated)
    assert w.glr < 25 and w.cusum < 0.7, w.status_json()


def test_a_3_cm_move_is_flagged_within_four_presses_and_stays_flagged():
    rng = np.random.default_rng(5)
    w = DriftWatch(calibration())
    for _ in range(30):
        w.check(check_press(rng))
    assert not w.alarm, w.status_json()
    for n in range(1, 11):
        if w.check(check_press(rng, shift=np.array([0.0, 0.03, 0.0]))).alarm:
            break
    st = w.status_json()
    assert w.alarm and n <= 4, (n, st)
    assert w.alarm_at == 30 + n and "device moved or tracking degraded" in st["guidance"]
    assert st["change_at_check"] == 31 and 20 < st["move"]["translation_mm"] < 40, st
    assert w.alarm_change_at == 31      # the change point the alarm named
    # where check_refine cuts: the earliest the move may have come before, never after the named one
    assert w.alarm_change_from is not None and 20 < w.alarm_change_from <= 31
    for _ in range(5):
        w.check(check_press(rng))
    assert w.alarm and w.alarm_change_at == 31   # kept as named at the alarm, whatever the statistic does after


def test_a_2_degree_turn_about_the_base_is_flagged_and_measured():
    # a knock turns the Touch by 2° about its base, 20 cm below and 15 cm behind the workspace's
    # middle: the fingertips move by 0.035 rad × 0.16-0.3 m, 5-10 mm, against 1 mm of jitter
    rng = np.random.default_rng(6)
    base = np.array([0.0, -0.13, -0.157])
    turn = Rotation.from_rotvec(np.radians(2.0) * np.array([0.0, 1.0, 0.0]))   # about the vertical of {D}
    w = DriftWatch(calibration())
    for _ in range(30):
        w.check(check_press(rng))
    assert not w.alarm, w.status_json()
    for n in range(1, 21):
        if w.check(check_press(rng, turn=turn, pivot_D=base)).alarm:
            break
    st = w.status_json()
    assert w.alarm and n <= 10, (n, st)
    assert 1.0 < st["move"]["rotation_deg"] < 3.0, st["move"]


def test_one_gross_glitch_alone_does_not_alarm_even_as_the_first_check_press():
    # a 5 cm glitch among known presses is kept out at once; a 2.5 cm one as the very first press
    # passes (nothing known yet: the model allows about 9 mm per axis), then the presses after it
    # disagree with it, not with the calibration: it is taken out again
    rng = np.random.default_rng(7)
    for at, size in ((20, 0.05), (0, 0.025)):
        w = DriftWatch(calibration())
        for i in range(40):
            w.check(check_press(rng, shift=np.array([size, 0.0, 0.0]) if i == at else np.zeros(3)))
        assert not w.alarm, (at, w.status_json())
        assert (w.gated if at else w.screened) >= 1, w.status_json()


def test_tracking_gone_bad_is_flagged_as_such():
    rng = np.random.default_rng(8)
    w = DriftWatch(calibration())
    for _ in range(20):
        w.check(check_press(rng))
    for n in range(1, 21):
        if w.check(check_press(rng, noise_m=0.02)).alarm:
            break
    st = w.status_json()
    assert w.alarm and n <= 10, (n, st)
    assert "tracking" in st["reason"] or "scatter" in st["reason"], st["reason"]
    assert w.alarm_change_at is None    # no rigid move: the alarm names no change point


def test_a_tracker_model_without_any_independent_error_is_refused():
    import pytest

    from hapticalign.errors import ConfigError

    with pytest.raises(ConfigError, match="independent error"):
        TrackerError(white_across_m=0.0, white_along_m=0.0, grip_jitter_m=0.0)
    with pytest.raises(ConfigError, match="field_length_m"):
        TrackerError(field_length_m=(0.3, 0.1))
