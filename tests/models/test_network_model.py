"""The torch model and its ONNX export: architecture, permutation invariance, parity; recipe codecs."""
import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from hapticalign.models.network import canonical, inputs, recipes
from hapticalign.models.network.export import export_onnx, parity
from hapticalign.models.network.model import ModelArgs, PoseNet, count_parameters

from support.network import random_session


def padded_batch(rng, b):
    x = rng.normal(size=(b, 10, 13)).astype(np.float32)
    counts = rng.integers(6, 10, size=b)
    return x * (np.arange(10) < counts[:, None])[..., None], counts


def test_paper_architecture_layer_sizes():
    m = PoseNet(ModelArgs())
    lin = [l for l in m.modules() if isinstance(l, torch.nn.Linear)]
    assert [(l.in_features, l.out_features) for l in lin] == [
        (13, 64), (64, 128), (128, 256), (256, 1024), (1024, 512), (512, 128), (128, 32), (32, 7)]
    assert count_parameters(m) == sum(l.in_features * l.out_features + l.out_features for l in lin)


@pytest.mark.parametrize("masked", [False, True])
def test_shuffled_rows_give_the_same_output(masked):
    torch.manual_seed(0)
    m = PoseNet(ModelArgs(masked_pool=masked, n_out=9 if masked else 7)).eval()
    rng = np.random.default_rng(0)
    x, counts = padded_batch(rng, 64)
    xs = x.copy()
    for b in range(64):
        xs[b] = x[b][rng.permutation(10)]  # padding rows move too
    with torch.no_grad():
        a, s = m(torch.from_numpy(x)).numpy(), m(torch.from_numpy(xs)).numpy()
    assert np.max(np.abs(a - s)) < 1e-5
    assert np.max(np.abs(a)) > 1e-3  # not a constant output


def test_masked_pool_is_a_function_of_the_set_of_real_rows():
    # A duplicate of a real row put into a padding slot leaves the set of real rows unchanged, so
    # the masked variant's output must not move.
    torch.manual_seed(1)
    x, _ = padded_batch(np.random.default_rng(1), 8)
    x[:, 6:] = 0
    dup = x.copy()
    dup[:, 6] = x[:, 0]
    m = PoseNet(ModelArgs(masked_pool=True, n_out=9)).eval()
    with torch.no_grad():
        assert np.max(np.abs(m(torch.from_numpy(x)).numpy() - m(torch.from_numpy(dup)).numpy())) < 1e-5


@pytest.mark.parametrize("masked, n_out", [(False, 7), (True, 9)])
def test_onnx_matches_torch_on_1000_random_inputs(tmp_path, masked, n_out):
    torch.manual_seed(2)
    m = PoseNet(ModelArgs(masked_pool=masked, n_out=n_out)).eval()
    path = export_onnx(m, tmp_path / "m.onnx")
    assert parity(m, path, n=1000) < 1e-5
    import onnxruntime as ort

    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    for b in (1, 7, 1000):  # dynamic batch axis
        x, _ = padded_batch(np.random.default_rng(b), b)
        assert sess.run(None, {"presses": x})[0].shape == (b, n_out)
    # permutation invariance survives the export
    x, _ = padded_batch(np.random.default_rng(5), 100)
    xs = x[:, np.random.default_rng(6).permutation(10)]
    assert np.max(np.abs(sess.run(None, {"presses": x})[0] - sess.run(None, {"presses": xs})[0])) < 1e-5


def session_arrays(rng, b, noise_m=0.0):
    cols = {"hmd": [], "tip": [], "pen": [], "quat": [], "pos": [], "q": []}
    counts = rng.integers(6, 10, size=b)
    for i in range(b):
        presses, base = random_session(rng, 9, noise_m=noise_m)
        h, t, p, q = inputs.press_arrays(presses)
        for k, v in zip(("hmd", "tip", "pen", "quat"), (h, t, p, q)):
            cols[k].append(v)
        cols["pos"].append(base.translation)
        cols["q"].append(base.quat_xyzw)
    return {k: np.array(v) for k, v in cols.items()}, counts


def test_prefit_recovers_the_pose_from_noise_free_presses():
    arr, counts = session_arrays(np.random.default_rng(3), 20)
    r, t, o, _ = canonical.prefit(arr["tip"], arr["pen"], arr["quat"], counts)
    np.testing.assert_allclose(t, arr["pos"], atol=1e-6)
    ang = np.degrees((Rotation.from_quat(arr["q"]).inv() * Rotation.from_matrix(r)).magnitude())
    assert np.max(ang) < 1e-4


