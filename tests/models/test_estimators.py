"""Estimators on presses from the tests' own physics generator: exact recovery, calibrated σ,
outliers, degenerate-geometry warnings, bad input. (Against the project simulator:
test_estimators_sim.py.)"""
import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from support.estimators import make_session, random_pen_poses
from hapticalign.core import Estimate, Pose, Press, press_from_json
from hapticalign.errors import ConfigError, EstimationError, HapticAlignError, InputError
from hapticalign.models.estimators import (
    Estimator,
    FingertipNoiseModel,
    available_methods,
    fisher_bound,
    get_estimator,
    register,
)
from hapticalign.stylus import NOMINAL_FINGERTIP_OFFSET_P


def errors(est: Estimate, truth: Pose):
    """(position error m (3,), left rotation error rad (3,), geodesic deg)."""
    dp = est.pose.translation - truth.translation
    dth = (truth.rotation * est.pose.rotation.inv()).as_rotvec()
    return dp, dth, np.degrees(np.linalg.norm(dth))


# -- registry -------------------------------------------------------------------------------


def test_registry_lists_methods_and_rejects_unknown():
    assert {"geometric", "deterministic"} <= set(available_methods())
    with pytest.raises(ConfigError, match="unknown estimation method 'nope'.*geometric"):
        get_estimator("nope")
    with pytest.raises(ConfigError, match="geometric"):
        get_estimator("geometric", model="x.onnx")


def test_register_adds_a_method_through_the_same_interface():
    class Fixed(Estimator):
        name = "fixed-test"

        def __init__(self, pose):
            self.pose = pose

        def estimate(self, presses):
            return Estimate(self.pose, self.name, np.zeros(3), np.zeros(3))

    register("fixed-test", Fixed)
    est = get_estimator("fixed-test", pose=Pose.identity())
    assert est.estimate([]).method == "fixed-test"
    assert "fixed-test" in available_methods()


# -- noise-free recovery --------------------------------------------------------------------


@pytest.mark.parametrize("n", [6, 7, 8, 9])
def test_geometric_recovers_noise_free_pose(n):
    rng = np.random.default_rng(100 + n)
    est = get_estimator("geometric")
    for _ in range(5):
        presses, truth, _ = make_session(rng, n)
        e = est.estimate(presses)
        dp, _, ang = errors(e, truth)
        assert np.linalg.norm(dp) < 1e-4 and ang < 0.01
        assert e.outliers == [] and np.nanmax(e.residuals_m) < 1e-6
        np.testing.assert_allclose(e.extras["fingertip_offset_P"], NOMINAL_FINGERTIP_OFFSET_P, atol=1e-6)


def test_geometric_recovers_an_unknown_offset_when_the_noise_model_says_the_data_are_exact():
    rng = np.random.default_rng(7)
    offset = NOMINAL_FINGERTIP_OFFSET_P + np.array([0.008, -0.006, 0.015])
    est = get_estimator("geometric", along_ray_std_m=1e-6, across_ray_std_m=1e-6, jitter_std_m=0.0, bias_std_m=0.0, bias_field_std_m=0.0)
    for _ in range(5):
        presses, truth, _ = make_session(rng, 9, offset_P=offset)
        e = est.estimate(presses)
        dp, _, ang = errors(e, truth)
        assert np.linalg.norm(dp) < 1e-4 and ang < 0.01
        np.testing.assert_allclose(e.extras["fingertip_offset_P"], offset, atol=1e-5)


def test_geometric_survives_a_start_far_from_the_truth():
    # Device yawed 170° from the usual placement: the closed-form start must find it.
    rng = np.random.default_rng(11)
    truth = Pose(Rotation.from_euler("zyx", [170, 20, -15], degrees=True), [0.3, 0.2, -0.1])
    presses, truth, _ = make_session(rng, 7, truth=truth)
    dp, _, ang = errors(get_estimator("geometric").estimate(presses), truth)
    assert np.linalg.norm(dp) < 1e-4 and ang < 0.01


