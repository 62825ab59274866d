"""Tiny end to end: collections → dataset → train (loss falls, resumable) → ONNX → `network` estimator."""
import json

import numpy as np
import pytest

from hapticalign.errors import ConfigError
from hapticalign.models.estimators import get_estimator
from hapticalign.models.network import dataset
from hapticalign.models.network.export import export
from hapticalign.models.network.train import TrainConfig, train
from hapticalign.sim_devices import training_data

from support.network import FixtureSource, random_session


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    d = tmp_path_factory.mktemp("net")
    ds = dataset.build(FixtureSource(groups=6, seed=1), 400, seed=1, split="group", label="true")
    return d, dataset.save_dataset(ds, d / "tiny.npz")


def test_dataset_layout_and_split(tiny_data):
    _, path = tiny_data
    ds = dataset.load_dataset(path)
    assert ds["hmd_W"].shape == (2400, 9, 3) and ds["pen_quat_D"].shape == (2400, 9, 4)
    assert set(np.unique(ds["counts"])) == {6, 7, 8, 9}
    # group split: no configuration on both sides
    assert not set(ds["group"][ds["test"]]) & set(ds["group"][~ds["test"]])
    for b in range(0, 2400, 97):
        n = ds["counts"][b]
        assert np.all(ds["fingertip_W"][b, n:] == 0)
        tips = ds["fingertip_W"][b, :n]
        d = np.linalg.norm(tips[:, None] - tips[None], axis=-1)[np.triu_indices(n, 1)]
        assert np.all(d > 0.032)


@pytest.mark.parametrize("recipe", ["paper", "refine"])
def test_tiny_train_export_estimate(tiny_data, recipe):
    d, path = tiny_data
    cfg = TrainConfig(recipe=recipe, data=str(path), out=str(d / recipe), epochs=4, batch_size=64, lr=2e-3,
                      warmup_steps=20, seed=3, threads=1, progress=False, shared=(16, 32, 64), head=(64, 32))
    ckpt = train(cfg)
    losses = [h["train_loss"] for h in ckpt["history"]]
    # paper regresses the absolute pose from scratch; refine starts from an accurate pre-fit
    assert len(losses) == 4 and losses[-1] < (0.5 if recipe == "paper" else 0.9) * losses[0], losses
    assert ckpt["model_args"]["shared"] == [16, 32, 64]

    # resume: asking for 5 epochs continues from epoch 4, not from scratch
    cfg5 = TrainConfig(**{**cfg.__dict__, "epochs": 5})
    ckpt5 = train(cfg5, resume=True)
    assert [h["epoch"] for h in ckpt5["history"]] == [1, 2, 3, 4, 5]
    assert ckpt5["history"][:4] == ckpt["history"]

    onnx_path = d / f"{recipe}.onnx"
    card = export(d / recipe, onnx_path)
    assert card["onnx"]["parity_max_abs_1000"] < 1e-5
    assert card["recipe"] == recipe and card["epochs"] == 5
    est = get_estimator("network", model=str(onnx_path))
    presses, base = random_session(np.random.default_rng(9), 7, noise_m=0.003)
    e = est.estimate(presses)
    assert e.method == "network"
    # against the true pose: guessing the mean of random_base's placement box (0.3-0.6, -0.3-0.3,
    # -0.4 - -0.2 m, uniform) misses by ~200 mm RMS, so even the tiny from-scratch net must learn
    # (measured 39.8 mm); refine starts from the deterministic pre-fit (measured 2.9 mm)
    err_mm = np.linalg.norm(e.pose.translation - base.translation) * 1e3
    assert err_mm < (100 if recipe == "paper" else 10), err_mm
    assert e.extras["model_sha256"] == card["sha256"]
    # σ is the per-axis RMSE on the held-out groups of the dataset, against its true pose: errors
    # worked out here from the dataset's truth, over every test sample (the card's subset is all of
    # them: fewer than sigma.MAX_SAMPLES)
    ds = dataset.load_dataset(path)
    t = ds["test"]
    pos, rot = est.estimate_batch(ds["hmd_W"][t], ds["fingertip_W"][t], ds["pen_position_D"][t], ds["pen_quat_D"][t], ds["counts"][t])
    from scipy.spatial.transform import Rotation

    rmse_pos = np.sqrt(np.mean((pos - ds["truth_position_W"][t]) ** 2, axis=0))
    dtheta = np.degrees((Rotation.from_quat(ds["truth_quat_W"][t]) * rot.inv()).as_rotvec())
    np.testing.assert_allclose(card["sigma"]["position_m"], rmse_pos, rtol=1e-4)
    np.testing.assert_allclose(card["sigma"]["rotation_deg"], np.sqrt(np.mean(dtheta**2, axis=0)), rtol=1e-4)
    assert card["sigma"]["samples"] == t.sum() and card["sigma"]["groups"] == len(set(ds["group"][t]))
    # what the runtime reports: the card's σ, or more where its pose is off a rigid fit (a tiny net often is)
    if e.extras["off_domain"]:
        assert np.all(e.position_std_m >= card["sigma"]["position_m"]) and np.all(e.rotation_std_deg >= card["sigma"]["rotation_deg"])
    else:
        np.testing.assert_array_equal(e.position_std_m, card["sigma"]["position_m"])
        np.testing.assert_array_equal(e.rotation_std_deg, card["sigma"]["rotation_deg"])
    if recipe == "refine":  # the pre-fit alone is within centimetres; the tiny net must not ruin it
        assert np.linalg.norm(e.pose.translation - base.translation) < 0.05


