"""The scoreboard's oracle fit and σ honesty measure (hapticalign.bench.oracle), checked against
physics written out here: noise-free presses fix the pose exactly, a press marked gross does not
move the oracle, and z-RMS of errors drawn with a known σ is 1."""
import dataclasses

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.bench import oracle
from hapticalign.sim_devices.physical import NoiseProfile, sample_user, simulate_press_session


def _still_grip_session(seed, **kw):
    rng = np.random.default_rng(seed)
    user = dataclasses.replace(sample_user(rng), press_offset_std_m=0.0, press_rotation_std_deg=0.0)
    return simulate_press_session(rng, user=user, **kw)


def test_noise_free_presses_give_the_true_pose():
    sim = _still_grip_session(1, noise=NoiseProfile.noise_free())
    pose = oracle.oracle_pose(sim)
    assert np.linalg.norm(pose.translation - sim.truth.translation) < 1e-9
    assert (pose.rotation.inv() * sim.truth.rotation).magnitude() < 1e-9


def test_a_gross_press_is_left_out():
    sim = _still_grip_session(2, noise=NoiseProfile.noise_free(), n_presses=8, gross_errors=2, gross_error_m=(0.05, 0.05))
    assert len(sim.gross_indices) == 2
    pose = oracle.oracle_pose(sim)
    # the other six presses are exact, so the oracle is too: the 5 cm errors never entered
    assert np.linalg.norm(pose.translation - sim.truth.translation) < 1e-9


def test_z_rms_of_errors_drawn_with_their_sigma_is_one():
    rng = np.random.default_rng(3)
    n = 20000
    t_true = rng.normal(size=(n, 3))
    q_true = Rotation.random(n, random_state=4).as_quat()
    sig_p = rng.uniform(0.001, 0.01, (n, 3))
    sig_r = rng.uniform(0.5, 2.0, (n, 3))
    t_est = t_true + rng.normal(size=(n, 3)) * sig_p
    # left-multiplied errors: r_true = exp(δθ) r_est, δθ per world axis with σ sig_r (deg)
    d = np.radians(rng.normal(size=(n, 3)) * sig_r)
    q_est = (Rotation.from_rotvec(d).inv() * Rotation.from_quat(q_true)).as_quat()
    zp, zr = oracle.z_rms(t_est, q_est, sig_p, sig_r, t_true, q_true)
    assert abs(zp - 1) < 0.02 and abs(zr - 1) < 0.02
    assert np.isnan(oracle.z_rms(t_est, q_est, None, None, t_true, q_true)[0])


def test_gross_cost_is_the_ratio_of_ratios():
    assert oracle.gross_cost(1.38, 1.2) == 1.38 / 1.2