def test_deterministic_is_exact_when_its_assumptions_hold():
    rng = np.random.default_rng(3)
    est = get_estimator("deterministic")
    # told that the grip and the offset are exact and the tracker has no bias, no σ is left
    exact = get_estimator("deterministic", grip_rotation_std_deg=0.0, offset_std_m=0.0, tracker="white")
    for n in (6, 9):
        presses, truth, _ = make_session(rng, n)
        e = est.estimate(presses)
        dp, _, ang = errors(e, truth)
        assert np.linalg.norm(dp) < 1e-4 and ang < 0.01
        # by default σ still holds what the chain cannot know, the grip's 12° per axis in {F}
        # (averaged over presses whose {F} point different ways: somewhat less, never ~0)
        assert np.all(e.rotation_std_deg > 5.0) and np.all(e.rotation_std_deg <= 12.0 + 1e-9)
        assert np.all(exact.estimate(presses).position_std_m < 1e-9)


def test_deterministic_inherits_the_grip_rotation_as_the_paper_describes():
    # A 10° finger-to-pen rotation that the chain assumes away becomes a ~10° error in R_W_D.
    rng = np.random.default_rng(4)
    grip = Rotation.from_euler("x", 10, degrees=True)
    presses, truth, _ = make_session(rng, 9, fingertip_rotation_P=grip)
    _, _, ang = errors(get_estimator("deterministic").estimate(presses), truth)
    assert 8.0 < ang < 10.5
    # The geometric fit does not use the fingertip's rotation at all.
    _, _, ang_g = errors(get_estimator("geometric").estimate(presses), truth)
    assert ang_g < 0.01


def test_deterministic_needs_the_fingertip_orientation():
    rng = np.random.default_rng(5)
    presses, _, _ = make_session(rng, 6)
    presses[3] = dataclasses.replace(presses[3], fingertip_orientation=None)
    # presses are numbered from 1, as the daemon numbers them: the 4th is press 4
    with pytest.raises(InputError, match=r"press 4\.fingertip_orientation: missing"):
        get_estimator("deterministic").estimate(presses)
    get_estimator("geometric").estimate(presses)  # geometric does not need it


# -- calibrated σ -----------------------------------------------------------------------------


def test_geometric_sigma_is_calibrated_on_its_own_noise_model():
    rng = np.random.default_rng(21)
    noise = FingertipNoiseModel()
    est = get_estimator("geometric", noise=noise)
    z = []
    for _ in range(150):
        presses, truth, _ = make_session(rng, int(rng.integers(6, 10)), noise=noise)
        e = est.estimate(presses)
        dp, dth, _ = errors(e, truth)
        z.append(np.r_[dth / np.radians(e.rotation_std_deg), dp / e.position_std_m])
        assert np.allclose(np.sqrt(np.diag(e.covariance)[3:]), e.position_std_m)
    ratio = np.sqrt(np.mean(np.square(z), axis=0))
    assert np.all((ratio > 0.7) & (ratio < 1.4)), ratio


def test_larger_noise_than_modelled_inflates_sigma():
    # Tracking 2.5× worse than the model: the variance factor must grow the σ, keeping it honest.
    rng = np.random.default_rng(22)
    model = FingertipNoiseModel()
    worse = dataclasses.replace(model, along_ray_std_m=2.5 * model.along_ray_std_m,
                                across_ray_std_m=2.5 * model.across_ray_std_m, jitter_std_m=2.5 * model.jitter_std_m)
    est = get_estimator("geometric", noise=model)
    z, factors = [], []
    for _ in range(60):
        presses, truth, _ = make_session(rng, 9, noise=worse)
        e = est.estimate(presses)
        dp, dth, _ = errors(e, truth)
        z.append(np.r_[dth / np.radians(e.rotation_std_deg), dp / e.position_std_m])
        factors.append(e.extras["variance_factor"])
    assert np.median(factors) > 2.0
    # Without the factor (variance_prior_dof=1e9) the ratio measured 1.7–2.7 here; with it ≤ 1.6.
    assert np.all(np.sqrt(np.mean(np.square(z), axis=0)) < 1.7)


