"""Estimators against the project's physical-setup simulator (hapticalign.sim_devices.physical),
which was written independently of the estimators' noise model: other bias shape, grips that
vary per press, a head that moves."""
import dataclasses

import numpy as np
import pytest

from hapticalign.models.estimators import get_estimator
from hapticalign.sim_devices.physical import NoiseProfile, sample_user, simulate_press_session

EXACT = dict(along_ray_std_m=1e-6, across_ray_std_m=1e-6, jitter_std_m=0.0, bias_std_m=0.0, bias_field_std_m=0.0)


def z_scores(est, truth):
    dp = est.pose.translation - truth.translation
    dth = (truth.rotation * est.pose.rotation.inv()).as_rotvec()
    return np.r_[dth / np.radians(est.rotation_std_deg), dp / est.position_std_m], np.linalg.norm(dp)


@pytest.mark.parametrize("placement", ["desk", "paper"])
def test_noise_free_simulated_sessions_are_recovered_exactly(placement):
    rng = np.random.default_rng(1)
    est = get_estimator("geometric", **EXACT)
    for _ in range(3):
        user = dataclasses.replace(sample_user(rng), press_offset_std_m=0.0, press_rotation_std_deg=0.0)
        sim = simulate_press_session(rng, placement=placement, user=user, noise=NoiseProfile.noise_free())
        e = est.estimate(sim.presses)
        dp = e.pose.translation - sim.truth.translation
        angle = np.degrees((sim.truth.rotation.inv() * e.pose.rotation).magnitude())
        assert np.linalg.norm(dp) < 1e-4 and angle < 0.01
        np.testing.assert_allclose(e.extras["fingertip_offset_P"], user.fingertip_offset_P, atol=1e-6)


@pytest.mark.parametrize("placement,sessions,profile", [("desk", 200, "field"), ("paper", 100, "field"),
                                                        ("desk", 100, "legacy")])
def test_sigma_is_calibrated_on_simulated_sessions(placement, sessions, profile):
    rng = np.random.default_rng(2 if placement == "desk" else 3)
    # field: the default tracker model (the published figures the field profile is fitted to);
    # legacy: its own figures, written out from docs/simulation.md (6 / 2 mm white along / across
    # the ray, 3 mm bias, a 2 mm field of 0.25 m waves ≈ a 0.068 m squared-exponential), as a lab
    # that measured that tracker would pass them: no session can show its smaller shared bias
    opts = {} if profile == "field" else dict(along_ray_std_m=0.006, across_ray_std_m=0.002, bias_std_m=0.003,
                                              bias_field_std_m=0.002, bias_length_m=0.068)
    geo, det = get_estimator("geometric", **opts), get_estimator("deterministic")
    z, dist_g, dist_d = [], [], []
    for _ in range(sessions):
        sim = simulate_press_session(rng, placement=placement, noise=NoiseProfile.named(profile))
        zi, d = z_scores(geo.estimate(sim.presses), sim.truth)
        z.append(zi)
        dist_g.append(d)
        dist_d.append(z_scores(det.estimate(sim.presses), sim.truth)[1])
    ratio = np.sqrt(np.mean(np.square(z), axis=0))
    # issue 19's target: z-RMS of rotation and of position within 0.7-1.4 on every profile, each
    # axis with a little more room for sampling
    z = np.array(z)
    pooled = np.sqrt(np.mean(np.square(z[:, :3]))), np.sqrt(np.mean(np.square(z[:, 3:])))
    assert all(0.7 < v < 1.4 for v in pooled), (pooled, ratio)
    assert np.all((ratio > 0.6) & (ratio < 1.6)), ratio
    # The paper's point (§3.6): the deterministic chain is far worse than a fit to all presses;
    # under the field profile less so, as the field's shared part is in every method's error.
    factor = 2.0 if profile == "legacy" else 1.4
    assert np.sqrt(np.mean(np.square(dist_g))) < np.sqrt(np.mean(np.square(dist_d))) / factor


def test_simulated_gross_errors_are_flagged_and_sigma_stays_honest():
    rng = np.random.default_rng(4)
    est = get_estimator("geometric")
    found = injected = false = 0
    z = []
    for _ in range(50):
        sim = simulate_press_session(rng, n_presses=9, gross_errors=int(rng.integers(1, 4)), gross_error_m=(0.02, 0.03))
        e = est.estimate(sim.presses)
        found += len(set(e.outliers) & set(sim.gross_indices))
        false += len(set(e.outliers) - set(sim.gross_indices))
        injected += len(sim.gross_indices)
        z.append(z_scores(e, sim.truth)[0])
    # Errors in random directions: those mostly along the view ray hide inside its larger σ.
    assert found / injected > 0.55, (found, injected)
    assert false / 50 < 0.15
    assert np.all(np.sqrt(np.mean(np.square(z), axis=0)) < 1.5)


def test_large_simulated_gross_errors_are_always_flagged():
    rng = np.random.default_rng(5)
    est = get_estimator("geometric")
    for _ in range(15):
        # only the forced errors: the profile's own glitches (up to 5 cm) are not "large"
        sim = simulate_press_session(rng, n_presses=9, gross_errors=int(rng.integers(1, 4)), gross_error_m=(0.06, 0.12),
                                     noise=NoiseProfile.field().replace(gross_error_prob=0.0, gross_edge_prob=0.0))
        e = est.estimate(sim.presses)
        assert set(sim.gross_indices) <= set(e.outliers)


def test_clustered_simulated_presses_warn():
    rng = np.random.default_rng(6)
    sim = simulate_press_session(rng, n_presses=8, cluster_radius_m=0.03)
    e = get_estimator("geometric").estimate(sim.presses)
    assert any(w.startswith("clustered presses") for w in e.warnings), e.warnings
