"""The geometric fit's σ against the simulated truth, its subset χ² against the χ² distribution on
white noise drawn here (and against a direct computation, a guard), and the grip rotation of a
profile worked by hand (issues 17 item 4, 19)."""
import dataclasses

import numpy as np
import pytest
from scipy.linalg import cholesky, solve_triangular
from scipy.spatial.transform import Rotation

from hapticalign.daemon.calibration import grip_profile
from hapticalign.models.estimators import get_estimator
from hapticalign.models.estimators.geometric_model import _Session
from hapticalign.models.estimators.noise_scales import NoiseFactors
from hapticalign.sim_devices.physical import NoiseProfile, simulate_press_session

SESSIONS = 40


def _z_rms(profile: str, seed: int, **options) -> tuple[float, float]:
    """Pooled RMS over sessions and axes of (estimate − truth)/σ, position and rotation, on 9-press
    sessions of one simulated noise profile. The truth is the simulator's, not the estimator's."""
    rng = np.random.default_rng(seed)
    est = get_estimator("geometric", **options)
    zp, zr = [], []
    for _ in range(SESSIONS):
        sim = simulate_press_session(rng, noise=NoiseProfile.named(profile), n_presses=9)
        e = est.estimate(sim.presses)
        zp.append((e.pose.translation - sim.truth.translation) / e.position_std_m)
        # rotation error left-multiplied in {W}, the covariance's convention
        zr.append((sim.truth.rotation * e.pose.rotation.inv()).as_rotvec(degrees=True) / e.rotation_std_deg)
    return float(np.sqrt(np.mean(np.square(zp)))), float(np.sqrt(np.mean(np.square(zr))))


# Each simulated profile's own tracker figures, written out from docs/simulation.md (not read from
# the simulator): white along / across the view ray, constant bias and field σ per axis (m); the
# legacy field's four plane waves of 0.25 m wavelength have the curvature at 0 of a
# squared-exponential of length √3·0.25/(2π·√1.03) = 0.068 m; the field profile's 0.1–0.3 m → 0.2 m.
MATCHED = {
    "field": dict(along_ray_std_m=0.0008, across_ray_std_m=0.0005, bias_std_m=0.005, bias_field_std_m=0.010 / np.sqrt(3),
                  bias_length_m=0.2),
    "legacy": dict(along_ray_std_m=0.006, across_ray_std_m=0.002, bias_std_m=0.003, bias_field_std_m=0.002,
                   bias_length_m=0.068),
    "low": dict(tracker="white", along_ray_std_m=0.001, across_ray_std_m=0.0005),
}


@pytest.mark.parametrize("profile,seed", [("field", 5), ("legacy", 6), ("low", 7)])
def test_sigma_is_honest_when_the_tracker_model_matches_the_tracker(profile, seed):
    # 0.7–1.4 is issue 19's band, held by the benchmark (bench estimators, docs/estimators.md); the
    # 120 pooled values here carry about ±7 % of sampling error, so the test allows 0.65–1.5.
    zp, zr = _z_rms(profile, seed, **MATCHED[profile])
    assert 0.65 <= zp <= 1.5 and 0.65 <= zr <= 1.5, (zp, zr)


def test_the_default_hand_tracking_model_is_honest_on_the_measured_profile():
    # the field profile is fitted to the published figures the default model carries (5 mm bias,
    # 10 mm field): σ honest there without telling the estimator anything
    zp, zr = _z_rms("field", 5)
    assert 0.65 <= zp <= 1.5 and 0.65 <= zr <= 1.5, (zp, zr)


@pytest.mark.parametrize("profile,seed,most", [("legacy", 6, 0.8), ("low", 7, 0.5)])
def test_a_tracker_with_less_shared_bias_than_modelled_gets_a_conservative_sigma(profile, seed, most):
    # No session can see a bias shared by every press: on trackers with less of it than the
    # published 5 mm (legacy 3 mm, low none) the default model's prior makes σ too large, never
    # too small; the bound is loose on purpose (measured here: position 0.57 legacy, 0.25 low).
    # Rotation is not shared and stays honest-ish (legacy 1.01, low 0.51: the field's prior also
    # widens the rotation σ of a tracker without one).
    zp, zr = _z_rms(profile, seed)
    assert zp < most and 0.4 <= zr <= 1.5, (zp, zr)


