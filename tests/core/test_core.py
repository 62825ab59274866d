"""Core types: pose algebra against matrices, validation errors that name the press and field."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hapticalign.core import Pose, check_presses, press_from_json, pose_error
from hapticalign.errors import HapticAlignError, InputError


def random_pose(rng):
    return Pose(Rotation.random(random_state=rng), rng.normal(size=3))


def test_compose_inverse_and_apply_match_matrices():
    rng = np.random.default_rng(0)
    a, b = random_pose(rng), random_pose(rng)
    np.testing.assert_allclose((a @ b).as_matrix(), a.as_matrix() @ b.as_matrix(), atol=1e-12)
    np.testing.assert_allclose((a @ a.inverse()).as_matrix(), np.eye(4), atol=1e-12)
    p = rng.normal(size=(5, 3))
    homog = np.c_[p, np.ones(5)] @ a.as_matrix().T
    np.testing.assert_allclose(a.apply(p), homog[:, :3], atol=1e-12)


def test_pose_error_geodesic_angle():
    truth = Pose.identity()
    est = Pose(Rotation.from_euler("z", 2.0, degrees=True), [0.001, 0, 0])
    dpos, angle = pose_error(est, truth)
    assert angle == pytest.approx(2.0)
    np.testing.assert_allclose(dpos, [0.001, 0, 0])


GOOD = {
    "hmd_position": [0, 0, 0],
    "fingertip_position": [0.4, 0, -0.3],
    "pen_position": [0.0, 0.05, 0.02],
    "pen_orientation": [0, 0, 0, 1],
}


@pytest.mark.parametrize(
    "field,value,needle",
    [
        ("hmd_position", [0, float("nan"), 0], "hmd_position: contains NaN"),
        ("fingertip_position", [0, 0], "fingertip_position: expected 3 numbers"),
        ("fingertip_position", [400.0, 0, -300.0], "absurd"),
        ("pen_position", "abc", "pen_position"),
        ("pen_orientation", [0, 0, 0, 0], "norm 0 is not 1"),
        ("pen_orientation", [0, 0, 0, 2], "norm 2 is not 1"),
        ("pen_orientation", [0, 0, 1], "expected 4 numbers"),
        ("pen_orientation", [0, 0, 0, float("inf")], "NaN or inf"),
        ("hmd_position", ["0.1", 0, 0], "expected 3 numbers"),
        ("hmd_position", [True, 0, 0], "expected 3 numbers"),
        ("pen_orientation", [0, 0, 0, True], "expected 4 numbers"),
    ],
)
def test_bad_press_fields_name_press_and_field(field, value, needle):
    obj = dict(GOOD, **{field: value})
    with pytest.raises(InputError) as info:
        press_from_json(obj, 3)
    msg = str(info.value)
    assert msg.startswith(f"press 3.{field}") and needle in msg


def test_missing_field_and_non_object():
    obj = dict(GOOD)
    del obj["pen_orientation"]
    with pytest.raises(InputError, match="press 1: missing field.*pen_orientation"):
        press_from_json(obj, 1)
    with pytest.raises(InputError, match="press 0: expected an object"):
        press_from_json([1, 2], 0)


def test_too_few_presses():
    presses = [press_from_json(GOOD, i) for i in range(5)]
    with pytest.raises(InputError, match="too few presses: 5 given, at least 6"):
        check_presses(presses)
    check_presses(presses + [press_from_json(GOOD, 5)])


def test_error_tree_is_one_tree():
    assert issubclass(InputError, HapticAlignError) and issubclass(InputError, ValueError)