# -- outliers -----------------------------------------------------------------------------------


def _with_gross(rng, presses, k, size_m, across=True):
    idx = sorted(int(i) for i in rng.choice(len(presses), k, replace=False))
    out = list(presses)
    for i in idx:
        p = out[i]
        d = rng.normal(size=3)
        if across:
            u = p.fingertip_position - p.hmd_position
            u /= np.linalg.norm(u)
            d -= (d @ u) * u
        d *= rng.uniform(*size_m) / np.linalg.norm(d)
        out[i] = dataclasses.replace(p, fingertip_position=p.fingertip_position + d)
    return out, idx


# A tracker good to ~1 mm: against it every 1–3 cm error, in any direction, is gross.
LOW_NOISE = dict(along_ray_std_m=0.001, across_ray_std_m=0.0005, jitter_std_m=0.0, bias_std_m=0.0, bias_field_std_m=0.0)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_gross_errors_are_found_and_reported_without_noise(k):
    rng = np.random.default_rng(30 + k)
    est = get_estimator("geometric", **LOW_NOISE)
    for _ in range(4):
        clean, truth, _ = make_session(rng, 9)
        presses, idx = _with_gross(rng, clean, k, (0.01, 0.03), across=False)
        e = est.estimate(presses)
        assert e.outliers == idx
        assert all(np.isnan(e.residuals_m[i]) for i in idx)
        assert all(r >= 0.009 for r in e.extras["outlier_residuals_m"])
        dp, _, ang = errors(e, truth)
        assert np.linalg.norm(dp) < 1e-4 and ang < 0.01


def test_gross_errors_among_realistic_noise():
    # 1–3 errors of 2–3 cm across the view ray among 9 noisy presses (paper Fig. 8b): most are
    # flagged, clean presses rarely are, and the pose error stays within its reported σ.
    rng = np.random.default_rng(40)
    noise = FingertipNoiseModel()
    est = get_estimator("geometric", noise=noise)
    found = injected = false = 0
    z = []
    for _ in range(60):
        clean, truth, _ = make_session(rng, 9, noise=noise)
        presses, idx = _with_gross(rng, clean, int(rng.integers(1, 4)), (0.02, 0.03))
        e = est.estimate(presses)
        found += len(set(e.outliers) & set(idx))
        false += len(set(e.outliers) - set(idx))
        injected += len(idx)
        dp, dth, _ = errors(e, truth)
        z.append(np.r_[dth / np.radians(e.rotation_std_deg), dp / e.position_std_m])
    assert found / injected > 0.75, (found, injected)
    assert false / 60 < 0.15
    # Errors that escape detection are by definition within the noise model: σ stays nearly honest.
    assert np.all(np.sqrt(np.mean(np.square(z), axis=0)) < 1.5)


def test_a_fingertip_snapped_to_the_origin_is_dropped():
    # Hand tracking sometimes reports joints at (0, 0, 0) near the edge of view.
    rng = np.random.default_rng(41)
    presses, truth, _ = make_session(rng, 8)
    presses[5] = dataclasses.replace(presses[5], fingertip_position=np.zeros(3))
    e = get_estimator("geometric").estimate(presses)
    assert e.outliers == [5]
    dp, _, ang = errors(e, truth)
    assert np.linalg.norm(dp) < 1e-4 and ang < 0.01


# -- degenerate geometry --------------------------------------------------------------------------


def test_a_good_session_has_no_warnings():
    rng = np.random.default_rng(50)
    presses, _, _ = make_session(rng, 9, noise=FingertipNoiseModel())
    assert get_estimator("geometric").estimate(presses).warnings == []


def test_clustered_presses_warn():
    rng = np.random.default_rng(51)
    pens = random_pen_poses(rng, 8, box_m=0.03)
    presses, _, _ = make_session(rng, pens=pens)
    e = get_estimator("geometric").estimate(presses)
    assert any(w.startswith("clustered presses") for w in e.warnings), e.warnings


