"""The drift watch's statistics follow their χ² distributions on bump-free check presses
(daemon/calibration/drift_watch.py, daemon/calibration/drift_model.py): mean and variance over many checks against the
distribution's, χ²ₖ having mean k and variance 2k, with tolerances from the sampling error of N
draws. A "no alarm" test passes a statistic that is too small; these do not.

The presses are drawn here, in numpy, from the error model the watch states (drift_model.py's
docstring and the defaults docs/service.md lists for ``[drift]``), with every figure written out by
hand below, not read from the code: the calibration's own error δξ and the fingertip offset's error
δo drawn from the covariance the estimate claims times 4 (drift_watch's ``inflate``: the model takes
the estimate's covariance as 4× too small), the tracker's shared bias c, its smooth error field g
(a Gaussian field of the HMD→fingertip vector, 10 mm RMS as a vector, squared-exponential
correlation averaged over lengths uniform in 0.1–0.15 m), and the jitter w new at each press
(0.8 mm across the view ray, 1.0 mm along it, 1.5 mm of grip per axis). The fingertip is put where
the true pose and offset put it, exactly (no linearisation here), fᵢ = R (pᵢ + Rᵢ o) + t + c +
g(fᵢ − hᵢ) + wᵢ.

Sampling error: for N independent χ²ₖ draws the mean has σ = √(2k/N), and the sample variance
σ ≈ √((μ₄ − σ⁴)/N) with σ² = 2k and μ₄ = 12k² + 48k (χ²ₖ's cumulants κ₂ = 2k, κ₄ = 48k; μ₄ = κ₄ +
3κ₂²), so √((8k² + 48k)/N). The tolerance is 4σ (fixed seeds, so the test is repeatable; 4σ so that
another seed passes too), against which a halved statistic is off by over 20σ.
"""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hapticalign.bench.drift import _checks
from hapticalign.core import Estimate, Pose, Press
from hapticalign.daemon.calibration.drift_watch import DriftWatch
from hapticalign.models.estimators import get_estimator
from hapticalign.sim_devices.physical import NoiseProfile, sample_placement, sample_user, simulate_press_session

MM = 1e-3
# the watch's stated model (docs/service.md, [drift] defaults; drift_watch.py DEFAULT_INFLATE)
ACROSS, ALONG, GRIP = 0.8 * MM, 1.0 * MM, 1.5 * MM
BIAS = 6.0 * MM
FIELD_PER_AXIS = 10.0 * MM / np.sqrt(3.0)
FIELD_LENGTHS = (0.10, 0.15)
INFLATE = 4.0
# one calibration: what it claims about itself
CAL_COV = np.diag([(0.1 * np.pi / 180) ** 2] * 3 + [(1.0 * MM) ** 2] * 3)   # 0.1° and 1 mm per axis
O_STD = np.full(3, 1.0 * MM)
O_NOMINAL = np.array([0.0, 0.017, -0.036])


def _tol(k: float, n: int) -> tuple[float, float]:
    """4σ sampling error of the mean and of the sample variance of n χ²ₖ draws (module doc)."""
    return 4 * np.sqrt(2 * k / n), 4 * np.sqrt((8 * k * k + 48 * k) / n)


def _field_cov(rel: np.ndarray) -> np.ndarray:
    """(n, n) covariance per axis of the tracker's field between HMD→fingertip vectors (n, 3): σ²
    times exp(−d²/2ℓ²) averaged over ℓ uniform in FIELD_LENGTHS (midpoint rule, 400 lengths)."""
    d2 = np.sum((rel[:, None, :] - rel[None, :, :]) ** 2, axis=-1)
    lo, hi = FIELD_LENGTHS
    ell = lo + (hi - lo) * (np.arange(400) + 0.5) / 400
    return FIELD_PER_AXIS**2 * np.mean(np.exp(-0.5 * d2[..., None] / ell**2), axis=-1)


def _use(rng: np.random.Generator, n: int) -> tuple[Estimate, list[Press]]:
    """One calibration (what the estimate says) and n check presses of one use of the headset, the
    Touch where it was calibrated, every error drawn from the model stated in the module doc."""
    R_est = Rotation.from_euler("zyx", rng.uniform(-np.pi, np.pi, 3))
    t_est = np.array([0.45, -0.05, -0.25]) + rng.normal(0.0, 0.05, 3)
    est = Estimate(pose=Pose(R_est, t_est), method="geometric", position_std_m=np.sqrt(np.diag(CAL_COV)[3:]),
                   rotation_std_deg=np.degrees(np.sqrt(np.diag(CAL_COV)[:3])), covariance=CAL_COV,
                   extras={"fingertip_offset_P": O_NOMINAL.tolist(), "fingertip_offset_std_m": O_STD.tolist()})
    # the truth, off the estimate by what it claims (×4): δθ left-multiplied in {W}, δt, δo
    xi = rng.multivariate_normal(np.zeros(6), INFLATE * CAL_COV)
    R_true, t_true = Rotation.from_rotvec(xi[:3]) * R_est, t_est + xi[3:]
    o_true = O_NOMINAL + rng.normal(0.0, np.sqrt(INFLATE) * O_STD)
    p = rng.uniform([-0.08, -0.06, -0.035], [0.08, 0.06, 0.035], (n, 3))
    rp = Rotation.from_rotvec(rng.normal(0.0, 0.4, (n, 3)))
    f_true = R_true.apply(p + rp.apply(o_true)) + t_true
    hmd = rng.normal(0.0, 0.03, (n, 3))                   # the head moves a few cm between presses
    rel = f_true - hmd
    g = np.linalg.cholesky(_field_cov(rel) + 1e-15 * np.eye(n)) @ rng.standard_normal((n, 3))
    c = rng.normal(0.0, BIAS, 3)
    u = rel / np.linalg.norm(rel, axis=1, keepdims=True)
    z = rng.standard_normal((n, 3))
    # across σa, along σl: σa·z + (σl − σa)(u·z)u; plus the grip, every way
    w = ACROSS * z + (ALONG - ACROSS) * np.sum(u * z, axis=1, keepdims=True) * u + rng.normal(0.0, GRIP, (n, 3))
    f = f_true + c + g + w
    return est, [Press(hmd_position=hmd[i], fingertip_position=f[i], pen_position=p[i], pen_orientation=rp[i])
                 for i in range(n)]


