"""The shipped models: card beside each .onnx, sha256 matching, small, loadable without torch,
and reachable as `hapticalign estimate --method network [--model PATH]`."""
import json
import subprocess
import sys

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
    from support.network import random_session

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
    # the axis map written here (internal = (-z, -x, y) of OpenXR), the limit 3x the card's held-out
    # distance RMSE (the norm of its per-axis σ, which is that RMSE per axis)
    claim_mm = np.linalg.norm(json.loads(DEFAULT_MODEL.with_suffix(".json").read_text())["sigma"]["position_m"]) * 1e3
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
# and 60 sessions each. The RMSE of 60 sessions has a spread of ~5-8 % (a 3-D error: the spread of
# an RMS over n sessions is about sqrt(6) / (6 sqrt(n)) for Gaussian errors, more with heavier
# tails), so a claim is held to within 1.25x either way: a card that claims too little error fails,
# and so does one that claims too much.
SAMPLING_MARGIN = 1.25


def _card(onnx):
    return json.loads(onnx.with_suffix(".json").read_text())


def _errors(est, sessions):
    """Distance (mm) and left-multiplied rotation vector (deg, {W}) errors against the simulator's truth,
    with the σ the estimator reported for each session."""
    dp, dr, sp, sr = [], [], [], []
    for s in sessions:
        e = est.estimate(s.presses)
        dp.append((e.pose.translation - s.truth.translation) * 1e3)
        dr.append(np.degrees((s.truth.rotation * e.pose.rotation.inv()).as_rotvec()))
        sp.append(np.asarray(e.position_std_m) * 1e3)
        sr.append(np.asarray(e.rotation_std_deg))
    return np.array(dp), np.array(dr), np.array(sp), np.array(sr)


@pytest.mark.parametrize("onnx", SHIPPED, ids=lambda p: p.name)
def test_each_shipped_model_is_a_finished_training_on_todays_simulator(onnx):
    card = _card(onnx)
    assert card["epochs"] == card["epochs_planned"], "a shipped model completes the training it planned"
    assert card["last_epoch"]["epoch"] == card["epochs"]
    # trained on the simulator's default noise profile and geometry since issue 19
    from hapticalign.sim_devices.physical.noise import NoiseProfile

    assert card["data"]["noise_profile"] == NoiseProfile.default().name == "field"
    assert "OpenHaptics origin" in card["data"]["geometry"] and "usable box" in card["data"]["geometry"]


@pytest.mark.parametrize("protocol", ["paper", "desk"])
@pytest.mark.parametrize("onnx", SHIPPED, ids=lambda p: p.name)
def test_each_shipped_model_is_as_accurate_against_the_truth_as_its_card_claims(onnx, protocol):
    from hapticalign.bench.accuracy import simulate
    from hapticalign.models.estimators import get_estimator

    board = _card(onnx).get("scoreboard") or {}
    if board.get("noise_profile") != "field":
        # `hapticalign bench accuracy --seed 0` writes the scoreboard; until it has run on the field
        # profile the card makes no accuracy claim to check
        pytest.skip("the card's scoreboard predates the field noise profile: run `hapticalign bench accuracy --seed 0`")
    claim = board[protocol]
    est = get_estimator("network", model=str(onnx))
    dp, dr, _, _ = _errors(est, simulate(protocol, np.random.default_rng([20, 99]), 60))
    rmse_mm = np.sqrt(np.mean(np.sum(dp**2, axis=1)))
    # the geodesic angle is the rotation vector's norm
    rmse_deg = np.sqrt(np.mean(np.sum(dr**2, axis=1)))
    for got, want in ((rmse_mm, claim["distance_rmse_mm"]), (rmse_deg, claim["geodesic_rmse_deg"])):
        assert want / SAMPLING_MARGIN <= got <= SAMPLING_MARGIN * want, (protocol, got, want)


@pytest.mark.parametrize("onnx", SHIPPED, ids=lambda p: p.name)
def test_each_shipped_models_sigma_is_honest_on_fresh_sessions(onnx):
    """σ z-RMS (error ÷ reported σ, RMS over sessions and axes; 1 is honest) within 0.7–1.4, the
    issue's target, on 120 fresh sessions of the protocol the σ was calibrated for, errors from the
    simulator's truth. 360 values: the z-RMS's own spread is ~4 % for Gaussian errors."""
    from hapticalign.bench.accuracy import simulate
    from hapticalign.models.estimators import get_estimator

    cal = _card(onnx)["sigma"]
    assert cal["calibration_noise_profile"] == "field" and cal["calibration_split"] == "group"
    est = get_estimator("network", model=str(onnx))
    # the calibration set's profile names the protocol: desk (new users and placements) or paper
    sessions = simulate(cal["calibration_profile"], np.random.default_rng([21, 7]), 120)
    dp, dr, sp, sr = _errors(est, sessions)
    assert np.all(sp >= np.asarray(cal["position_m"]) * 1e3 - 1e-9)   # the card's σ, raised only off its domain
    z_pos, z_rot = np.sqrt(np.mean((dp / sp) ** 2)), np.sqrt(np.mean((dr / sr) ** 2))
    assert 0.7 <= z_pos <= 1.4 and 0.7 <= z_rot <= 1.4, (z_pos, z_rot)


