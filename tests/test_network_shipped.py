"""The shipped models: card beside each .onnx, sha256 matching, small, loadable without torch,
and reachable as `hapticalign estimate --method network [--model PATH]`."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hapticalign.models.network.runtime import DEFAULT_MODEL, SHIPPED_DIR

import hashlib

SHIPPED = sorted(SHIPPED_DIR.glob("*.onnx"))


def test_the_default_and_the_paper_recipe_are_shipped():
    names = {p.stem for p in SHIPPED}
    assert DEFAULT_MODEL.exists(), DEFAULT_MODEL
    assert "paper" in names and DEFAULT_MODEL.stem in names


@pytest.mark.parametrize("onnx", SHIPPED, ids=lambda p: p.name)
def test_card_matches_the_shipped_file(onnx):
    card = json.loads(onnx.with_suffix(".json").read_text())
    assert card["sha256"] == hashlib.sha256(onnx.read_bytes()).hexdigest()
    assert card["file"] == onnx.name and card["size_bytes"] == onnx.stat().st_size
    assert onnx.stat().st_size < 10 * 1024 * 1024
    for key in ("recipe", "data", "seed", "epochs", "train_time_s", "input", "output", "training", "model_args"):
        assert card.get(key) is not None, key
    assert card["input"]["shape"] == ["batch", 10, 13]
    assert card["onnx"]["parity_max_abs_1000"] < 1e-5


def test_estimate_command_uses_the_shipped_default_without_torch():
    from network_fixtures import random_session

    presses, truth = random_session(np.random.default_rng(2), 8, noise_m=0.002)
    rows = []
    for p in presses:  # world positions in OpenXR axes, as a headset sends them: internal (f, l, u) -> (-l, u, -f)
        d = p.to_json()
        for k in ("hmd_position", "fingertip_position"):
            f, l, u = d[k]
            d[k] = [-l, u, -f]
        rows.append(d)
    line = json.dumps({"id": "s1", "presses": rows})
    code = ("import sys; sys.argv = ['hapticalign', 'estimate', '--method', 'network', '--world', 'openxr'];"
            "from hapticalign.cli import main; rc = main(); assert 'torch' not in sys.modules, 'torch imported'; sys.exit(rc)")
    out = subprocess.run([sys.executable, "-c", code], input=line + "\n", capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout.strip().splitlines()[0])
    assert res["method"] == "network" and res["model"] == DEFAULT_MODEL.name and len(res["position"]) == 3
    # the pose it prints is the true one, in the OpenXR world the presses came in: positions through
    # the axis map written here (internal = (-z, -x, y) of OpenXR), the limit 3x the card's desk RMSE
    claim_mm = json.loads(DEFAULT_MODEL.with_suffix(".json").read_text())["scoreboard"]["desk"]["distance_rmse_mm"]
    x, y, z = res["position"]
    err_mm = np.linalg.norm(np.array([-z, -x, y]) - truth.translation) * 1e3
    assert err_mm < 3 * claim_mm, (err_mm, claim_mm)
    other = SHIPPED_DIR / "paper.onnx"
    out = subprocess.run([sys.executable, "-m", "hapticalign", "estimate", "--method", "network", "--world", "openxr",
                          "--model", str(other)], input=line + "\n", capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["model"] == "paper.onnx"


class ScriptedClock:
    """A perf_counter whose timed intervals are given: calls alternate start / end, and each end is
    its start plus the next scripted duration (s). The bench's figures are then known by hand."""

    def __init__(self, durations_s):
        self.t, self.durations, self.calls = 100.0, list(durations_s), 0

    def perf_counter(self):
        self.calls += 1
        if self.calls % 2 == 0:
            self.t += self.durations.pop(0)
        return self.t


def test_latency_bench_reports_the_percentiles_and_rates_of_what_it_timed(monkeypatch):
    from types import SimpleNamespace

    from hapticalign.bench import latency

    # 20 repeats: estimate() takes 1, 2, ..., 20 ms, each onnxruntime run 0.5 ms (interleaved, as timed);
    # then 2 batch repeats: the batched run 2 s and 4 s, the end-to-end batch 1 s and 3 s
    script = [x for k in range(1, 21) for x in (k * 1e-3, 0.5e-3)] + [2.0, 1.0, 4.0, 3.0]
    clock = ScriptedClock(script)
    monkeypatch.setattr(latency, "time", SimpleNamespace(perf_counter=clock.perf_counter))
    r = latency.run_benchmark(repeats=20, batch=256, threads=2, batch_repeats=2)
    assert not clock.durations and clock.calls == 2 * len(script)      # every timed call, and nothing else
    assert r["threads"] == 2 and r["batch"] == 256 and r["batch_repeats"] == 2
    # numpy's default (linear) percentiles of 1..20 ms, worked by hand: rank (n - 1) q / 100
    est = r["single_session_estimate"]
    assert est["p50_ms"] == pytest.approx(10.5) and est["p90_ms"] == pytest.approx(18.1)
    assert est["p99_ms"] == pytest.approx(19.81)
    assert r["single_onnxruntime_run"] == pytest.approx({"p50_ms": 0.5, "p90_ms": 0.5, "p99_ms": 0.5})
    assert r["batched_onnxruntime_sessions_per_s"] == pytest.approx(256 / 3.0)    # median of 2 s and 4 s
    assert r["batched_end_to_end_sessions_per_s"] == pytest.approx(256 / 2.0)     # median of 1 s and 3 s
    text = latency.format_result(r)
    assert "2 thread(s)" in text and "p50 10.500 ms" in text and "p99 19.810 ms" in text


# Protocols as the cards' scoreboard ran them (hapticalign bench accuracy): here with other seeds
# and 60 sessions each, so the RMSE has ~10 % sampling spread; 1.25x the claim allows for that.
SAMPLING_MARGIN = 1.25


@pytest.mark.parametrize("protocol", ["paper", "desk"])
@pytest.mark.parametrize("onnx", SHIPPED, ids=lambda p: p.name)
def test_each_shipped_model_is_as_accurate_against_the_truth_as_its_card_claims(onnx, protocol):
    from hapticalign.bench.accuracy import simulate
    from hapticalign.models.estimators import get_estimator

    board = json.loads(onnx.with_suffix(".json").read_text())["scoreboard"]
    if board.get("noise_profile") != "field":
        # the card's figures were measured on the simulator before issue 19 (legacy noise, {D} at
        # the inkwell); the model is not retrained for today's (docs/network.md), so no claim holds
        pytest.skip("the card's scoreboard predates the field noise profile (docs/network.md): retrain, then rerun bench accuracy")
    claim = board[protocol]
    est = get_estimator("network", model=str(onnx))
    dist, geo = [], []
    for s in simulate(protocol, np.random.default_rng([20, 99]), 60):
        e = est.estimate(s.presses)
        dist.append(np.linalg.norm(e.pose.translation - s.truth.translation) * 1e3)
        geo.append(np.degrees((e.pose.rotation * s.truth.rotation.inv()).magnitude()))
    rmse_mm, rmse_deg = np.sqrt(np.mean(np.square(dist))), np.sqrt(np.mean(np.square(geo)))
    assert rmse_mm <= SAMPLING_MARGIN * claim["distance_rmse_mm"], (rmse_mm, claim["distance_rmse_mm"])
    assert rmse_deg <= SAMPLING_MARGIN * claim["geodesic_rmse_deg"], (rmse_deg, claim["geodesic_rmse_deg"])
