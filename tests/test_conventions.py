"""World conventions: round trips, handedness, and known axes of OpenXR and Unity."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hapticalign import conventions as cv
from hapticalign.core import Pose
from hapticalign.errors import InputError


@pytest.mark.parametrize("conv", ["openxr", "unity", "internal"])
def test_round_trip_positions_rotations_poses(conv):
    rng = np.random.default_rng(1)
    p = rng.normal(size=(10, 3))
    np.testing.assert_allclose(cv.position_from_internal(cv.position_to_internal(p, conv), conv), p, atol=1e-12)
    r = Rotation.random(10, random_state=rng)
    back = cv.rotation_from_internal(cv.rotation_to_internal(r, conv), conv)
    assert np.all((back.inv() * r).magnitude() < 1e-9)
    pose = Pose(Rotation.random(random_state=rng), rng.normal(size=3))
    again = cv.world_pose_from_internal(cv.world_pose_to_internal(pose, conv), conv)
    np.testing.assert_allclose(again.as_matrix(), pose.as_matrix(), atol=1e-12)


def test_known_axes():
    # OpenXR: forward is -z, up is +y, right is +x. Internal: forward +x, left +y, up +z.
    np.testing.assert_allclose(cv.position_to_internal([0, 0, -1], "openxr"), [1, 0, 0])
    np.testing.assert_allclose(cv.position_to_internal([0, 1, 0], "openxr"), [0, 0, 1])
    np.testing.assert_allclose(cv.position_to_internal([1, 0, 0], "openxr"), [0, -1, 0])
    # Unity: forward is +z, up +y, right +x (left-handed).
    np.testing.assert_allclose(cv.position_to_internal([0, 0, 1], "unity"), [1, 0, 0])
    np.testing.assert_allclose(cv.position_to_internal([1, 0, 0], "unity"), [0, -1, 0])
    assert np.linalg.det(cv.axis_map("openxr")) == pytest.approx(1.0)
    assert np.linalg.det(cv.axis_map("unity")) == pytest.approx(-1.0)


def test_rotation_maps_points_consistently():
    """Rotating a point then converting equals converting both then rotating, in each convention."""
    rng = np.random.default_rng(2)
    for conv in ("openxr", "unity"):
        r_ext = Rotation.random(random_state=rng)
        p_ext = rng.normal(size=3)
        r_int = cv.rotation_to_internal(r_ext, conv)
        np.testing.assert_allclose(
            r_int.apply(cv.position_to_internal(p_ext, conv)),
            cv.position_to_internal(r_ext.apply(p_ext), conv),
            atol=1e-12,
        )


def test_unity_yaw_sense_flips():
    """A +90° yaw in Unity (left-handed, about +y) turns forward (+z) to right (+x): internal -y."""
    r_unity = Rotation.from_matrix([[0, 0, 1], [0, 1, 0], [-1, 0, 0]])  # maps +z to +x as Unity does
    fwd_int = cv.position_to_internal([0, 0, 1], "unity")
    np.testing.assert_allclose(cv.rotation_to_internal(r_unity, "unity").apply(fwd_int), [0, -1, 0], atol=1e-12)


def test_covariance_and_std_relabel():
    cov = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    out = cv.world_covariance_from_internal(cov, "openxr")
    # internal (x fwd, y left, z up) -> openxr (x right, y up, z back): variances permute
    np.testing.assert_allclose(np.diag(out), [2.0, 3.0, 1.0, 5.0, 6.0, 4.0])
    np.testing.assert_allclose(cv.axis_std_from_internal([1.0, 2.0, 3.0], "unity"), [2.0, 3.0, 1.0])


def test_unknown_convention_is_named():
    with pytest.raises(InputError, match="unknown world convention 'ros'"):
        cv.axis_map("ros")
