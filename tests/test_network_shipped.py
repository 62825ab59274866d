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

    presses, _ = random_session(np.random.default_rng(2), 8, noise_m=0.002)
    from hapticalign.conventions import position_from_internal

    rows = []
    for p in presses:  # world positions in OpenXR axes, as a headset sends them
        d = p.to_json()
        for k in ("hmd_position", "fingertip_position"):
            d[k] = position_from_internal(d[k], "openxr").tolist()
        rows.append(d)
    line = json.dumps({"id": "s1", "presses": rows})
    code = ("import sys; sys.argv = ['hapticalign', 'estimate', '--method', 'network', '--world', 'openxr'];"
            "from hapticalign.cli import main; rc = main(); assert 'torch' not in sys.modules, 'torch imported'; sys.exit(rc)")
    out = subprocess.run([sys.executable, "-c", code], input=line + "\n", capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout.strip().splitlines()[0])
    assert res["method"] == "network" and res["model"] == DEFAULT_MODEL.name and len(res["position"]) == 3
    other = SHIPPED_DIR / "paper.onnx"
    out = subprocess.run([sys.executable, "-m", "hapticalign", "estimate", "--method", "network", "--world", "openxr",
                          "--model", str(other)], input=line + "\n", capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["model"] == "paper.onnx"


def test_latency_bench_times_both_paths_with_the_threads_asked_for():
    from hapticalign.bench.latency import format_result, run_benchmark

    r = run_benchmark(repeats=20, batch=256, threads=2, batch_repeats=2)
    assert r["threads"] == 2 and r["batch"] == 256 and r["batch_repeats"] == 2
    for key in ("single_session_estimate", "single_onnxruntime_run"):
        assert 0 < r[key]["p50_ms"] <= r[key]["p90_ms"] <= r[key]["p99_ms"]
    assert r["batched_onnxruntime_sessions_per_s"] > 0 and r["batched_end_to_end_sessions_per_s"] > 0
    assert "2 thread(s)" in format_result(r)
