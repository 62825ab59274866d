"""Hand-tracking, HMD and QR measurement models: the mechanics, on the legacy profile (the field
profile against published figures: test_sim_noise_field.py)."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hapticalign.core import Pose
from hapticalign.sim_devices.physical import NoiseProfile

HMD = np.array([0.0, 0.0, 0.0])
TIP = np.array([0.35, -0.05, -0.25])
RAY = (TIP - HMD) / np.linalg.norm(TIP - HMD)


def _white_only(profile: NoiseProfile) -> NoiseProfile:
    return profile.replace(fingertip_bias_std_m=0.0, fingertip_bias_field_m=0.0, gross_error_prob=0.0)


def _split(err: np.ndarray):
    along = err @ RAY
    across = err - np.outer(along, RAY)
    return along, across


def test_white_error_is_larger_along_the_view_ray_than_across_it():
    prof = _white_only(NoiseProfile.legacy())
    sn = prof.sample_session(np.random.default_rng(0))
    rng = np.random.default_rng(1)
    n = 4000
    pos, _, _ = sn.measure_fingertips(rng, np.tile(TIP, (n, 1)), Rotation.identity(n), np.tile(HMD, (n, 1)))
    along, across = _split(pos - TIP)
    s_along = along.std()
    s_across = np.sqrt((across**2).sum(axis=1).mean() / 2)  # per across axis
    assert s_along > 2 * s_across
    assert s_along == pytest.approx(prof.fingertip_sigma_along_m, rel=0.06)
    assert s_across == pytest.approx(prof.fingertip_sigma_across_m, rel=0.06)


def test_single_and_vectorised_measurements_share_the_covariance():
    prof = _white_only(NoiseProfile.legacy())
    cov = prof.fingertip_white_covariance(HMD, TIP)
    assert np.allclose(cov, cov.T)
    w, v = np.linalg.eigh(cov)
    assert w[-1] == pytest.approx(prof.fingertip_sigma_along_m**2)
    assert abs(v[:, -1] @ RAY) == pytest.approx(1.0)
    sn = prof.sample_session(np.random.default_rng(0))
    rng = np.random.default_rng(2)
    errs = np.array([sn.measure_fingertip(rng, Pose(Rotation.identity(), TIP), HMD)[0].translation - TIP for _ in range(3000)])
    assert np.allclose(np.cov(errs.T), cov, atol=0.15 * cov.max())


def test_bias_is_systematic_smooth_and_differs_between_sessions():
    prof = NoiseProfile.legacy()
    a = prof.sample_session(np.random.default_rng(3))
    b = prof.sample_session(np.random.default_rng(4))
    near = TIP + np.array([0.002, 0.0, 0.0])
    # smooth: 2 mm away the bias changes far less than the bias itself
    assert np.linalg.norm(a.bias_at(near, HMD) - a.bias_at(TIP, HMD)) < 0.2 * np.linalg.norm(a.bias_at(TIP, HMD))
    assert np.linalg.norm(a.bias_at(TIP, HMD) - b.bias_at(TIP, HMD)) > 1e-4
    # systematic: repeated measurements average to truth + bias, not to truth
    rng = np.random.default_rng(5)
    n = 3000
    pos, _, _ = a.measure_fingertips(rng, np.tile(TIP, (n, 1)), Rotation.identity(n), np.tile(HMD, (n, 1)))
    gross_free = np.linalg.norm(pos - TIP, axis=1) < 0.03
    mean_err = (pos[gross_free] - TIP).mean(axis=0)
    assert np.linalg.norm(mean_err - a.bias_at(TIP, HMD)) < 0.0005


def test_gross_errors_are_rare_and_1_to_3_cm():
    prof = NoiseProfile.legacy().replace(
        fingertip_sigma_across_m=0.0, fingertip_sigma_along_m=0.0, fingertip_bias_std_m=0.0,
        fingertip_bias_field_m=0.0, gross_error_prob=0.05)
    sn = prof.sample_session(np.random.default_rng(6))
    n = 4000
    pos, _, gross = sn.measure_fingertips(np.random.default_rng(7), np.tile(TIP, (n, 1)), Rotation.identity(n), np.tile(HMD, (n, 1)))
    size = np.linalg.norm(pos - TIP, axis=1)
    assert 0.03 < gross.mean() < 0.07
    assert np.all((size[gross] >= 0.01) & (size[gross] <= 0.03))
    assert np.all(size[~gross] < 1e-12)
    assert NoiseProfile.legacy().gross_error_prob <= 0.02  # rare by default


def test_low_profile_is_about_a_millimetre_and_noise_free_is_exact():
    low = NoiseProfile.low()
    total = np.sqrt(np.trace(low.fingertip_white_covariance(HMD, TIP)))
    assert 0.0005 < total < 0.002
    assert low.gross_error_prob == 0 and low.dropout_rate_hz == 0 and low.fingertip_bias_std_m == 0
    free = NoiseProfile.noise_free()
    sn = free.sample_session(np.random.default_rng(0))
    pose = Pose(Rotation.from_rotvec([0.1, 0.2, 0.3]), TIP)
    m, gross = sn.measure_fingertip(np.random.default_rng(1), pose, HMD)
    assert not gross and np.allclose(m.translation, TIP) and (m.rotation.inv() * pose.rotation).magnitude() < 1e-12
    assert free.latency_s == 0


def test_orientation_error_matches_its_sigma():
    prof = NoiseProfile.legacy().replace(fingertip_rot_bias_deg=0.0)
    sn = prof.sample_session(np.random.default_rng(8))
    n = 3000
    _, rot, _ = sn.measure_fingertips(np.random.default_rng(9), np.tile(TIP, (n, 1)), Rotation.identity(n), np.tile(HMD, (n, 1)))
    per_axis = np.degrees(rot.as_rotvec()).std(axis=0)
    assert np.allclose(per_axis, prof.fingertip_rot_sigma_deg, rtol=0.08)


def test_qr_ground_truth_within_2_5_mm_plus_size_error():
    prof = NoiseProfile.legacy()
    sn = prof.sample_session(np.random.default_rng(10))
    truth = Pose(Rotation.from_rotvec([0.0, 0.0, 0.5]), np.array([0.5, 0.0, -0.4]))
    rng = np.random.default_rng(11)
    errs = np.array([sn.measure_qr(rng, truth, HMD).translation - truth.translation for _ in range(2000)])
    bound = prof.qr_position_m * np.sqrt(3) + prof.qr_size_error * prof.qr_distance_m
    assert np.linalg.norm(errs, axis=1).max() <= bound
    assert np.abs(errs).max() > 0.002  # it does fluctuate by millimetres


def test_bias_covariance_matches_the_spread_of_session_biases():
    prof = NoiseProfile.legacy()
    rng = np.random.default_rng(12)
    biases = np.array([prof.sample_session(rng).bias_at(TIP, HMD) for _ in range(4000)])
    assert np.allclose(np.cov(biases.T), prof.fingertip_bias_covariance(), atol=0.12 * prof.fingertip_bias_covariance().max())
    assert np.allclose(NoiseProfile.low().fingertip_bias_covariance(), 0.0)


def test_joint_bias_covariance_between_samples_matches_the_spread_of_session_biases():
    prof = NoiseProfile.legacy()
    rng = np.random.default_rng(13)
    hmd = np.zeros((4, 3))
    tips = np.array([[0.5, 0.0, -0.4], [0.55, 0.05, -0.4], [0.45, -0.1, -0.3], [0.6, 0.2, -0.2]])
    joint = prof.fingertip_bias_joint_covariance(hmd, tips)
    assert joint.shape == (12, 12)
    np.testing.assert_allclose(joint[:3, :3], prof.fingertip_bias_covariance())  # each sample's own block
    draws = np.array([prof.sample_session(rng).bias_at(tips, hmd).reshape(-1) for _ in range(10000)])
    # exact second moment of the simulator's bias, to the Monte-Carlo error (σ ≈ 2e-7 m² here)
    np.testing.assert_allclose(draws.T @ draws / len(draws), joint, atol=1.2e-6)
    # nearer samples share more of the smooth part; the constant part is shared by all
    assert joint[0, 3] > joint[0, 9] > prof.fingertip_bias_std_m**2 * 0.99