def test_too_little_stylus_rotation_warns():
    rng = np.random.default_rng(52)
    pens = [Pose(Rotation.from_euler("x", -40, degrees=True), p.translation) for p in random_pen_poses(rng, 8)]
    presses, _, _ = make_session(rng, pens=pens)
    e = get_estimator("geometric").estimate(presses)
    assert any(w.startswith("too little stylus rotation") for w in e.warnings), e.warnings


def test_little_spread_in_depth_warns():
    # Every press on one plane facing the viewer: nothing to see in depth.
    rng = np.random.default_rng(53)
    truth = Pose(Rotation.identity(), [0.5, 0.0, -0.2])
    o = NOMINAL_FINGERTIP_OFFSET_P
    centre = np.array([0.5, 0.0, -0.25])
    ray = centre / np.linalg.norm(centre)
    e1 = np.cross(ray, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(ray, e1)
    pens = []
    for _ in range(8):
        r = Rotation.from_rotvec(rng.normal(0, 0.3, 3))
        target_W = centre + rng.uniform(-0.12, 0.12) * e1 + rng.uniform(-0.12, 0.12) * e2
        pens.append(Pose(r, truth.inverse().apply(target_W) - r.apply(o)))
    presses, truth, _ = make_session(rng, pens=pens, truth=truth, hmd=np.zeros((8, 3)))
    e = get_estimator("geometric").estimate(presses)
    assert any(w.startswith("little spread in depth") for w in e.warnings), e.warnings


def test_all_presses_at_one_place_is_an_estimation_error():
    rng = np.random.default_rng(54)
    pen = random_pen_poses(rng, 1)[0]
    presses, _, _ = make_session(rng, pens=[pen] * 7)
    with pytest.raises(EstimationError, match="degenerate geometry"):
        get_estimator("geometric").estimate(presses)


# -- the Fisher bound ---------------------------------------------------------------------------------

WHITE = FingertipNoiseModel(bias_std_m=0.0, bias_field_std_m=0.0, jitter_std_m=0.0)


def _white_session(seed: int, n: int):
    """A session with white fingertip noise only, and each press's covariance under it."""
    presses, truth, true_f = make_session(np.random.default_rng(seed), n, noise=WHITE)
    return presses, truth, WHITE.white_covariances(np.array([p.hmd_position for p in presses]), true_f)


def test_fisher_bound_gives_fitzpatricks_target_registration_error():
    """Outside reference: Fitzpatrick, West & Maurer 1998 (doi 10.1109/42.736021) for identical
    isotropic fiducial errors, first order and exact there: E[TRE²(r)] = (FLE²/N)(1 + ⅓ Σₖ dₖ²/fₖ²),
    FLE² = 3σ², dₖ the target's distance from the fiducials' k-th principal axis, fₖ the fiducials'
    RMS distance from it. The bound's 6×6 (δθ left in {W}, δt) moves a target r by −[r − t]× δθ + δt."""
    sigma = 0.002
    for seed, n in ((71, 6), (72, 9)):
        presses, truth, true_f = make_session(np.random.default_rng(seed), n, noise=WHITE)
        cov = fisher_bound(presses, truth, np.broadcast_to(sigma**2 * np.eye(3), (n, 3, 3)), offset_known=True)
        centroid = true_f.mean(axis=0)
        y = true_f - centroid
        _, axes = np.linalg.eigh(y.T @ y)

        def dist2(q, v):                         # squared distance of centred points q from the axis v
            return np.sum(q * q, axis=-1) - (q @ v) ** 2

        f2 = [np.mean(dist2(y, axes[:, k])) for k in range(3)]
        for r in (centroid, truth.translation, centroid + [0.2, -0.1, 0.05]):
            d2 = [dist2(r - centroid, axes[:, k]) for k in range(3)]
            want = 3 * sigma**2 / n * (1 + sum(d / f for d, f in zip(d2, f2)) / 3)
            a = r - truth.translation
            j = np.hstack([-np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]]), np.eye(3)])
            assert np.trace(j @ cov @ j.T) == pytest.approx(want, rel=1e-9), (seed, r)