def test_deterministic_sigma_of_identical_presses_by_hand():
    # Every press the same, R_W_F = I, base 0.1 m along x of {P} from the pen with the fingertip at
    # o: no spread, so σ is the shared part alone. Rotation: the grip's 12° on every axis. Translation:
    # grip δ moves the base by −[v]× δ with v = t_P_D − o, variance σ_g²(|v|² − vᵢ²) per axis; the
    # offset (6, 6, 12 mm) adds its own; the tracker's bias adds 5² + 5.77² mm² (one point: field k = 1).
    from hapticalign.core import Press

    o = np.array([0.0, 0.014, -0.036])
    v = np.array([0.1, 0.0, 0.0])               # t_P_D − o in {P}
    t_pd = v + o
    pen_pos = -t_pd                             # T_D_P with R_D_P = I: t_P_D = −p
    press = Press(hmd_position=np.array([-0.4, 0.0, 0.3]), fingertip_position=np.array([0.3, 0.0, 0.0]),
                  pen_position=pen_pos, pen_orientation=Rotation.identity(), fingertip_orientation=Rotation.identity())
    e = get_estimator("deterministic", offset_P=o).estimate([press] * 6)
    g = np.radians(12.0) ** 2
    bias = 0.005**2 + 0.010**2 / 3
    want_pos = g * (v @ v - v**2) + np.array([0.006, 0.006, 0.012]) ** 2 + bias
    assert np.allclose(e.rotation_std_deg, 12.0, rtol=1e-9)
    assert np.allclose(e.position_std_m, np.sqrt(want_pos), rtol=1e-9)


def test_deterministic_sigma_is_honest_on_simulated_users():
    # The simulated desk users' grips are drawn independently of the estimator's assumed 12° per
    # axis (docs/simulation.md); σ must hold the grip's spread: it was 2.6 / 6.1 without it.
    rng = np.random.default_rng(9)
    est = get_estimator("deterministic")
    zp, zr = [], []
    for _ in range(SESSIONS):
        sim = simulate_press_session(rng, noise=NoiseProfile.named("field"), n_presses=9)
        e = est.estimate(sim.presses)
        zp.append((e.pose.translation - sim.truth.translation) / e.position_std_m)
        zr.append((sim.truth.rotation * e.pose.rotation.inv()).as_rotvec(degrees=True) / e.rotation_std_deg)
    zp, zr = float(np.sqrt(np.mean(np.square(zp)))), float(np.sqrt(np.mean(np.square(zr))))
    assert 0.65 <= zp <= 1.5 and 0.65 <= zr <= 1.5, (zp, zr)


def _direct_chi2(s: _Session, raw, j, prior_r, prior_j, kept) -> float:
    """The χ² of one subset after one Gauss-Newton step, the plain way: Cholesky of that subset's
    covariance, whitened least squares with the prior rows, the residual's squared norm."""
    rows = s.rows(kept)
    lower = cholesky(s.cov[np.ix_(rows, rows)], lower=True)
    a = np.vstack([solve_triangular(lower, j[rows], lower=True), prior_j])
    b = np.concatenate([solve_triangular(lower, raw[rows], lower=True), prior_r])
    x, *_ = np.linalg.lstsq(a, -b, rcond=None)
    return float(np.sum((b + a @ x) ** 2))


SUBSETS = [tuple(range(9)), (0, 1, 2, 3, 4, 5, 6, 7), (1, 2, 4, 5, 7, 8), (0, 2, 3, 5, 6, 8)]


def _linearised_field_session(rng, gross_errors: int):
    """A simulated 9-press field session linearised at the fit's start: (session, raw residuals, J,
    prior residuals, prior J), the noise scales set to (2, 0.5, 1.5)."""
    sim = simulate_press_session(rng, noise=NoiseProfile.named("field"), n_presses=9, gross_errors=gross_errors)
    est = get_estimator("geometric")
    s = _Session(sim.presses, est.noise, est.o_prior, est.o_std)
    s.set_scales(2.0, 0.5, 1.5)
    state, _ = est._start(s)
    raw, j = s.raw_linearisation(state)
    prior_r, prior_j = s.prior_rows(state)
    return s, raw, j, prior_r, prior_j


