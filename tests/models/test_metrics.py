"""bench.metrics: the paper's error definitions (§3.2) on cases with known answers."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hapticalign import conventions
from hapticalign.bench import metrics


def test_distance_and_axis_errors():
    est = np.array([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]])
    true = np.array([[1.0, 2.0, 0.0], [3.0, -4.0, 0.0]])
    np.testing.assert_allclose(metrics.distance_errors(est, true), [3.0, 5.0])
    np.testing.assert_allclose(metrics.position_errors(est, true), [[0, 0, 3], [-3, 4, 0]])


def test_wrap_is_half_open_at_180():
    np.testing.assert_allclose(metrics.wrap_deg([179.0, 181.0, -181.0, 360.0, 540.0, -180.0]), [179, -179, 179, 0, -180, -180])


def test_euler_errors_wrap_across_180():
    # 179° vs −179° about z is a 2° error, not 358°.
    a = Rotation.from_euler("xyz", [0, 0, 179], degrees=True)
    b = Rotation.from_euler("xyz", [0, 0, -179], degrees=True)
    np.testing.assert_allclose(metrics.euler_errors_deg(a, b), [[0, 0, 2]], atol=1e-9)


def test_euler_columns_are_x_y_z_whatever_the_order():
    truth = Rotation.identity()
    est = Rotation.from_euler("zxy", [3, 1, 2], degrees=True)
    np.testing.assert_allclose(metrics.euler_errors_deg(est, truth, seq="zxy"), [[1, 2, 3]], atol=1e-9)


# R_W_D of a Touch facing the user with its axes on the world's (x right, y up, z toward the user),
# written in internal axes (x forward, y left, z up): columns −y, +z, −x.
FACING = Rotation.from_matrix([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def test_paper_euler_uses_unity_axes():
    # The Touch yawed about the vertical ({D}'s +y) is a rotation about Unity's y: only y moves.
    truth = FACING * Rotation.from_euler("y", 30, degrees=True)
    est = FACING * Rotation.from_euler("y", 35, degrees=True)
    np.testing.assert_allclose(metrics.paper_euler_errors_deg(est, truth), [[0, 5, 0]], atol=1e-9)
    # Pitched about its own x (right) is a rotation about Unity's x (right).
    est = FACING * Rotation.from_euler("x", 4, degrees=True)
    err = metrics.paper_euler_errors_deg(est, FACING)
    assert err[0, 0] == pytest.approx(4.0, abs=1e-6) and err[0, 2] == pytest.approx(0.0, abs=1e-6)


def test_geodesic_and_rotvec_errors_follow_the_covariance_convention():
    truth = Rotation.random(random_state=1)
    delta = np.radians([0.5, -1.0, 2.0])
    est = Rotation.from_rotvec(-delta) * truth  # r_true = exp([δθ]×)·r_est
    np.testing.assert_allclose(metrics.rotvec_errors_deg(est, truth), [np.degrees(delta)], atol=1e-9)
    assert metrics.geodesic_deg(est, truth)[0] == pytest.approx(np.degrees(np.linalg.norm(delta)))


def test_summary_statistics():
    v = np.arange(1, 1001, dtype=float)
    s = metrics.summary(np.r_[v, np.nan])
    assert s["n"] == 1000 and s["min"] == 1 and s["max"] == 1000
    assert s["mean"] == pytest.approx(500.5) and s["median"] == pytest.approx(500.5)
    assert s["p99.9"] == pytest.approx(np.percentile(v, 99.9))
    assert s["rmse"] == pytest.approx(np.sqrt(np.mean(v**2)))
    assert metrics.summary([])["n"] == 0
    np.testing.assert_allclose(metrics.rmse(np.array([[3.0, 0.0], [4.0, 0.0]])), [np.sqrt(12.5), 0.0])


def test_pose_error_table_shapes():
    r = Rotation.random(5, random_state=2)
    t = np.random.default_rng(0).normal(size=(5, 3))
    table = metrics.pose_error_table(t + 0.001, r, t, r)
    np.testing.assert_allclose(table["distance"], np.sqrt(3) * 0.001)
    assert table["euler_axis_deg"].shape == (5, 3) and np.allclose(table["euler_axis_deg"], 0, atol=1e-6)
    assert table["rotvec_deg"].shape == (5, 3)