def test_fisher_bound_orders_and_matches_the_estimator_on_white_noise():
    presses, truth, covs = _white_session(60, 9)
    white = WHITE
    known = fisher_bound(presses, truth, covs, offset_known=True)
    unknown = fisher_bound(presses, truth, covs, offset_known=False)
    with_prior = fisher_bound(presses, truth, covs, offset_known=False, offset_prior_std_m=[0.006, 0.006, 0.012])
    assert np.all(np.linalg.eigvalsh(unknown - known) > -1e-15)
    assert np.all(np.linalg.eigvalsh(unknown - with_prior) > -1e-15)
    # The geometric estimator's covariance under the same white model is the prior-including bound.
    e = get_estimator("geometric", noise=white, variance_prior_dof=1e9).estimate(presses)
    np.testing.assert_allclose(np.sqrt(np.diag(e.covariance)), np.sqrt(np.diag(with_prior)), rtol=0.05)
    with pytest.raises(InputError, match="covariances"):
        fisher_bound(presses, truth, covs[:3], offset_known=True)


# -- bad input ----------------------------------------------------------------------------------------


def _good_json(rng):
    presses, _, _ = make_session(rng, 6)
    return [p.to_json() for p in presses]


BAD = [
    ("hmd_position", [0.0, float("nan"), 0.0], "NaN"),
    ("fingertip_position", [0.4, float("inf"), -0.3], "NaN or inf"),
    ("pen_position", [0.0, 0.1], "expected 3 numbers"),
    ("pen_orientation", [0.0, 0.0, 0.0, 0.0], "norm 0"),
    ("pen_orientation", [0.1, 0.2, 0.3, 0.4], "is not 1"),
    ("pen_orientation", [0.0, 0.0, 1.0], "expected 4 numbers"),
    ("fingertip_orientation", [0.0, 0.0, 0.0, 2.0], "is not 1"),
    ("fingertip_position", [400.0, 100.0, -300.0], "absurd"),
    ("pen_position", [10.0, 65.0, -88.0], "absurd"),
    ("hmd_position", "origin", "expected 3 numbers"),
]


@pytest.mark.parametrize("field,value,message", BAD)
def test_bad_press_fields_are_named(field, value, message):
    rng = np.random.default_rng(70)
    raw = _good_json(rng)
    raw[4][field] = value
    with pytest.raises(InputError, match=rf"press 4\.{field}: .*{message}"):
        [press_from_json(p, i) for i, p in enumerate(raw)]


@pytest.mark.parametrize("method", ["geometric", "deterministic"])
def test_estimators_reject_bad_press_objects_with_press_and_field(method):
    rng = np.random.default_rng(71)
    presses, _, _ = make_session(rng, 7)
    est = get_estimator(method)
    with pytest.raises(InputError, match="too few presses: 5 given, at least 6"):
        est.estimate(presses[:5])
    for field, value, message in [
        ("fingertip_position", np.array([0.1, np.nan, 0.0]), r"press 3\.fingertip_position"),
        ("pen_position", np.array([0.1, 0.2]), r"press 3\.pen_position"),
        ("hmd_position", np.array([1e4, 0.0, 0.0]), r"press 3\.hmd_position: .*absurd"),
        ("pen_position", np.array([3.0, 0.0, 0.0]), r"press 3\.pen_position: .*absurd"),
        ("pen_orientation", np.eye(3), r"press 3\.pen_orientation: expected one rotation"),
    ]:
        bad = list(presses)
        bad[2] = dataclasses.replace(bad[2], **{field: value})   # the 3rd press (numbered from 1)
        with pytest.raises(InputError, match=message):
            est.estimate(bad)
    with pytest.raises(InputError, match=r"press 2: expected a Press"):
        est.estimate([presses[0], {"hmd_position": [0, 0, 0]}] + presses[2:])
    with pytest.raises(HapticAlignError):
        est.estimate(None)