def test_subset_chi2_from_one_fit_equals_each_subset_fitted_alone():
    # a guard beside the white-noise test below: the fast path against its definition
    s, raw, j, prior_r, prior_j = _linearised_field_session(np.random.default_rng(31), gross_errors=2)
    scores = s.subset_scorer(raw, j, prior_r, prior_j)
    for kept in SUBSETS:
        got = scores(np.array([kept]))[0]
        assert got == pytest.approx(_direct_chi2(s, raw, j, prior_r, prior_j, list(kept)), rel=1e-9)


def test_subset_chi2_on_white_noise_has_the_chi2_distributions_mean_and_variance():
    """Outside reference: residuals drawn here with the session's covariance C (r = −J x₀ + L ε,
    L Lᵀ = C, ε ~ N(0, I); the prior rows −J_p x₀ + η, η ~ N(0, I)) around a linear model whose
    truth x₀ the test chose. Fitted, a subset of m presses leaves χ² with 3m + 3 − 9 degrees of
    freedom (3 rows per press, 3 prior rows, 9 parameters): mean k, variance 2k."""
    rng = np.random.default_rng(32)
    s, _, j, _, prior_j = _linearised_field_session(rng, gross_errors=0)
    lower = np.linalg.cholesky(s.cov)
    x0 = np.concatenate([[0.02, -0.01, 0.03], [0.01, 0.02, -0.005], [0.002, -0.003, 0.004]])
    subsets = SUBSETS
    draws = 3000
    got = np.empty((draws, len(subsets)))
    for i in range(draws):
        raw = -j @ x0 + lower @ rng.standard_normal(27)
        prior_r = -prior_j @ x0 + rng.standard_normal(3)
        scores = s.subset_scorer(raw, j, prior_r, prior_j)
        got[i] = [scores(np.array([kept]))[0] for kept in subsets]
    for col, kept in enumerate(subsets):
        k = 3 * len(kept) + 3 - 9
        # the sample mean's σ is √(2k/draws); the sample variance's about 2k·√((12/k + 2)/draws)
        assert got[:, col].mean() == pytest.approx(k, abs=4 * np.sqrt(2 * k / draws)), kept
        assert got[:, col].var() == pytest.approx(2 * k, abs=4 * 2 * k * np.sqrt((12 / k + 2) / draws)), kept


def test_noise_factor_posterior_mean_by_hand():
    # lognormal: E[λ] = exp(μ + v/2): mode 2 with v 0.5 gives 2·e^0.25 = 2.5681; v 0 leaves the mode
    f = NoiseFactors(mode=(2.0, 1.0, 0.5), log_var=(0.5, 0.0, 2.0))
    assert f.mean == pytest.approx((2.568051, 1.0, 0.5 * np.e), rel=1e-6)


def test_a_fixed_noise_model_keeps_its_factors():
    # variance_prior_dof → ∞ and anisotropy_prior_std → 0 pin every factor to 1 and their
    # uncertainty to 0: σ is the model's
    rng = np.random.default_rng(3)
    sim = simulate_press_session(rng, noise=NoiseProfile.named("field"), n_presses=9)
    e = get_estimator("geometric", variance_prior_dof=1e9, anisotropy_prior_std=1e-9).estimate(sim.presses)
    assert all(v == pytest.approx(1.0, abs=1e-6) for v in e.extras["noise_factors"].values())


# -- grip rotation ---------------------------------------------------------------------------------


def test_session_grip_rotation_recovers_a_known_grip():
    # R_W_F = R_W_D · R_D_P · R_P_F exactly: R_F_P comes back, and with no spread its σ is the pose's
    r_wd = Rotation.from_euler("zyx", [30, -10, 5], degrees=True)
    r_pf = Rotation.from_euler("x", 19, degrees=True)          # a paper-like grip (Table 8, ~19°)
    pens = Rotation.from_euler("xyz", np.random.default_rng(1).uniform(-40, 40, (9, 3)), degrees=True)
    q, sd = grip_profile.session_grip_rotation(r_wd * pens * r_pf, pens, r_wd, [1.0, 2.0, 0.5])
    assert (Rotation.from_quat(q) * r_pf).magnitude() < 1e-9
    assert np.allclose(sd, [1.0, 2.0, 0.5], atol=1e-6)


