"""The frame contract against the outside definitions: hand-worked fixtures and plain-numpy maps.

Expected values come from clients/fixtures/frames.json (typed in from the OpenXR, Unity and
OpenHaptics definitions) or from the formulas in tests/frame_fixtures.py, never from the inverse
of the converter under test.
"""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from support.frames import CASE_IDS, CASES, place_device_point, quat_angle_deg, quat_matrix, world_point_to_internal
from hapticalign import conventions as cv
from hapticalign.core import Pose
from hapticalign.errors import InputError

FRAMES = ("base_pose", "stylus", "fingertip")


def _pose(entry) -> Pose:
    return Pose.from_quat(entry["position_m"], entry["quat_xyzw"])


@pytest.mark.parametrize("conv", ["openxr", "unity"])
@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_worked_examples_come_in(case, frame, conv):
    """What an app sends for a physical frame lands on the hand-worked internal pose."""
    got = cv.world_pose_to_internal(_pose(case[frame][conv]), conv)
    want = case[frame]["internal"]
    np.testing.assert_allclose(got.translation, want["position_m"], atol=1e-8)
    assert quat_angle_deg(got.quat_xyzw, want["quat_xyzw"]) < 1e-4


@pytest.mark.parametrize("conv", ["openxr", "unity"])
@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_worked_examples_go_out(case, frame, conv):
    """The internal pose is published as the hand-worked OpenXR / Unity pose."""
    got = cv.world_pose_from_internal(_pose(case[frame]["internal"]), conv)
    want = case[frame][conv]
    np.testing.assert_allclose(got.translation, want["position_m"], atol=1e-8)
    assert quat_angle_deg(got.quat_xyzw, want["quat_xyzw"]) < 1e-4


def test_an_axis_aligned_touch_is_the_identity_in_openxr_and_unity():
    """A Touch whose axes match the OpenXR world's reads the identity, in both conventions."""
    internal = _pose(CASES[0]["base_pose"]["internal"])
    for conv in ("openxr", "unity"):
        q = cv.world_pose_from_internal(internal, conv).quat_xyzw
        assert quat_angle_deg(q, [0, 0, 0, 1]) < 1e-6, conv


@pytest.mark.parametrize("conv", ["openxr", "unity"])
@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_published_base_pose_places_openhaptics_points(case, conv):
    """An app applying the published base_pose to a device point (mm -> m) gets the worked point."""
    pub = cv.world_pose_from_internal(_pose(case["base_pose"]["internal"]), conv)
    for pt in case["base_pose"]["device_points"]:
        got = place_device_point(pub.translation, pub.quat_xyzw, np.array(pt["device_mm"]) / 1000.0, conv)
        np.testing.assert_allclose(got, pt[f"{conv}_m"], atol=1e-8)


@pytest.mark.parametrize("conv", ["openxr", "unity"])
def test_random_placements_map_points_where_plain_numpy_puts_them(conv):
    """Property: for random T_W_D, the published pose maps OpenHaptics points to where the internal
    pose puts them, carried into the app's world by the axis rule written in the test."""
    rng = np.random.default_rng(7)
    for _ in range(200):
        q_int = rng.normal(size=4)
        q_int /= np.linalg.norm(q_int)
        t_int = rng.uniform(-1.0, 1.0, 3)
        pub = cv.world_pose_from_internal(Pose.from_quat(t_int, q_int), conv)
        p_D = rng.uniform(-0.2, 0.2, 3)
        p_W_internal = t_int + quat_matrix(q_int) @ p_D
        p_W_app = place_device_point(pub.translation, pub.quat_xyzw, p_D, conv)
        np.testing.assert_allclose(world_point_to_internal(p_W_app, conv), p_W_internal, atol=1e-9)


def test_known_world_axes():
    # OpenXR: forward is -z, up is +y, right is +x. Internal: forward +x, left +y, up +z.
    np.testing.assert_allclose(cv.position_to_internal([0, 0, -1], "openxr"), [1, 0, 0])
    np.testing.assert_allclose(cv.position_to_internal([0, 1, 0], "openxr"), [0, 0, 1])
    np.testing.assert_allclose(cv.position_to_internal([1, 0, 0], "openxr"), [0, -1, 0])
    # Unity: forward is +z, up +y, right +x (left-handed).
    np.testing.assert_allclose(cv.position_to_internal([0, 0, 1], "unity"), [1, 0, 0])
    np.testing.assert_allclose(cv.position_to_internal([1, 0, 0], "unity"), [0, -1, 0])


def test_unity_yaw_turns_the_gameobject_as_unity_does():
    """Unity's Quaternion.Euler(0, 90, 0) = (0, sin 45°, 0, cos 45°) turns a GameObject's forward
    (local +z) to Unity's +x (right). Local +z is OpenHaptics −z, so {D}'s +z then points left:
    internal +y."""
    r = cv.orientation_to_internal(Rotation.from_quat([0.0, np.sqrt(0.5), 0.0, np.sqrt(0.5)]), "unity")
    np.testing.assert_allclose(r.apply([0, 0, 1]), [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(r.apply([0, 1, 0]), [0, 0, 1], atol=1e-12)   # up stays up


def test_an_openxr_index_tip_joint_keeps_its_axes():
    """XR_EXT_hand_tracking: the joint's −z points toward the finger tip, +y out of the back of the
    finger. A finger pointing forward, nail up, in OpenXR has the identity orientation; inside,
    its −z must point forward (+x) and its +y up (+z)."""
    r = cv.orientation_to_internal(Rotation.identity(), "openxr")
    np.testing.assert_allclose(r.apply([0, 0, -1]), [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(r.apply([0, 1, 0]), [0, 0, 1], atol=1e-12)


def test_covariance_and_std_relabel():
    cov = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    out = cv.world_covariance_from_internal(cov, "openxr")
    # internal (x fwd, y left, z up) -> openxr (x right, y up, z back): variances permute
    np.testing.assert_allclose(np.diag(out), [2.0, 3.0, 1.0, 5.0, 6.0, 4.0])
    np.testing.assert_allclose(cv.axis_std_from_internal([1.0, 2.0, 3.0], "unity"), [2.0, 3.0, 1.0])


def test_unknown_convention_is_named():
    with pytest.raises(InputError, match="unknown world convention 'ros'"):
        cv.axis_map("ros")


def test_a_sign_flipped_in_an_axis_map_is_refused(monkeypatch):
    """One sign wrong in the OpenXR table (left = +x) makes it a reflection: refused by name."""
    import numpy as np
    import pytest

    from hapticalign import conventions

    flipped = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    monkeypatch.setitem(conventions._AXES, "openxr", flipped)
    with pytest.raises(AssertionError, match="'openxr'"):
        conventions._check_maps()