@pytest.mark.parametrize("recipe", recipes.RECIPES)
def test_target_then_decode_gives_back_the_truth(recipe):
    arr, counts = session_arrays(np.random.default_rng(4), 16, noise_m=0.01)
    enc = recipes.encode(recipe, arr["hmd"], arr["tip"], arr["pen"], arr["quat"], counts)
    assert enc.x.shape == (16, 10, 13) and np.all(enc.x[np.arange(10) >= counts[:, None]] == 0)
    y = recipes.target(recipe, enc, arr["pos"], arr["q"])
    assert y.shape == (16, recipes.output_size(recipe))
    pos, rot = recipes.decode(recipe, enc, y)
    np.testing.assert_allclose(pos, arr["pos"], atol=1e-5)
    assert np.max(np.degrees((Rotation.from_quat(arr["q"]).inv() * rot).magnitude())) < 1e-3


def test_decode_of_hand_worked_outputs():
    """decode against numbers worked by hand, not through ``target`` (its inverse)."""
    # paper: (position × 2/0.431 — the Touch's 431 mm width spans ±1 —, quaternion x, y, z, w)
    s = 2.0 / 0.431
    y = np.array([[0.2 * s, -0.1 * s, 0.7 * s, 0.0, 0.0, np.sin(np.radians(15)), np.cos(np.radians(15))]])
    pos, rot = recipes.decode("paper", recipes.Encoded(np.zeros((1, 10, 13), np.float32)), y)
    np.testing.assert_allclose(pos, [[0.2, -0.1, 0.7]], atol=1e-12)
    np.testing.assert_allclose(rot.as_matrix()[0], [[np.sqrt(3) / 2, -0.5, 0], [0.5, np.sqrt(3) / 2, 0], [0, 0, 1]], atol=1e-12)
    # refine: a correction to the pre-fit T_W_D0 (here 90° about z at (1, 2, 3) m) in D0's axes:
    # translation × 50, the 6D rotation (Zhou et al. 2019: the first two columns) minus identity's, × 10.
    # Correction: 1 cm along D0's x, and 30° about z, whose columns are (cos, sin, 0), (-sin, cos, 0).
    enc = recipes.Encoded(np.zeros((1, 10, 13), np.float32), r_W_D0=np.array([[[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]]),
                          t_W_D0=np.array([[1.0, 2.0, 3.0]]))
    c, sn = np.sqrt(3) / 2, 0.5
    y = np.array([[0.01 * 50, 0, 0, (c - 1) * 10, sn * 10, 0, -sn * 10, (c - 1) * 10, 0]])
    pos, rot = recipes.decode("refine", enc, y)
    np.testing.assert_allclose(pos, [[1.0, 2.01, 3.0]], atol=1e-12)          # D0's x is W's y
    assert np.degrees(rot[0].magnitude()) == pytest.approx(120.0) and np.allclose(rot[0].as_rotvec()[:2], 0)
    # a zero output is the pre-fit itself
    pos, rot = recipes.decode("hybrid", enc, np.zeros((1, 9)))
    np.testing.assert_allclose(pos, [[1.0, 2.0, 3.0]])
    np.testing.assert_allclose(rot.as_matrix(), enc.r_W_D0, atol=1e-12)


def test_refine_input_does_not_depend_on_where_the_device_stands():
    rng = np.random.default_rng(5)
    arr, counts = session_arrays(rng, 4, noise_m=0.01)
    move = Rotation.from_euler("z", 1.1)
    shift = np.array([0.4, -0.2, 0.1])
    moved = {k: arr[k] for k in arr}
    moved["tip"] = move.apply(arr["tip"].reshape(-1, 3)).reshape(arr["tip"].shape) + shift
    moved["hmd"] = move.apply(arr["hmd"].reshape(-1, 3)).reshape(arr["hmd"].shape) + shift
    a = recipes.encode("refine", arr["hmd"], arr["tip"], arr["pen"], arr["quat"], counts).x
    b = recipes.encode("refine", moved["hmd"], moved["tip"], moved["pen"], moved["quat"], counts).x
    assert np.max(np.abs(a - b)) < 1e-4


def test_gn_fit_is_exact_without_noise_and_resists_a_gross_error():
    arr, counts = session_arrays(np.random.default_rng(7), 30, noise_m=0.0)
    r, t, o, _ = canonical.gn_fit(arr["hmd"], arr["tip"], arr["pen"], arr["quat"], counts)
    np.testing.assert_allclose(t, arr["pos"], atol=1e-6)
    bad = arr["tip"].copy()
    bad[:, 0] += np.array([0.03, 0.0, 0.0])  # one press 3 cm off in every session
    _, t_k, _, _ = canonical.prefit(bad, arr["pen"], arr["quat"], counts)
    _, t_g, _, _ = canonical.gn_fit(arr["hmd"], bad, arr["pen"], arr["quat"], counts)
    err_k = np.linalg.norm(t_k - arr["pos"], axis=1)
    err_g = np.linalg.norm(t_g - arr["pos"], axis=1)
    assert np.median(err_g) < 0.5 * np.median(err_k)