def test_the_paper_network_far_from_its_placement_is_flagged_and_its_sigma_covers_the_error():
    """The paper's network learned one placement; on new desk placements (yaw ±30°) it returns that
    placement's orientation. Where that leaves it more than 8° off (errors from the simulator's
    truth), the estimate must warn that the presses are unlike its training and its rotation σ
    (norm over the axes) must cover at least half the error, where the card's constant ~0.3° had it
    claim 60× too little (bench accuracy, 2026-12-20)."""
    from hapticalign.bench.accuracy import simulate
    from hapticalign.models.estimators import get_estimator

    est = get_estimator("network", model=str(SHIPPED_DIR / "paper.onnx"))
    far = 0
    for s in simulate("desk", np.random.default_rng([21, 8]), 60):
        e = est.estimate(s.presses)
        err = np.degrees((s.truth.rotation * e.pose.rotation.inv()).magnitude())
        if err > 8.0:
            far += 1
            assert e.extras["off_domain"] and any("unlike its training" in w for w in e.warnings), err
            assert np.linalg.norm(e.rotation_std_deg) >= err / 2, (err, e.rotation_std_deg)
    assert far >= 20, "the sessions must be off its placement"


@pytest.mark.parametrize("net_err_mm, verdict", [(1.0, "beats"), (2.0, "does not beat"), (2.1, "does not beat")])
def test_the_scoreboard_says_whether_a_field_trained_network_beats_geometric(net_err_mm, verdict):
    """docs/benchmarks.md's line per network trained on today's simulator, from hand-made results:
    40 sessions whose truth is the origin, geometric 2 mm off in x on each, the network a fixed
    distance off in y (within noise of 1 mm per session, so a tie is no win)."""
    from types import SimpleNamespace

    from hapticalign.bench import accuracy_report
    from hapticalign.bench.accuracy_tables import Condition, Result
    from hapticalign.core import Pose
    from scipy.spatial.transform import Rotation

    n = 40
    wobble = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)  # ± 1 mm, so the paired differences have a spread
    sessions = [SimpleNamespace(truth=Pose(Rotation.identity(), np.zeros(3))) for _ in range(n)]
    q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    geo = np.zeros((n, 3)); geo[:, 0] = 0.002
    net = np.zeros((n, 3)); net[:, 1] = (net_err_mm + wobble * 0.1) * 1e-3
    desk = Condition(sessions, {"geometric": Result(geo, q), "network:hybrid": Result(net, q)})
    res = {"method_args": {"geometric": {"method": "geometric"},
                           "network:hybrid": {"method": "network", "model": str(SHIPPED_DIR / "hybrid.onnx")}},
           "main": {"desk": desk}}
    lines = [l for l in accuracy_report.network_provenance(res) if l]
    assert len(lines) == 1 and f"it {verdict} `geometric`" in lines[0], lines
    data = _card(SHIPPED_DIR / "hybrid.onnx")["data"]
    assert f"{data['groups']} groups, {data['split']} split" in lines[0] and "against 2.000 mm" in lines[0]


def test_bench_network_scores_every_method_against_the_truth_beside_the_oracle():
    from hapticalign.bench import network as bench_network
    from hapticalign.bench.accuracy import simulate

    res = bench_network.run_benchmark(8, 3, "field", ["desk"], [SHIPPED_DIR / "hybrid.onnx"])
    r = res["protocols"]["desk"]
    assert set(r["methods"]) == {"geometric", "network:hybrid", bench_network.PREFIT, "oracle"} and r["sessions"] == 8
    # the very sessions it scored, drawn again from its seed stream; distance RMSE worked out here
    sessions = simulate("desk", np.random.default_rng([3, 7000]), 8, "field")
    from hapticalign.models.estimators import get_estimator

    dp, _, _, _ = _errors(get_estimator("network", model=str(SHIPPED_DIR / "hybrid.onnx")), sessions)
    net = r["methods"]["network:hybrid"]
    assert net["distance_rmse_mm"] == pytest.approx(np.sqrt(np.mean(np.sum(dp**2, axis=1))), rel=1e-9)
    # the paired difference of squared errors is, on average, the difference of the squared RMSEs
    geo = r["methods"]["geometric"]["distance_rmse_mm"]
    assert net["vs_geometric_mse_diff_mm2"] == pytest.approx(net["distance_rmse_mm"] ** 2 - geo**2, rel=1e-9)
    assert r["methods"]["oracle"]["over_oracle"] == 1.0 and "z_rms_position" not in r["methods"]["oracle"]
    assert 0.1 < net["z_rms_position"] < 10   # a network reports a σ; the oracle does not
