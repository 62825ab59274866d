"""The 10 × 13 input builder: order, padding, scale, quaternion hemisphere, the 3.2 cm rule."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hapticalign.core import Press
from hapticalign.errors import InputError
from hapticalign.models.network import inputs

from support.network import random_session


def test_scale_is_the_papers():
    assert round(inputs.POSITION_SCALE, 3) == 4.640
    assert inputs.POSITION_SCALE * 0.431 == pytest.approx(2.0)


@pytest.mark.parametrize("n", [6, 7, 8, 9])
def test_rows_in_order_then_zero_padding(n):
    presses, _ = random_session(np.random.default_rng(n), n)
    x = inputs.build_input(presses)
    assert x.shape == (10, 13) and x.dtype == np.float32
    # the paper's Figure 3: each 1 × 13 row is the HMD position (3), the fingertip (3), then the pen's
    # position (3) and quaternion (4); positions × 2 / 0.431 m (the 431 mm workspace onto ±1, §2.4)
    s = 2.0 / 0.431
    for i, p in enumerate(presses):
        np.testing.assert_allclose(x[i, 0:3], p.hmd_position * s, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(x[i, 3:6], p.fingertip_position * s, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(x[i, 6:9], p.pen_position * s, rtol=1e-6, atol=1e-6)
        q = p.pen_orientation.as_quat()
        q = q if q[3] >= 0 else -q
        np.testing.assert_allclose(x[i, 9:13], q, atol=1e-6)
    assert np.all(x[n:] == 0)  # at least one zero row, always
    assert np.all(np.abs(x[:n]).sum(-1) > 0)


def test_quaternion_sign_does_not_change_the_input():
    presses, _ = random_session(np.random.default_rng(3), 6)
    flipped = [Press(p.hmd_position, p.fingertip_position, p.pen_position, Rotation.from_quat(-p.pen_orientation.as_quat()))
               for p in presses]
    np.testing.assert_array_equal(inputs.build_input(presses), inputs.build_input(flipped))
    assert np.all(inputs.build_input(presses)[:6, 12] >= 0)


@pytest.mark.parametrize("n, word", [(5, "too few"), (10, "too many")])
def test_press_count_outside_6_to_9_is_refused(n, word):
    presses, _ = random_session(np.random.default_rng(0), n)
    with pytest.raises(InputError, match=word):
        inputs.build_input(presses)


def test_pad_zeroes_rows_past_count():
    r = np.ones((2, 9, 13))
    x = inputs.pad(r, np.array([6, 9]))
    assert np.all(x[0, 6:] == 0) and np.all(x[0, :6] == 1)
    assert np.all(x[1, 9:] == 0) and np.all(x[1, :9] == 1)


def test_separation_rule_threshold():
    f = np.array([[0, 0, 0], [0.033, 0, 0], [0, 0.05, 0]])
    assert inputs.fingertips_separated(f)
    f[1, 0] = 0.031
    assert not inputs.fingertips_separated(f)


def test_select_separated_keeps_only_sets_more_than_3p2cm_apart():
    rng = np.random.default_rng(1)
    # A dense stream: neighbours 5 mm apart, so most random pairs violate the rule locally.
    t = np.linspace(0, 1, 2000)
    stream = np.stack([0.2 * np.cos(6 * t), 0.15 * np.sin(9 * t), 0.05 * t], -1)
    counts = rng.integers(6, 10, size=500)
    idx = inputs.select_separated(rng, stream, counts)
    assert idx.shape == (500, 9)
    for b in range(500):
        sel = idx[b][idx[b] >= 0]
        assert len(sel) == counts[b] and len(set(sel.tolist())) == counts[b]
        assert np.all(idx[b][counts[b]:] == -1)
        assert inputs.fingertips_separated(stream[sel])


def test_select_separated_names_a_too_small_collection():
    stream = np.random.default_rng(0).normal(scale=0.003, size=(500, 3))
    with pytest.raises(InputError, match="3.2 cm"):
        inputs.select_separated(np.random.default_rng(0), stream, np.array([6]))


def test_inputs_never_imports_torch():
    import subprocess, sys

    code = "import sys, hapticalign.models.network.inputs, hapticalign.models.network.runtime; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "False"