def test_long_sessions_are_fast_paths_not_exhaustive_searches():
    # 30 presses (C(30, 3) = 4060 subsets): the greedy search still finds three gross errors.
    rng = np.random.default_rng(80)
    est = get_estimator("geometric", **LOW_NOISE)
    clean, truth, _ = make_session(rng, 30)
    presses, idx = _with_gross(rng, clean, 3, (0.02, 0.03), across=False)
    e = est.estimate(presses)
    assert e.outliers == idx
    dp, _, ang = errors(e, truth)
    assert np.linalg.norm(dp) < 1e-4 and ang < 0.01


def test_fisher_bound_with_a_shared_bias_adds_it_to_the_translation():
    presses, truth, covs = _white_session(61, 8)
    base = fisher_bound(presses, truth, covs, offset_known=True)
    n = len(presses)
    np.testing.assert_allclose(fisher_bound(presses, truth, covs, offset_known=True, bias_covariance=np.zeros((3 * n, 3 * n))),
                               base, rtol=1e-9, atol=1e-15)
    # a bias every press shares moves them all like a shift of the device: it stays whole in t
    s2 = 0.003**2
    shared = fisher_bound(presses, truth, covs, offset_known=True, bias_covariance=s2 * np.kron(np.ones((n, n)), np.eye(3)))
    np.testing.assert_allclose(shared[3:, 3:], base[3:, 3:] + s2 * np.eye(3), rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(shared[:3, :3], base[:3, :3], rtol=1e-6, atol=1e-12)
    with pytest.raises(InputError, match="bias_covariance"):
        fisher_bound(presses, truth, covs, offset_known=True, bias_covariance=np.zeros((3, 3)))


def test_named_tracker_models():
    from hapticalign.models.estimators.noise import FingertipNoiseModel

    # hand-tracking: the published figures (physical-facts.md: 5 mm bias per axis, 10 mm RMS field)
    ht = FingertipNoiseModel.named("hand-tracking")
    assert ht.bias_std_m == 0.005 and ht.bias_field_std_m == pytest.approx(0.010 / np.sqrt(3))
    assert ht == FingertipNoiseModel()
    w = FingertipNoiseModel.named("white", along_ray_std_m=0.002)
    assert w.bias_std_m == 0 and w.bias_field_std_m == 0 and w.along_ray_std_m == 0.002
    with pytest.raises(ConfigError, match="tracker model 'mocap' is not one of hand-tracking, white"):
        get_estimator("geometric", tracker="mocap")
    with pytest.raises(ConfigError, match="tracker model"):
        get_estimator("deterministic", tracker="mocap")
    with pytest.raises(ConfigError, match="not both"):
        get_estimator("geometric", tracker="white", noise=FingertipNoiseModel())


def test_estimate_cli_takes_a_tracker_model():
    import json
    import subprocess
    import sys

    from hapticalign.sim_devices.physical import NoiseProfile, simulate_press_session

    sim = simulate_press_session(np.random.default_rng(2), noise=NoiseProfile.named("low"), n_presses=9)
    line = json.dumps(sim.to_json("openxr")) + "\n"

    def run(*args):
        return subprocess.run([sys.executable, "-m", "hapticalign", "estimate", *args], input=line,
                              capture_output=True, text=True, timeout=120)

    default, white = run(), run("--tracker", "white")
    assert default.returncode == 0 and white.returncode == 0, (default.stderr, white.stderr)
    # no systematic error in the model: the shared bias (5 mm per axis by default) leaves σ
    sd, sw = json.loads(default.stdout)["position_std_m"], json.loads(white.stdout)["position_std_m"]
    assert all(w < 0.5 * d for w, d in zip(sw, sd)) and all(d > 0.005 for d in sd), (sd, sw)
    bad = run("--method", "network", "--tracker", "white")
    assert bad.returncode == 2 and "takes no --tracker" in bad.stderr
    bad = run("--tracker", "mocap")
    assert bad.returncode == 2 and "tracker model 'mocap'" in bad.stderr
