"""``hapticalign bench estimators`` runs end to end and reports what it promises (no timing asserted)."""
import json
import subprocess
import sys

import numpy as np
import pytest

from hapticalign.bench.estimators import format_table, run_benchmark


def test_benchmark_figures_are_consistent():
    res = run_benchmark("desk", sessions=12, seed=3)
    geo, det = res["methods"]["geometric"], res["methods"]["deterministic"]
    for m in (geo, det):
        d = m["distance_mm"]
        assert 0 < d["median"] <= d["p99.9"] <= d["max"] and d["mean"] <= d["rmse"]
        assert len(m["position_rmse_mm"]) == 3 and len(m["rotation_euler_rmse_deg"]) == 3
        assert m["failures"] == 0
    # what the bench is for: each method's accuracy against the truth. docs/estimators.md (1000 desk
    # sessions): geometric 9.399 mm, deterministic 31.350 mm; 12 sessions sample that within ~±40 %
    assert 0.6 * 9.399 < geo["distance_mm"]["rmse"] < 1.4 * 9.399, geo["distance_mm"]
    assert 0.6 * 31.35 < det["distance_mm"]["rmse"] < 1.4 * 31.35, det["distance_mm"]
    fb = res["fisher"]
    # no estimator that must also find the fingertip offset beats the bound that is given it
    assert geo["distance_mm"]["rmse"] > fb["known"]["distance_rmse_mm"]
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


class ScriptedClock:
    """perf_counter for timed intervals given in advance: calls alternate start / end."""

    def __init__(self, durations_s):
        self.t, self.durations, self.calls = 50.0, list(durations_s), 0

    def perf_counter(self):
        self.calls += 1
        if self.calls % 2 == 0:
            self.t += self.durations.pop(0)
        return self.t


def test_latency_mode_times_every_press_count_as_the_daemon_calls_it(monkeypatch):
    from types import SimpleNamespace

    from hapticalign.bench import estimators as eb

    # 3 sessions x press counts 6..9, timed in that order: the k-th call takes k ms (k = 1..12)
    clock = ScriptedClock([k * 1e-3 for k in range(1, 13)])
    monkeypatch.setattr(eb, "time", SimpleNamespace(perf_counter=clock.perf_counter))
    res = eb.run_latency("desk", sessions=3, seed=2, methods=("geometric",))
    assert not clock.durations and clock.calls == 24            # every estimate timed once, the warm-up not
    r = res["methods"]["geometric"]
    assert list(r["by_presses"]) == ["6", "7", "8", "9"] and r["failures"] == 0
    # numpy linear percentiles worked by hand: 6 presses took 1, 5, 9 ms; all calls 1..12 ms
    assert r["by_presses"]["6"] == pytest.approx({"p50": 5.0, "p99": 8.92, "max": 9.0, "n": 3})
    assert r["by_presses"]["9"] == pytest.approx({"p50": 8.0, "p99": 11.92, "max": 12.0, "n": 3})
    assert r["all"] == pytest.approx({"p50": 6.5, "p99": 11.89, "max": 12.0, "n": 12})
    assert "geometric" in eb.format_latency(res) and "9: " in eb.format_latency(res)


def test_gross_errors_are_added_to_the_same_session():
    # paired sessions: only the chosen presses move, each by a vector of the asked size
    from hapticalign.bench.estimators import with_gross_errors
    from hapticalign.sim_devices.physical import NoiseProfile, simulate_press_session

    sim = simulate_press_session(np.random.default_rng(5), noise=NoiseProfile.named("low"), n_presses=9)
    g = with_gross_errors(sim, np.random.default_rng(6), 3, (0.01, 0.03))
    moved = [i for i, (a, b) in enumerate(zip(sim.presses, g.presses))
             if not np.array_equal(a.fingertip_position, b.fingertip_position)]
    assert len(moved) == 3 and set(moved) <= set(g.gross_indices)
    for i in moved:
        assert 0.01 <= np.linalg.norm(g.presses[i].fingertip_position - sim.presses[i].fingertip_position) <= 0.03
        assert np.array_equal(g.presses[i].pen_position, sim.presses[i].pen_position)
    assert g.truth is sim.truth and with_gross_errors(sim, np.random.default_rng(6), 0, (0.01, 0.03)) is sim


def test_matched_tracker_carries_the_profile_figures():
    # legacy (docs/simulation.md): 6 / 2 mm along / across, 3 mm bias, 2 mm field of 0.25 m waves,
    # whose curvature at 0 is a squared exponential of √3·0.25/(2π·√(1 + 0.36/12)) = 0.0679 m
    from hapticalign.bench.estimators import matched_tracker
    from hapticalign.sim_devices.physical import NoiseProfile

    m = matched_tracker(NoiseProfile.named("legacy"))
    assert (m.along_ray_std_m, m.across_ray_std_m, m.bias_std_m, m.bias_field_std_m) == (0.006, 0.002, 0.003, 0.002)
    assert m.bias_length_m == pytest.approx(0.06791, abs=1e-5)
    assert matched_tracker(NoiseProfile.named("low")).bias_std_m == 0.0


def test_the_anisotropic_bench_profile_and_the_false_exclusion_count():
    # issue 27: a profile of the benches' own (no shared error, 2 / 6 mm across / along the view
    # ray, as docs/estimators.md states it), and good presses named gross counted per 1,000
    from hapticalign.bench.estimators import noise_profile

    p = noise_profile("anisotropic")
    assert (p.fingertip_bias_std_m, p.fingertip_bias_field_m) == (0.0, 0.0)
    assert (p.fingertip_sigma_across_m, p.fingertip_sigma_along_m) == (0.002, 0.006)
    res = run_benchmark("desk", sessions=10, seed=4, methods=("geometric:white",), noise="anisotropic", presses=9,
                        gross_span=(2, 2))
    m = res["methods"]["geometric:white"]
    assert m["gross_errors_injected"] >= 20
    assert m["false_exclusions"] == m["outliers_reported"] - m["gross_errors_flagged"]
    good = 10 * 9 - m["gross_errors_injected"]
    assert m["false_exclusions_per_1000"] == pytest.approx(1000 * m["false_exclusions"] / good)
