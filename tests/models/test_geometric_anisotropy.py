"""The geometric fit's view-ray anisotropy, from the outside (issue 27).

Sessions are built here: the geometry from tests/support/estimators.py with no noise (physics
only), and each fingertip's error drawn in this file from a covariance written out by hand,
σ_across²·(I − uuᵀ) + σ_along²·uuᵀ with u the press's HMD→fingertip ray — neither the estimator's
noise model (models/estimators/noise.py) nor the simulator's (sim_devices) draws anything. The
estimator is told the `white` tracker model, whose own along/across ratio is
√(3² + 1.5²)/√(1.2² + 1.5²) = 1.75 (mm, noise.py's defaults with the grip jitter in both), so a
ratio of 3 must come from the residuals. A fit that kept the model's shape (mutation: the
anisotropy prior's σ → 1e-6) returns 1.75 and fails.
"""
from dataclasses import replace

import numpy as np
import pytest

from support.estimators import make_session
from hapticalign.models.estimators import get_estimator

ACROSS_M, ALONG_M = 0.001, 0.003     # the hand-written tracker: 1 mm across, 3 mm along the ray
SESSIONS = 200


def _anisotropic_session(rng, n: int, gross: int = 0):
    """(presses, indices given a gross error): geometry from the fixture, noise drawn here."""
    presses, _, true_f = make_session(rng, n)
    out = []
    for p, f in zip(presses, true_f):
        u = f - p.hmd_position
        u /= np.linalg.norm(u)
        cov = ACROSS_M**2 * (np.eye(3) - np.outer(u, u)) + ALONG_M**2 * np.outer(u, u)
        out.append(replace(p, fingertip_position=f + rng.multivariate_normal(np.zeros(3), cov)))
    bad = sorted(int(i) for i in rng.choice(n, size=gross, replace=False)) if gross else []
    for i in bad:   # a gross error: 1–3 cm in a random direction
        d = rng.normal(size=3)
        out[i] = replace(out[i], fingertip_position=out[i].fingertip_position + d / np.linalg.norm(d) * rng.uniform(0.01, 0.03))
    return out, bad


def _fit(n: int, seed: int, gross: int = 0, **options):
    rng = np.random.default_rng(seed)
    est = get_estimator("geometric", tracker="white", **options)
    ratios, false, good, found, planted = [], 0, 0, 0, 0
    for _ in range(SESSIONS):
        presses, bad = _anisotropic_session(rng, n, gross)
        e = est.estimate(presses)
        ratios.append(e.extras["view_ray_std_m"]["ratio"])
        false += len(set(e.outliers) - set(bad))
        good += n - len(bad)
        found += len(set(e.outliers) & set(bad))
        planted += len(bad)
    return np.array(ratios), false, good, found, planted


@pytest.mark.parametrize("n,seed", [(9, 2027), (6, 2028)])
def test_the_fitted_along_across_ratio_comes_back_within_20_percent(n, seed):
    # measured (2026-12-25, the outlier test's trimmed scale): median 3.03 with 9 presses, 2.64
    # with 6 (the prior's pull toward 1.75 is larger with fewer residuals), 2 of 1,800 and 1 of
    # 1,200 good presses named gross; the median of 200 has a sampling σ of about 3 %
    ratios, false, good, _, _ = _fit(n, seed)
    assert abs(np.median(ratios) / (ALONG_M / ACROSS_M) - 1.0) <= 0.20, np.median(ratios)
    # stable: no session's ratio runs off to the factors' limits (0.01…100 on each variance)
    assert np.all((ratios > 0.7) & (ratios < 10.0)), (ratios.min(), ratios.max())
    # and good presses are not named gross for lying along the ray (issue 27: ≤ 1 in 200)
    assert false <= good / 200, (false, good)


def test_gross_errors_are_still_found_on_anisotropic_sessions():
    # 2 of 9 presses 1–3 cm off: the stepping-down search finds most (measured 393 of 400) and
    # names few good presses (measured 2 of 1,400)
    _, false, good, found, planted = _fit(9, 2029, gross=2)
    assert found >= 0.9 * planted and false <= good / 200, (found, planted, false, good)


def test_a_fit_held_to_the_models_shape_misses_the_ratio():
    # the mutation the module doc names, kept as a guard that the ratio test can fail
    ratios, *_ = _fit(9, 2027, anisotropy_prior_std=1e-6)
    assert abs(np.median(ratios) / (ALONG_M / ACROSS_M) - 1.0) > 0.20, np.median(ratios)
