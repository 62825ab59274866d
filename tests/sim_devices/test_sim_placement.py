"""Device placements: the paper's 74 biases and the desk profile."""
import numpy as np
import pytest

from hapticalign.errors import InputError
from hapticalign.sim_devices.physical import PAPER_BIASES, paper_base_placement, sample_placement
from hapticalign.sim_devices.physical.placement import R_W_D_FACING_USER


def test_paper_biases_are_74_distinct_rows_on_the_stated_grid():
    b = np.asarray(PAPER_BIASES)
    assert b.shape == (74, 3)
    assert len(np.unique(b.round(9), axis=0)) == 74
    # internal axes: forward (paper z) and left (−paper x) in −0.2…0.2, up (paper y) in 0…0.2
    assert b[:, 0].min() == pytest.approx(-0.2) and b[:, 0].max() == pytest.approx(0.2)
    assert b[:, 1].min() == pytest.approx(-0.2) and b[:, 1].max() == pytest.approx(0.2)
    assert b[:, 2].min() == pytest.approx(0.0) and b[:, 2].max() == pytest.approx(0.2)
    assert np.allclose(b / 0.1, np.round(b / 0.1))


def test_paper_placement_is_the_base_shifted_by_the_chosen_bias():
    base = paper_base_placement()
    for k in (0, 37, 73):
        p = sample_placement(np.random.default_rng(0), "paper", bias_index=k)
        assert np.allclose(p.translation, base.translation + PAPER_BIASES[k])
        assert (p.rotation.inv() * base.rotation).magnitude() < 1e-12
    with pytest.raises(InputError, match="bias_index"):
        sample_placement(np.random.default_rng(0), "paper", bias_index=74)


def test_desk_placements_yaw_within_30_deg_and_tilt_1_to_2_deg():
    rng = np.random.default_rng(2)
    yaws, tilts = [], []
    for _ in range(300):
        p = sample_placement(rng, "desk")
        up_D = p.rotation.apply([0.0, 1.0, 0.0])  # {D}'s y is up
        tilts.append(np.degrees(np.arccos(np.clip(up_D[2], -1, 1))))
        rel = R_W_D_FACING_USER.inv() * p.rotation
        toward_user = p.rotation.apply([0.0, 0.0, 1.0])
        yaws.append(np.degrees(np.arctan2(-toward_user[1], -toward_user[0])))
        assert p.translation[0] > 0.2  # in front of the user
        assert rel.magnitude() < np.radians(33)
    assert 0.9 < min(tilts) and max(tilts) < 2.1
    assert max(np.abs(yaws)) < 30.2 and max(np.abs(yaws)) > 20  # spans the range


def test_unknown_profile_is_an_input_error():
    with pytest.raises(InputError, match="profile"):
        sample_placement(np.random.default_rng(0), "moon")
