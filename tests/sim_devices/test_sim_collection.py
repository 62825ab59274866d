"""The §2.3 collection session used by the network's dataset builder."""
import numpy as np

from hapticalign.sim_devices.physical import NoiseProfile, TouchKinematics, simulate_collection


def test_collection_arrays_are_consistent():
    c = simulate_collection(np.random.default_rng(0), placement="paper", duration_s=20.0, rate_hz=30)
    n = len(c)
    assert n == 600
    assert c.time_ns.dtype == np.int64 and np.all(np.diff(c.time_ns) > 0)
    assert np.allclose(np.diff(c.time_ns), 1e9 / 30, atol=1)
    for name, width in (("hmd_W", 3), ("fingertip_W", 3), ("pen_position_D", 3), ("pen_quat_D", 4), ("hmd_quat_W", 4),
                        ("fingertip_quat_W", 4), ("fingertip_true_W", 3)):
        assert getattr(c, name).shape == (n, width), name
    assert c.tracked.shape == (n,) and c.tracked.dtype == bool
    assert np.all(np.isnan(c.fingertip_W[~c.tracked])) and np.all(np.isfinite(c.fingertip_W[c.tracked]))
    assert np.allclose(np.linalg.norm(c.pen_quat_D, axis=1), 1.0)
    assert np.allclose(np.linalg.norm(c.fingertip_quat_W[c.tracked], axis=1), 1.0)
    # the pen positions are reachable Touch poses
    assert np.all(TouchKinematics.in_reach_box(c.pen_position_D))
    # the true fingertip is on the pen (offset of a few cm) through the true placement
    gap = np.linalg.norm(c.truth.apply(c.pen_position_D) - c.fingertip_true_W, axis=1)
    assert np.all(gap < 0.06)
    # the stylus moves about during the collection
    assert np.ptp(c.pen_position_D, axis=0).min() > 0.05


def test_measured_fingertips_carry_noise_and_latency_and_qr_truth_is_close():
    c = simulate_collection(np.random.default_rng(1), placement="desk", duration_s=20.0)
    err = np.linalg.norm(c.fingertip_W[c.tracked] - c.fingertip_true_W[c.tracked], axis=1)
    assert 0.002 < np.median(err) < 0.03
    d = np.linalg.norm(c.truth_qr.translation - c.truth.translation)
    assert 0 < d < 0.008
    free = simulate_collection(np.random.default_rng(1), placement="desk", duration_s=5.0,
                               noise=NoiseProfile.noise_free())
    assert free.tracked.all()
    assert np.allclose(free.fingertip_W, free.fingertip_true_W, atol=1e-12)
    assert np.allclose(free.truth_qr.translation, free.truth.translation)


def test_same_rng_same_collection():
    a = simulate_collection(np.random.default_rng(5), placement="paper", duration_s=3.0)
    b = simulate_collection(np.random.default_rng(5), placement="paper", duration_s=3.0)
    assert np.array_equal(a.fingertip_W, b.fingertip_W, equal_nan=True)
    assert np.array_equal(a.pen_quat_D, b.pen_quat_D)
