"""The simulated Touch: workspace size, the inkwell origin, the inverse against the URDF and the
docked reading, forward/inverse consistency (a guard)."""
import numpy as np
import pytest

from hapticalign.sim_devices.physical import PUBLISHED_WORKSPACE_MM, TouchKinematics
from support.touch_urdf import DOCKED_READING_MM, gimbal_centre_D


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



def test_inverse_moves_the_urdf_arm_by_the_displacement_asked_for_from_the_docked_reading():
    """Outside references only: OpenHaptics' docked reading, and the URDF's links and limits. The
    inverse of the docked pose gives arm joints within the URDF's limits; the inverse of that
    reading moved by a hand-chosen Δ gives joints whose URDF gimbal centre is Δ further on."""
    from scipy.spatial.transform import Rotation

    from hapticalign.core import Pose

    kin = TouchKinematics()
    p0 = DOCKED_READING_MM / 1000
    q0 = kin.inverse(Pose(Rotation.identity(), p0))
    assert q0 is not None
    assert -0.98 <= q0[0] <= 0.98 and 0.0 <= q0[1] <= 1.75 and -0.81 <= q0[2] <= 1.25   # URDF limits
    # the last is the OpenHaptics origin itself; straight up from the dock is out of the elbow's reach
    for d_mm in ([40.0, 0.0, 0.0], [0.0, 0.0, 30.0], [0.0, 30.0, 40.0], [-60.0, 80.0, 45.0], [50.0, 60.0, 90.0], [0.0, 65.51, 88.11]):
        d = np.array(d_mm) / 1000
        q = kin.inverse(Pose(Rotation.identity(), p0 + d))
        assert q is not None, d_mm
        np.testing.assert_allclose(gimbal_centre_D(q) - gimbal_centre_D(q0), d, atol=1e-9)


def test_inverse_of_the_docked_reading_turned_about_the_waist_axis_turns_only_the_waist():
    """Physics: the waist is the URDF's vertical joint (OpenHaptics +y up), through the URDF base's
    origin. The docked reading (0, -65.51, -88.11) mm, pen axes along {D}'s, turned by θ about that
    vertical line (found from the URDF chain at the docked joints) is reached by the docked joints
    with θ more waist and every other joint unchanged."""
    from scipy.spatial.transform import Rotation

    from hapticalign.core import Pose

    kin = TouchKinematics()
    p0 = DOCKED_READING_MM / 1000
    q0 = kin.inverse(Pose(Rotation.identity(), p0))
    axis_point = p0 - gimbal_centre_D(q0)                       # the URDF base origin in {D}
    for deg in (-30.0, 15.0, 40.0):
        turn = Rotation.from_euler("y", deg, degrees=True)
        q = kin.inverse(Pose(turn, axis_point + turn.apply(p0 - axis_point)))
        assert q is not None, deg
        want = q0.copy()
        want[0] += np.radians(deg)
        np.testing.assert_allclose(q, want, atol=1e-9)
