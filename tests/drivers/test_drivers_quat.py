"""The decoded state's quaternion: scipy's, from its own orientation, as Python floats."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hapticalign.core import Pose
from hapticalign.drivers import decoded_state as ds
from hapticalign.drivers import protocol as p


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
    t = ds.DecodedStylusState(1, 2, np.zeros(3), other, rotation_cm=frame.rotation_cm)
    assert t.quat_xyzw == pytest.approx(tuple(other.as_quat().tolist()), abs=0)


def test_fill_quats_gives_each_state_its_own_scipy_quaternion_in_one_call():
    rots = Rotation.random(50, random_state=3)
    states = [p.decode_frame(p.encode_frame(p.frame_from_pose(k, k, Pose(r, [0.0, 0.01, 0.0])))).to_state(k)
              for k, r in enumerate(rots)]
    given = ds.DecodedStylusState(1, 2, np.zeros(3), Rotation.from_euler("x", 30, degrees=True))
    ds.fill_quats(states + [given, "not a state"])
    for s in states:
        assert "_quat" in s.__dict__                       # filled by the batch
        assert s.quat_xyzw == tuple(s.orientation.as_quat().tolist())
    assert "_quat" not in given.__dict__                   # an orientation given: left to its own
    assert given.quat_xyzw == tuple(given.orientation.as_quat().tolist())


@pytest.mark.parametrize("rotation_cm, want", [
    ((1, 0, 0, 0, 1, 0, 0, 0, 1), (0.0, 0.0, 0.0, 1.0)),
    ((0, 1, 0, -1, 0, 0, 0, 0, 1), (0.0, 0.0, 0.5 ** 0.5, 0.5 ** 0.5)),    # 90 deg about +z (columns: x->+y)
    ((0, 0, -1, 0, 1, 0, 1, 0, 0), (0.0, 0.5 ** 0.5, 0.0, 0.5 ** 0.5)),    # 90 deg about +y (x->-z)
    ((1, 0, 0, 0, -1, 0, 0, 0, -1), (1.0, 0.0, 0.0, 0.0)),                 # 180 deg about +x
])
def test_a_hand_worked_wire_matrix_gives_this_quaternion_alone_and_in_a_batch(rotation_cm, want):
    frame = p.decode_frame(p.encode_frame(p.Frame(1, 2, (0.0, 0.0, 0.0), rotation_cm)))
    alone, batched = frame.to_state(0), frame.to_state(0)
    ds.fill_quats([batched])
    for q in (alone.quat_xyzw, batched.quat_xyzw):
        sign = 1.0 if np.dot(q, want) >= 0 else -1.0        # q and -q are the same rotation
        assert np.allclose(sign * np.array(q), want, atol=1e-7), (q, want)
