"""The simulated Touch: workspace size, the inkwell origin, forward/inverse consistency."""
import numpy as np
import pytest

from hapticalign.sim_devices.physical import PUBLISHED_WORKSPACE_MM, TouchKinematics


def test_workspace_matches_published_size_within_15_percent_per_axis():
    ext = TouchKinematics().workspace_extent(200_000)
    ratio = ext / PUBLISHED_WORKSPACE_MM
    assert np.all(np.abs(ratio - 1.0) < 0.15), f"W×H×D {ext.round()} mm vs {PUBLISHED_WORKSPACE_MM}"


def test_stylus_in_the_inkwell_reads_the_openhaptics_home_with_pen_axes_aligned_to_the_device():
    # research (physical-facts.md): the OpenHaptics origin is not the inkwell; a docked stylus reads
    # about (0, -65.5, -88.1) mm (a Touch driver's comment; drivers/vectors.py home_inkwell)
    kin = TouchKinematics()
    pose = kin.forward(kin.home_joints_rad)
    assert np.allclose(pose.translation * 1000, [0.0, -65.51, -88.11], atol=0.01)
    assert pose.rotation.magnitude() < 1e-12


def test_presses_stay_in_the_usable_workspace():
    # spec sheet (research): usable workspace 160 W x 120 H x 70 D mm
    from hapticalign.sim_devices.physical import simulate_press_session

    pen = np.array([p.pen_position for i in range(20)
                    for p in simulate_press_session(np.random.default_rng([3, i])).presses])
    assert np.all(np.ptp(pen, axis=0) * 1000 <= np.array([160.0, 120.0, 70.0]) + 1e-9)
    assert np.all(np.ptp(pen, axis=0) * 1000 >= 0.6 * np.array([160.0, 120.0, 70.0]))


def test_inverse_reproduces_every_sampled_pose():
    kin = TouchKinematics()
    q = kin.sample_joints(np.random.default_rng(4), 300)
    assert np.all(kin.reachable(q))
    for qq in q:
        pose = kin.forward(qq)
        back = kin.inverse(pose)
        assert back is not None
        again = kin.forward(back)
        assert np.allclose(again.translation, pose.translation, atol=1e-9)
        assert (again.rotation.inv() * pose.rotation).magnitude() < 1e-8


def test_sampled_joints_respect_limits_and_unreachable_poses_are_refused():
    kin = TouchKinematics()
    q = kin.sample_joints(np.random.default_rng(1), 1000)
    assert np.all(q >= kin.limits_rad[:, 0]) and np.all(q <= kin.limits_rad[:, 1])
    far = kin.forward(kin.home_joints_rad)
    far = type(far)(far.rotation, np.array([0.0, 0.0, 0.6]))  # 0.6 m in front: beyond both links
    assert kin.inverse(far) is None


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_forward_is_smooth_in_each_arm_joint(axis):
    kin = TouchKinematics()
    q = kin.home_joints_rad + np.array([0.1, 0.4, 0.6, 0, 0, 0])
    dq = np.zeros(6)
    dq[axis] = 1e-4
    step = np.linalg.norm(kin.forward(q + dq).translation - kin.forward(q).translation)
    # A link of ≤ 0.27 m moves at most 0.27 m per rad.
    assert 0 < step < 0.27 * 1e-4 + 1e-12


def test_openhaptics_joint_convention_round_trips_and_follows_the_driver_mapping():
    from hapticalign.sim_devices.physical.kinematics import from_openhaptics_joints, to_openhaptics_joints

    kin = TouchKinematics()
    q = kin.sample_joints(np.random.default_rng(3), 200)
    oh = to_openhaptics_joints(q)
    assert np.allclose(from_openhaptics_joints(oh), q, atol=1e-12)
    # arm: waist = −j0, shoulder = j1, elbow = j2 − j1 (omni_state.cpp)
    assert np.allclose(-oh[:, 0], q[:, 0]) and np.allclose(oh[:, 1], q[:, 1])
    assert np.allclose(oh[:, 2] - oh[:, 1], q[:, 2])


def test_inverse_of_the_home_pose_turned_about_the_waist_axis_turns_only_the_waist():
    """Physics, not forward(): the waist is a vertical joint (URDF: about the base's vertical axis;
    OpenHaptics +y up), so the docked pose turned by θ about the vertical line through the shoulder
    is reached by the home joints with θ more waist, every other joint as at home. The home pose
    itself is the driver's docked reading (0, -65.51, -88.11) mm, pen axes along {D}'s."""
    from scipy.spatial.transform import Rotation

    from hapticalign.core import Pose
    from hapticalign.sim_devices.physical.kinematics import _HOME_FROM_SHOULDER, INKWELL_M

    kin = TouchKinematics()
    home = np.array([0.0, -0.06551, -0.08811])
    shoulder = INKWELL_M - _HOME_FROM_SHOULDER                      # on the waist axis
    for deg in (-30.0, 15.0, 40.0):
        turn = Rotation.from_euler("y", deg, degrees=True)
        q = kin.inverse(Pose(turn, shoulder + turn.apply(home - shoulder)))
        assert q is not None, deg
        want = kin.home_joints_rad.copy()
        want[0] += np.radians(deg)
        np.testing.assert_allclose(q, want, atol=1e-9)
