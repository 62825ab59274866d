"""The decoded state's quaternion without scipy equals scipy's, float for float."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hapticalign.core import Pose
from hapticalign.drivers import protocol as p


def _wire_cm(rot: Rotation) -> tuple:
    # through float32 as on the wire: orthonormal only to ~1e-7, as a real device sends it
    return tuple(rot.as_matrix().astype(np.float32).astype(float).reshape(-1, order="F").tolist())


def _rotations(n: int):
    rng = np.random.default_rng(11)
    yield from Rotation.random(n, random_state=rng)
    # every branch of the algorithm and its ties: identity, half turns, quarter turns about each axis
    for axis in "xyz":
        for deg in (0, 90, 180, -90, 179.999, 120):
            yield Rotation.from_euler(axis, deg, degrees=True)
    yield Rotation.from_rotvec([np.pi, 0, 0])
    yield Rotation.from_rotvec(np.pi / np.sqrt(3) * np.ones(3))


def test_quat_from_rotation_cm_is_scipys_as_quat_exactly():
    for rot in _rotations(5000):
        cm = _wire_cm(rot)
        ref = Rotation.from_matrix(np.array(cm).reshape(3, 3, order="F"), assume_valid=True).as_quat()
        assert p.quat_from_rotation_cm(cm) == tuple(ref.tolist())


def test_decoded_state_quat_matches_its_orientation_and_follows_a_given_one():
    rot = Rotation.from_euler("zyx", [40, -20, 10], degrees=True)
    frame = p.decode_frame(p.encode_frame(p.frame_from_pose(7, 1000, Pose(rot, [0.01, 0.0, -0.02]))))
    s = frame.to_state(5)
    q = s.quat_xyzw
    assert all(type(v) is float for v in q)
    assert q == tuple(s.orientation.as_quat().tolist())
    assert np.allclose(np.abs(np.dot(q, rot.as_quat())), 1.0, atol=1e-6)
    # an interpolated state carries its own orientation beside a neighbour's wire matrix: that one wins
    other = Rotation.from_euler("x", 30, degrees=True)
    t = p.DecodedStylusState(1, 2, np.zeros(3), other, rotation_cm=frame.rotation_cm)
    assert t.quat_xyzw == pytest.approx(tuple(other.as_quat().tolist()), abs=0)
