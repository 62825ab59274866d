"""Collect mode: live recording from a pty Touch + zenoh headset; simulated collections through the same
recorder; the MCAP source gives the dataset builder the same training set as the simulator; a tiny
model trained from recorded collections end to end."""
import json
import time
import uuid

import numpy as np
import pytest
import zenoh

from hapticalign import cli
from hapticalign.collect.live import Collector
from hapticalign.collect.simulated import simulate_recordings
from hapticalign.daemon.wire.config import load_config
from hapticalign.daemon.replay.session import load_session
from hapticalign.zenoh_config import build_config, loopback_endpoint
from hapticalign.errors import RecordingError
from hapticalign.models.estimators import get_estimator
from hapticalign.models.network import dataset
from hapticalign.models.network.mcap_source import McapSource, read_collection
from hapticalign.sim_devices import xr as simxr
from hapticalign.sim_devices import training_data
from hapticalign.sim_devices.physical import NoiseProfile, Scenario
from hapticalign.sim_devices.timeline import Timeline, TimelineScenario
from hapticalign.sim_devices.touch import SimTouch
from support.wait import until

pytestmark = pytest.mark.timeout(120)


def test_collect_records_stylus_xr_and_ground_truth_from_live_devices(tmp_path):
    sc = Scenario(3, n_presses=6, noise=NoiseProfile.low(), move_s=(0.5, 0.8))
    ep, link = loopback_endpoint(), tmp_path / "touch"
    cfg = load_config(environ={}, flags={"station": "c" + uuid.uuid4().hex[:6], "device": {"url": str(link)},
                                         "zenoh": {"listen": [ep]}})
    # One timeline for both devices, released once both run: the pairing check below needs the
    # stylus and the hand to see the same instant however long the startup takes under load.
    timeline = Timeline(sc.duration_s)
    view = TimelineScenario(sc, timeline, 0)
    touch = SimTouch(view, rate_hz=500, link=str(link), loop=True).start()
    view.origin_ns = touch.started_ns
    path = tmp_path / "collect.mcap"
    col = Collector(cfg, path).start()
    xs = zenoh.open(build_config(connect=[ep]))
    head = simxr.SimHeadset(sc, xs, prefix=cfg.prefix, seed=1, timeline=timeline)
    gt = xs.declare_publisher(f"{cfg.prefix}/xr/ground_truth", encoding="application/json")
    try:
        head.start()
        # the reader process starts in seconds on a busy box: the 3 s below count from its first state
        until(lambda: col.counts["stylus"] > 0, 30, "the collector's first stylus state")
        timeline.release()
        for _ in range(6):
            gt.put(json.dumps(simxr.pose_message(sc.truth, t_ns=time.monotonic_ns() + head.source_offset_ns, convention="openxr")))
            xs.put(f"{cfg.prefix}/xr/fingertip", b"{not json")  # refused, counted, not recorded
            time.sleep(0.5)
    finally:
        head.stop()
        gt.undeclare()
        xs.close()
        col.stop()
        touch.stop()
    assert col.counts["stylus"] > 300 and col.counts["hmd"] > 50 and col.counts["fingertip"] > 30
    assert col.counts["ground_truth"] >= 4 and col.counts["malformed"] >= 4, col.counts  # the first may beat the route
    c = read_collection(path)
    assert len(c) > 30 and c.tracked.any()
    # the QR label as published (openxr on the wire) comes back as the truth in internal {W}
    assert np.allclose(c.truth_qr.translation, sc.truth.translation, atol=1e-9)
    # rows pair each fingertip with the stylus and HMD of the same instant: the fingertip lies near T_W_D·p
    tip_D = c.truth_qr.inverse().apply(c.fingertip_W[c.tracked])
    assert np.median(np.linalg.norm(tip_D - c.pen_position_D[c.tracked], axis=1)) < 0.05
    with pytest.raises(RecordingError, match="collect-mode recording"):
        load_session(path)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    d = tmp_path_factory.mktemp("collect")
    paths = simulate_recordings(d / "rec", 6, seed=4, duration_s=20.0)
    return d, paths


def test_simulated_recordings_give_the_simulators_training_set(recorded):
    d, paths = recorded
    assert len(paths) == 6 and all(p.stat().st_size > 0 for p in paths)
    kw = dict(seed=2, split="group", label="qr")
    from_sim = dataset.build(training_data.SimulatorSource(profile="desk", groups=6, seed=4, duration_s=20.0), 150, **kw)
    from_rec = dataset.build(McapSource.from_path(d / "rec"), 150, **kw)
    for k in dataset.REQUIRED:
        assert from_rec[k].shape == from_sim[k].shape, k
        assert np.allclose(from_rec[k], from_sim[k], atol=1e-6), k


def test_dataset_build_cli_reads_recordings(recorded, capsys):
    d, _ = recorded
    out = d / "from_cli.npz"
    rc = cli.main(["dataset", "build", "--recordings", str(d / "rec"), "--samples-per-group", "50", "--out", str(out),
                   "--no-progress"])
    assert rc == 0
    ds = dataset.load_dataset(out)
    assert len(ds["counts"]) == 300 and ds["meta"]["source"] == "recordings"


def test_tiny_model_trained_from_recorded_collections(recorded):
    from hapticalign.models.network.export import export
    from hapticalign.models.network.train import TrainConfig, train

    d, _ = recorded
    ds = dataset.build(McapSource.from_path(d / "rec"), 300, seed=1, split="group", label="qr")
    data = dataset.save_dataset(ds, d / "recorded.npz")
    cfg = TrainConfig(recipe="refine", data=str(data), out=str(d / "run"), epochs=3, batch_size=64, lr=2e-3,
                      warmup_steps=10, seed=3, threads=1, progress=False, shared=(16, 32, 64), head=(64, 32))
    ckpt = train(cfg)
    losses = [h["train_loss"] for h in ckpt["history"]]
    assert len(losses) == 3 and losses[-1] < losses[0], losses
    onnx_path = d / "recorded.onnx"
    export(d / "run", onnx_path)
    est = get_estimator("network", model=str(onnx_path))
    # the trained model estimates a held-out recorded configuration from 8 of its samples
    col = read_collection(McapSource.from_path(d / "rec").paths[int(ds["group"][ds["test"]][0])])
    from hapticalign.core import Press
    from scipy.spatial.transform import Rotation

    rows = np.flatnonzero(col.tracked)[:: max(1, int(col.tracked.sum()) // 8)][:8]
    presses = [Press(col.hmd_W[i], col.fingertip_W[i], col.pen_position_D[i], Rotation.from_quat(col.pen_quat_D[i])) for i in rows]
    e = est.estimate(presses)
    # against the ground truth the collection recorded (the refine recipe starts from its pre-fit)
    err_mm = np.linalg.norm(e.pose.translation - col.truth.translation) * 1e3
    assert err_mm < 50, err_mm