def test_grip_rotation_profile_by_hand():
    # two sessions ±2° about z, each σ 1°, τ 3°: w = 1/(1 + 9) = 0.1 each, mean 0°, σ = 1/√0.2 =
    # 2.236°; their scatter (0.1·4 + 0.1·4)/1 = 0.8 < 1 widens nothing; prior √(5 + 9) = 3.742°
    sessions = [{"rotation_F_P": Rotation.from_euler("z", a, degrees=True).as_quat().tolist(), "rotation_std_deg": [1.0] * 3}
                for a in (2.0, -2.0)]
    p = grip_profile.combine_rotations(sessions, tau_deg=3.0)
    assert Rotation.from_quat(p["rotation_F_P"]).magnitude() < 1e-9
    assert np.allclose(p["rotation_std_deg"], 2.2361, atol=1e-4) and np.allclose(p["prior_rotation_std_deg"], 3.7417, atol=1e-4)
    # one session never claims less than τ
    one = grip_profile.combine_rotations(sessions[:1])
    assert min(one["rotation_std_deg"]) >= grip_profile.BETWEEN_SESSION_ROTATION_STD_DEG


def test_grip_rotation_is_stored_and_read_back(tmp_path):
    q = Rotation.from_euler("x", 19, degrees=True).as_quat().tolist()
    grip_profile.add_session(tmp_path, "ada", [0.0, 0.014, -0.036], [0.003] * 3, "s1", rotation_F_P=q, rotation_std_deg=[2.0] * 3)
    p = grip_profile.add_session(tmp_path, "ada", [0.0, 0.014, -0.036], [0.003] * 3, "s2")   # no rotation this time
    got = grip_profile.load(tmp_path, "ada")
    assert got["n_sessions"] == 2 and got["n_rotation_sessions"] == 1 == p["n_rotation_sessions"]
    assert (Rotation.from_quat(got["rotation_F_P"]) * Rotation.from_quat(q).inv()).magnitude() < 1e-9 and got["rotation_std_deg"][0] == pytest.approx(np.sqrt(4 + 9))
    with pytest.raises(ValueError, match="grip rotation"):
        grip_profile.add_session(tmp_path, "ada", [0.0] * 3, [0.003] * 3, "s3", rotation_F_P=[0, 0, 0, 2], rotation_std_deg=[1] * 3)
    # a deterministic estimate with the profile's grip undoes the grip (presses made with it)
    from support.estimators import make_session

    presses, truth, _ = make_session(np.random.default_rng(4), 9, fingertip_rotation_P=Rotation.from_quat(q).inv())
    e = get_estimator("deterministic", rotation_F_P=got["rotation_F_P"]).estimate(presses)
    assert (e.pose.rotation * truth.rotation.inv()).magnitude() < 1e-9


def test_grip_rotation_of_a_calibrated_session_leaves_out_its_outliers():
    from support.estimators import make_session

    r_pf = Rotation.from_euler("x", 19, degrees=True)
    presses, truth, _ = make_session(np.random.default_rng(8), 9, fingertip_rotation_P=r_pf)
    # a press whose fingertip rotation is 40° off, named an outlier: it must not pull the grip
    presses[2] = dataclasses.replace(presses[2], fingertip_orientation=presses[2].fingertip_orientation
                                     * Rotation.from_euler("y", 40, degrees=True))

    class Calibrated:      # what the daemon holds after a session: the pose, its σ, the outliers
        pose, rotation_std_deg, outliers = truth, np.array([0.5, 0.5, 0.5]), [2]

    q, sd = grip_profile.grip_rotation_of(presses, Calibrated)
    assert (Rotation.from_quat(q) * r_pf).magnitude() < 1e-9 and np.allclose(sd, 0.5, atol=1e-6)
    Calibrated.outliers = list(range(8))
    assert grip_profile.grip_rotation_of(presses, Calibrated) is None