def test_same_seed_same_run(tiny_data):
    d, path = tiny_data
    runs = []
    for k in range(2):
        cfg = TrainConfig(recipe="paper", data=str(path), out=str(d / f"seed{k}"), epochs=1, batch_size=128,
                          seed=5, threads=1, progress=False, shared=(8, 16), head=(16,))
        runs.append(train(cfg)["history"][0]["train_loss"])
    assert runs[0] == runs[1]


def test_tampered_model_is_refused(tiny_data, tmp_path):
    d, _ = tiny_data
    src = next(d.glob("*.onnx"), None)
    assert src is not None
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(src.read_bytes() + b"\0")
    (tmp_path / "bad.json").write_text(src.with_suffix(".json").read_text())
    with pytest.raises(ConfigError, match="sha256"):
        get_estimator("network", model=str(bad))
    with pytest.raises(ConfigError, match="no model card"):
        (tmp_path / "bad.json").unlink()
        get_estimator("network", model=str(bad))


@pytest.mark.parametrize("profile", ["paper", "desk"])
def test_simulator_collections_build_a_dataset(profile):
    src = training_data.SimulatorSource(profile=profile, groups=2, seed=4, duration_s=15.0)
    ds = dataset.build(src, 50, seed=4, split="group" if profile == "desk" else "random",
                       label="qr" if profile == "paper" else "true", gross_fraction=0.5)
    assert ds["fingertip_W"].shape == (100, 9, 3) and np.all(np.isfinite(ds["fingertip_W"]))  # untracked rows never drawn
    assert ds["meta"]["samples_with_added_gross_errors"] > 20
    if profile == "paper":  # the label is the QR measurement, not the truth; placements are the paper's biases
        assert np.all(np.linalg.norm(ds["label_position_W"] - ds["truth_position_W"], axis=1) > 0)
        from hapticalign.sim_devices.physical import PAPER_BIASES, paper_base_placement

        np.testing.assert_allclose(ds["truth_position_W"][0], paper_base_placement().translation + PAPER_BIASES[0])
    else:
        np.testing.assert_array_equal(ds["label_position_W"], ds["truth_position_W"])


