"""Consistent check presses refine the pose (daemon/calibration/check_refine.py), and the drift watch still
sees a move: on simulated sessions (the simulator's truth is the reference) and on presses built by
hand from a known pose (``support.check_presses.check_press``: fᵢ = R_W_D (pᵢ + Rᵢ o) + t_W_D plus what
the test adds), never through the watch's or the estimator's own prediction."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from support.check_presses import check_press
from hapticalign.core import pose_error
from hapticalign.daemon.calibration.check_refine import CheckRefiner
from hapticalign.daemon.calibration.drift_watch import DriftWatch
from hapticalign.models.estimators.geometric import GeometricEstimator
from hapticalign.sim_devices.physical import NoiseProfile, simulate_press_session
from support.physics import press_residuals_mm

SESSION = 8


def _run(session, checks, *, refine=True, estimator=None):
    """The session's estimate, then ``checks`` through a watch (and a refiner); (session estimate,
    last refined estimate or None, refiner, the watch's status after each check)."""
    est = (estimator or GeometricEstimator()).estimate(session)
    watch = DriftWatch(est)
    refiner = CheckRefiner(session, (estimator or GeometricEstimator()).estimate) if refine else None
    refined, statuses = None, []
    for p in checks:
        r = watch.check(p)
        if refiner is not None:
            refined = refiner.observe(watch.checks, p, r, watch) or refined
        statuses.append(watch.status_json())
    return est, refined, refiner, statuses


def test_refined_pose_is_closer_to_the_truth_on_average_and_explains_every_press():
    own, ref = [], []
    for seed in range(12):
        sim = simulate_press_session(np.random.default_rng(seed), n_presses=SESSION + 14, noise=NoiseProfile.default())
        est, refined, refiner, st = _run(sim.presses[:SESSION], sim.presses[SESSION:])
        assert not st[-1]["alarm"], (seed, st[-1])
        # 14 checks, each folded in 4 checks later: 10 of them (fewer only where a press was gated)
        assert refined is not None and 8 <= refiner.n <= 10, (seed, refiner.n)
        own.append(np.linalg.norm(pose_error(est.pose, sim.truth)[0]))
        ref.append(np.linalg.norm(pose_error(refined.pose, sim.truth)[0]))
        # physics: the refined pose explains the session's presses and the folded ones (offset fitted by
        # least squares here); the default noise profile's few-mm field and jitter, no more
        used = [p.to_json() for i, p in enumerate(refiner.presses()) if i not in set(refined.outliers)]
        res, _ = press_residuals_mm(refined.pose.translation, refined.pose.rotation.as_matrix(), used)
        assert np.median(res) < 10.0 and res.max() < 30.0, (seed, np.round(res, 1))
    own, ref = np.sqrt(np.mean(np.square(own))), np.sqrt(np.mean(np.square(ref)))
    assert ref < own, (ref * 1e3, own * 1e3)


def _hand_session(rng):
    return [check_press(rng) for _ in range(9)]


@pytest.mark.parametrize("size_m", [0.01, 0.03])
def test_a_bump_is_flagged_as_without_refinement_and_its_presses_stay_out(size_m):
    rng = np.random.default_rng(21)
    session = _hand_session(rng)
    checks = [check_press(rng) for _ in range(20)] + [check_press(rng, shift=np.array([0.0, size_m, 0.0])) for _ in range(12)]
    _, refined, refiner, st = _run(session, checks)
    _, _, _, plain = _run(session, checks, refine=False)
    assert st[-1]["alarm"] and st == plain      # the watch saw exactly what it sees without refinement
    n = st[-1]["alarm_at_check"] - 20
    assert 1 <= n <= 8, st[-1]
    # the bump's presses (checks 21…) in the refined pose: at most those confirmed before the alarm
    after = [k for k, _ in refiner.folded if k > 20]
    assert len(after) <= max(0, n - 1 - refiner.confirm), (after, n)
    assert refined is not None and refiner.n >= 16


def test_a_slow_creep_is_not_absorbed():
    # the Touch creeps 0.5 mm per check press along y from check 11 on: against the session's pose it
    # adds up (1 cm after 20 presses); the watch, kept on its reference, alarms, as without refinement
    rng = np.random.default_rng(22)
    session = _hand_session(rng)
    checks = [check_press(rng, shift=np.array([0.0, 0.0005 * max(0, i - 10), 0.0])) for i in range(60)]
    _, _, refiner, st = _run(session, checks)
    _, _, _, plain = _run(session, checks, refine=False)
    assert st == plain and st[-1]["alarm"], st[-1]
    assert st[-1]["alarm_at_check"] <= 40, st[-1]


