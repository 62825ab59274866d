"""``hapticalign bench drift`` itself: the bumps it applies are the physical moves it says (a
translation moves every fingertip by its length; a turn about the base's pivot keeps that pivot
where it was), the pivot lies on the Touch's waist axis, and a short run reports what it counted."""
import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.bench.drift import _bumped, base_pivot_D, run_benchmark
from hapticalign.core import Pose
from hapticalign.sim_devices.physical.kinematics import TouchKinematics


def test_the_base_pivot_lies_on_the_waist_axis_on_the_table():
    c = base_pivot_D()
    kin = TouchKinematics()
    # the arm swung about the waist: the gimbal centre circles the waist axis (vertical, +y of {D})
    q = np.array([[w, 0.6, -0.2, 0.0, 0.0, 0.0] for w in (-0.8, -0.3, 0.0, 0.4, 0.9)])
    p = kin.positions(q)
    r = np.hypot(p[:, 0] - c[0], p[:, 2] - c[2])
    assert np.ptp(r) < 1e-9 and np.ptp(p[:, 1]) < 1e-12
    assert c[1] < kin.positions(q)[:, 1].min()      # below every reach: on the table


def test_the_bumps_are_the_moves_they_say():
    rng = np.random.default_rng(0)
    truth = Pose(Rotation.from_euler("z", 30, degrees=True), np.array([0.5, -0.1, -0.3]))
    x_D = np.array([[0.05, 0.02, 0.01], [-0.07, -0.05, 0.03]])
    moved = _bumped(truth, rng, 10.0, 0.0, np.zeros(3))
    assert np.allclose(np.linalg.norm(moved.apply(x_D) - truth.apply(x_D), axis=1), 0.010)
    c = np.array([0.0, -0.132, -0.157])
    turned = _bumped(truth, rng, 0.0, 2.0, c)
    assert np.allclose(turned.apply(c), truth.apply(c))          # the pivot stays
    d = np.linalg.norm(turned.apply(x_D) - truth.apply(x_D), axis=1)
    lever = np.linalg.norm(x_D - c, axis=1)
    assert np.all(d <= 2 * np.sin(np.radians(1.0)) * lever + 1e-12)   # a chord of 2° at most


def test_a_short_run_counts_its_trials_and_its_presses():
    res = run_benchmark(trials=2, quiet=5, max_after=4, seed=1)
    assert res["trials"] + res["failed_calibrations"] == 2 and res["quiet_runs"] == 2 * res["trials"]
    assert res["quiet_checks"] == 5 * res["quiet_runs"]
    b = res["bumps"]["10 mm"]
    assert b["trials"] + res["false_alarms"] <= 2 * res["trials"]
    assert b["fingertip_moved_mm_p5_p50_p95"] == [10.0, 10.0, 10.0]


def test_a_short_run_reports_the_refinement_and_the_bump_presses_it_took_in():
    res = run_benchmark(trials=2, quiet=8, max_after=6, seed=2)
    x = res["refined"]
    # 8 quiet check presses, each folded in 4 checks later: at most 4 in the refined pose
    assert x["trials"] >= 1 and 0 <= x["folded_median"] <= 4 and x["session_rmse_mm"] > 0 and x["refined_rmse_mm"] > 0
    for b in res["bumps"].values():
        assert 0 <= b["bump_presses_folded_in"]["max"] <= 6 - 4
        # once the alarm came, none from its change point on is left in the pose
        assert b["folded_after_alarm"]["past_change_point_max"] == 0, b
        assert 0 <= b["folded_after_alarm"]["past_bump_max"] <= b["bump_presses_folded_in"]["max"], b