def test_paper_shift_augmentation_is_one_recording_moved_by_each_bias():
    from hapticalign.sim_devices.physical import PAPER_BIASES

    shift = list(training_data.SimulatorSource(profile="paper", groups=3, seed=5, duration_s=10.0).collections())
    (_, a), (_, b), (_, c) = shift
    ok = a.tracked
    np.testing.assert_allclose(b.fingertip_W[ok] - a.fingertip_W[ok], np.broadcast_to(PAPER_BIASES[1] - PAPER_BIASES[0], (ok.sum(), 3)), atol=1e-12)
    np.testing.assert_array_equal(b.hmd_W, a.hmd_W)  # the headset stays; the device moves
    np.testing.assert_array_equal(c.pen_position_D, a.pen_position_D)
    qr_error = [col.truth_qr.translation - col.truth.translation for col in (a, b, c)]
    np.testing.assert_allclose(qr_error[1], qr_error[0], atol=1e-12)  # one QR measurement, as in the paper
    np.testing.assert_allclose(b.truth.translation - a.truth.translation, PAPER_BIASES[1] - PAPER_BIASES[0], atol=1e-12)

    sessions = list(training_data.SimulatorSource(profile="paper", groups=2, seed=5, duration_s=10.0, augmentation="sessions").collections())
    errs = [col.truth_qr.translation - col.truth.translation for _, col in sessions]
    assert np.linalg.norm(errs[1] - errs[0]) > 1e-6  # a QR measurement per placement
    with pytest.raises(ConfigError, match="augmentation"):
        training_data.SimulatorSource(profile="paper", augmentation="mirror")


def test_a_rebuilt_dataset_has_the_fingerprint_of_the_first():
    src = dict(profile="paper", groups=2, seed=6, duration_s=8.0)
    one = dataset.build(training_data.SimulatorSource(**src), 40, seed=6)
    two = dataset.build(training_data.SimulatorSource(**src), 40, seed=6)
    other = dataset.build(training_data.SimulatorSource(**src), 40, seed=7)
    assert one["meta"]["fingerprint"] == two["meta"]["fingerprint"] != other["meta"]["fingerprint"]
    assert one["fingertip_quat_W"].shape == (80, 9, 4)


def test_press_sessions_use_the_named_noise_profile_and_the_papers_placements():
    from hapticalign.errors import InputError
    from hapticalign.sim_devices.physical import PAPER_BIASES, paper_base_placement

    one = dataset.build(training_data.SimulatedPressSource(groups=2, presses=20, seed=3), 10, seed=3, split="group", label="true")
    field = dataset.build(training_data.SimulatedPressSource(groups=2, presses=20, seed=3, noise="field"), 10, seed=3,
                          split="group", label="true")
    legacy = dataset.build(training_data.SimulatedPressSource(groups=2, presses=20, seed=3, noise="legacy"), 10, seed=3,
                           split="group", label="true")
    assert one["meta"]["fingerprint"] == field["meta"]["fingerprint"] != legacy["meta"]["fingerprint"]  # field by default
    with pytest.raises(InputError, match="'wobbly'"):
        training_data.SimulatedPressSource(noise="wobbly")
    # paper: the paper's placement moved by each of its 74 biases in turn (§2.3), the labels the truth
    paper = list(training_data.SimulatedPressSource(groups=3, presses=12, seed=4, profile="paper").collections())
    for g, col in paper:
        np.testing.assert_allclose(col.truth.translation, paper_base_placement().translation + PAPER_BIASES[g], atol=1e-12)


def test_dataset_command_records_the_simulator_it_drew_from(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "p.npz"
    cmd = [sys.executable, "-m", "hapticalign", "dataset", "build", "--source", "presses", "--profile", "desk", "--groups", "5",
           "--presses", "15", "--samples-per-group", "4", "--seed", "1", "--out", str(out), "--no-progress"]
    subprocess.run(cmd, check=True, capture_output=True)
    ds = dataset.load_dataset(out)
    assert ds["meta"]["noise_profile"] == "field" and "OpenHaptics origin" in ds["meta"]["geometry"]
    assert ds["meta"]["split"] == "group" and ds["meta"]["groups"] == 5
    # a group split: every held-out session (a new user at a new placement) is wholly on one side
    assert not set(ds["group"][ds["test"]]) & set(ds["group"][~ds["test"]])
    subprocess.run(cmd[:-3] + ["--noise", "legacy", "--out", str(out), "--no-progress"], check=True, capture_output=True)
    assert dataset.load_dataset(out)["meta"]["noise_profile"] == "legacy"