def test_a_glitch_is_never_in_the_refined_pose():
    # a 2.5 cm glitch as the very first check press passes the gate (the model knows little then);
    # the presses after it disagree with it, and the watch takes it out again: it is never folded in
    rng = np.random.default_rng(23)
    session = _hand_session(rng)
    checks = [check_press(rng, shift=np.array([0.025, 0.0, 0.0]))] + [check_press(rng) for _ in range(30)]
    _, refined, refiner, st = _run(session, checks)
    assert not st[-1]["alarm"] and (st[-1]["screened"] >= 1 or st[-1]["gated"] >= 1), st[-1]
    assert 1 not in [k for k, _ in refiner.folded], [k for k, _ in refiner.folded]
    assert refiner.n >= 25 and refined is not None


BASE_PIVOT_D = np.array([0.0, -0.13, -0.157])   # test_drift_watch's: the Touch's base, below and behind the workspace


@pytest.mark.parametrize("move", ["2 deg about the base", "5 mm"])
# seed 29: the 2° turn's most likely change point lands one press after the move (check 22, the
# move before 21), so a cut there would keep a moved press; the cut at the earliest plausible one
# does not
@pytest.mark.parametrize("seed", [0, 1, 2, 3, 29])
def test_a_move_past_the_gate_leaves_none_of_its_presses_in_the_pose_published_at_the_alarm(move, seed):
    """A rigid move small enough to pass the gate press by press (a 2° turn about the base moves the
    fingertips 5-10 mm; or 5 mm straight) needs more than ``confirm`` (4) presses to be seen, so some
    of its presses are confirmed and folded in before the alarm. Physics: once the alarm comes, the
    pose rests only on presses from before the move. The presses are built by hand (test_drift_watch's
    ``check_press``): checks 1-20 with the Touch where it was calibrated, 21 on with it moved, so which
    press is which is known here, not from the watch; the estimator is wrapped to see what it is fed."""
    rng = np.random.default_rng(seed)
    session = _hand_session(rng)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    if move == "5 mm":
        moved = [check_press(rng, shift=0.005 * axis) for _ in range(20)]
    else:
        turn = Rotation.from_rotvec(np.radians(2.0) * np.array([0.0, 1.0, 0.0]))   # about the vertical of {D}
        moved = [check_press(rng, turn=turn, pivot_D=BASE_PIVOT_D) for _ in range(20)]
    quiet = [check_press(rng) for _ in range(20)]
    fed = []

    def estimate(presses):
        fed.append(list(presses))
        return GeometricEstimator().estimate(presses)

    watch = DriftWatch(GeometricEstimator().estimate(session))
    refiner = CheckRefiner(session, estimate)
    for p in quiet + moved:
        r = watch.check(p)
        if r.alarm:
            break
        refiner.observe(watch.checks, p, r, watch)
    assert watch.alarm and watch.reason == "moved" and watch.checks <= 40, watch.status_json()
    # the move got past the gate: some of its presses are in the pose just before the alarm
    before = [k for k, _ in refiner.folded if k > 20]
    assert before, (watch.checks, [k for k, _ in refiner.folded])
    kept_quiet = [(k, p) for k, p in refiner.folded if k <= 20]

    refit = refiner.observe(watch.checks, p, r, watch)     # the alarm press
    assert refit is not None, "the pose is not estimated again at the alarm"
    cut = watch.alarm_change_from
    assert cut is not None and cut <= watch.alarm_change_at
    assert all(k < cut for k, _ in refiner.folded), ([k for k, _ in refiner.folded], cut)
    # the pose published at the alarm was fitted on the session's presses and quiet check presses
    # only, and every quiet one folded before the alarm stays, unless it lies in the change point's
    # likelihood-ratio set (the move may have come before it)
    last = fed[-1]
    assert all(any(q is x for x in session + quiet) for q in last) and not any(any(q is m for m in moved) for q in last)
    assert [p for _, p in refiner.folded] == [p for k, p in kept_quiet if k < cut]
    assert last[:len(session)] == session and len(last) == len(session) + refiner.n
    # and it explains them: 1 mm of white noise per axis (a 7 mm bias shared by all, absorbed), no more
    res, _ = press_residuals_mm(refit.pose.translation, refit.pose.rotation.as_matrix(), [q.to_json() for q in last])
    assert np.median(res) < 3.0 and res.max() < 6.0, np.round(res, 1)
    # after the alarm nothing comes back in, and nothing is fitted again
    n_fed = len(fed)
    for q in moved[watch.checks - 20:]:
        r = watch.check(q)
        assert refiner.observe(watch.checks, q, r, watch) is None
    assert len(fed) == n_fed and all(k <= 20 for k, _ in refiner.folded)