def test_the_innovation_d2_of_bump_free_check_presses_is_chi2_with_3_degrees_of_freedom():
    """d² = eᵀV⁻¹e of a press's innovation e = r − E[r | the earlier presses], V its covariance under
    the model. e is a Gaussian 3-vector (the residual is a point in space), so d² ~ χ²₃: mean 3,
    variance 6. And the innovations of one run are independent (each is what the press adds to the
    earlier ones: the prediction-error decomposition of a Gaussian sequence), so all N = 50 × 40
    d² values are independent draws, and the sampling errors of the module doc apply with N = 2000."""
    k, d2 = 3, []
    rng = np.random.default_rng(2026)
    for _ in range(50):
        est, presses = _use(rng, 40)
        watch = DriftWatch(est)
        d2 += [watch.check(p).d2 for p in presses]
        assert not watch.alarm, watch.status_json()
    d2 = np.array(d2)
    tm, tv = _tol(k, len(d2))
    assert abs(d2.mean() - k) < tm, (d2.mean(), k, tm)
    assert abs(d2.var(ddof=1) - 2 * k) < tv, (d2.var(ddof=1), 2 * k, tv)


def test_the_change_statistic_for_one_change_point_is_chi2_with_6_degrees_of_freedom():
    """Λ for one change point τ is the GLR of "a rigid move before press τ": sᵀF⁻¹s with s = BᵀK⁻¹r
    and F = BᵀK⁻¹B, B stacking J = [−[x]×, I] of the presses from τ on; δξ has 6 components (3 of
    rotation, 3 of translation), so with r ~ N(0, K) s ~ N(0, F) and Λ ~ χ²₆: mean 6, variance 12.
    The watch maximises over τ; with ``window`` = ``min_after`` = 4 it tries one τ (the last four
    presses moved against the six before them). One Λ per use (after its 10th press), so the N = 400
    values are independent."""
    k, lam = 6, []
    rng = np.random.default_rng(2027)
    for _ in range(400):
        est, presses = _use(rng, 10)
        watch = DriftWatch(est, window=4, min_after=4)
        for p in presses:
            watch.check(p)
        assert watch.change_at is not None and len(watch.model_checks()) >= 8, watch.status_json()
        lam.append(watch.glr)
    lam = np.array(lam)
    tm, tv = _tol(k, len(lam))
    assert abs(lam.mean() - k) < tm, (lam.mean(), k, tm)
    assert abs(lam.var(ddof=1) - 2 * k) < tv, (lam.var(ddof=1), 2 * k, tv)


@pytest.mark.xfail(strict=True, reason=(
    "the watch's model is wider than the simulator's noise: on the field profile with its gross "
    "glitches off, 25 users x 40 check presses (seed 7, 2026-12-25): d² mean 2.15, variance 4.5, against "
    "χ²₃'s 3 ± 0.08 and 6 ± 0.46 (1σ). The model's jitter (0.8/1.0 mm + 1.5 mm grip), bias (6 mm), "
    "field lengths (0.1-0.15 m, the simulator's 0.1-0.3) and inflate (4) are each at or over the "
    "simulator's, on purpose (drift_model.py); not refitted to the simulator here"))
def test_the_innovation_d2_on_the_simulators_noise_is_chi2_with_3_degrees_of_freedom():
    """As above, on check presses the simulator measures (``bench drift``'s ``_checks``: the field
    noise profile, a new draw of the tracker's session noise per user) against a 9-press geometric
    calibration, gross glitches left out (the gate, not the Gaussian, is what handles those)."""
    k, d2 = 3, []
    rng = np.random.default_rng(7)
    profile = NoiseProfile.field().replace(gross_error_prob=0.0, gross_edge_prob=0.0)
    for _ in range(20):
        user = sample_user(rng)
        truth = sample_placement(rng, "desk", user=user)
        cal = get_estimator("geometric").estimate(simulate_press_session(rng, placement=truth, user=user, n_presses=9).presses)
        watch = DriftWatch(cal)
        d2 += [watch.check(p).d2 for p in _checks(rng, profile.sample_session(rng), truth, user, 40)]
    d2 = np.array(d2)
    tm, tv = _tol(k, len(d2))
    assert abs(d2.mean() - k) < tm and abs(d2.var(ddof=1) - 2 * k) < tv, (d2.mean(), d2.var(ddof=1), tm, tv)
