"""``hapticalign bench estimators`` runs end to end and reports what it promises (no timing asserted)."""
import json
import subprocess
import sys

import numpy as np

from hapticalign.bench.estimators import format_table, run_benchmark


def test_benchmark_figures_are_consistent():
    res = run_benchmark("desk", sessions=12, seed=3)
    geo, det = res["methods"]["geometric"], res["methods"]["deterministic"]
    for m in (geo, det):
        d = m["distance_mm"]
        assert 0 < d["median"] <= d["p99.9"] <= d["max"] and d["mean"] <= d["rmse"]
        assert len(m["position_rmse_mm"]) == 3 and len(m["rotation_euler_rmse_deg"]) == 3
        assert m["failures"] == 0
    fb = res["fisher"]
    assert {b["sessions"] for b in fb.values()} == {12} and set(fb) == {"known", "unknown", "known_full", "unknown_full"}
    # Knowing the offset can only help; a bias the presses share can only add to the white noise.
    assert fb["known"]["distance_rmse_mm"] <= fb["unknown"]["distance_rmse_mm"] <= fb["unknown_full"]["distance_rmse_mm"]
    assert fb["known"]["distance_rmse_mm"] < fb["known_full"]["distance_rmse_mm"] <= fb["unknown_full"]["distance_rmse_mm"]
    assert np.all(np.array(geo["sigma_ratio_position"]) > 0)
    text = format_table(res)
    assert "geometric" in text and "bound (offset known, white" in text and "full noise model" in text


def test_bench_command_prints_json():
    out = subprocess.run(
        [sys.executable, "-m", "hapticalign", "bench", "estimators", "--sessions", "3", "--seed", "1", "--json", "--methods", "geometric"],
        capture_output=True, text=True, timeout=120,
    )
    assert out.returncode == 0, out.stderr
    both = json.loads(out.stdout)["profiles"]   # every profile by default
    assert set(both) == {"field", "legacy"}
    res = both["field"]
    assert res["sessions"] == 3 and list(res["methods"]) == ["geometric"] and res["noise"] == "field"
    assert res["oracle"]["sessions"] == 3 and res["methods"]["geometric"]["x_oracle"] > 0
    bad = subprocess.run([sys.executable, "-m", "hapticalign", "bench", "estimators", "--methods", "nope", "--sessions", "1"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "unknown estimation method" in bad.stderr


def test_latency_mode_times_every_press_count_as_the_daemon_calls_it():
    from hapticalign.bench.estimators import format_latency, run_latency

    res = run_latency("desk", sessions=3, seed=2, methods=("geometric",))
    r = res["methods"]["geometric"]
    assert list(r["by_presses"]) == ["6", "7", "8", "9"] and r["all"]["n"] == 12 and r["failures"] == 0
    for v in [*r["by_presses"].values(), r["all"]]:
        assert 0 < v["p50"] <= v["p99"] <= v["max"]
    assert "geometric" in format_latency(res) and "9: " in format_latency(res)
