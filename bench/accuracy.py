"""``hapticalign bench accuracy``: the paper's tables for every method; regenerates docs/benchmarks.md.

Two protocols, every method on the same simulated sessions (``hapticalign.sim_devices.physical``),
under each noise profile of ``PROFILES`` (``field``, the default, fitted to measured hand-tracking
error; ``legacy``, the model before issue 19; ``low``; ``anisotropic``, the benches' own profile of
bench/estimators.py), beside the oracle fit (``hapticalign.bench.oracle``):

* ``paper`` — the paper's setup: its one simulated user (the one the ``paper`` dataset was built
  from) and its base placement shifted by one of the 74 biases, fresh presses. The ``paper``
  network has seen these placements in training, as in the paper's own test split.
* ``desk`` — held-out ``desk`` placements (yaw ±30°, tilt) with new simulated users: what a lab
  gets on a placement no network has seen.

Tables (each beside the paper's own figure where the paper has one): Table 1 (min / mean / max /
median / 99.9 % of distance and per-axis errors), Tables 3–4 (by number of presses), Table 5 and
Figure 7 (presses clustered within 3 / 6 / 9 / 10 / 12 cm), Tables 6–7 (1–5 presses with a
1–3 cm error), Table 8 and Figure 9 (network vs deterministic), the Fisher bound for each protocol
(offset known / unknown) and each method's ratio to it. Per-axis figures are in the paper's
(Unity) axes — x right, y up, z forward — and rotation errors as the paper defines them (Euler
per axis, wrapped to ±180°) plus the geodesic angle. ``--quick`` runs the same code on fewer
sessions and writes under runs/ unless ``--out`` says otherwise.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.bench import metrics, oracle, scoreboard
from hapticalign.bench.accuracy_report import write_markdown
from hapticalign.bench.accuracy_tables import (NOISE_PRESSES, NOISE_SIZES_M, PAPER_NET, PROFILES, Condition, Result, errors,
                                               fisher, rms)
from hapticalign.bench.estimators import matched_tracker, noise_profile, with_gross_errors
from hapticalign.bench.oracle import ORACLE
from hapticalign.core import Pose, Press
from hapticalign.errors import HapticAlignError
from hapticalign.models.estimators import get_estimator
from hapticalign.models.network import dataset
from hapticalign.models.network.runtime import NetworkEstimator
from hapticalign.sim_devices import physical, training_data
from hapticalign.sim_devices.training_data import paper_user

SHIPPED = Path(str(resources.files("hapticalign.models.shipped")))
DOCS = Path(__file__).resolve().parents[1] / "docs"
# The geometric fit given each simulated profile's own tracker figures (a lab that measured its tracker).
MATCHED = "geometric:matched"
CLUSTERS_M = (0.03, 0.06, 0.09, 0.10, 0.12)
NOISE_COUNTS = (1, 2, 3, 4, 5)
# Presses clustered within a few cm cannot keep the 3.2 cm rule; assumed floor between presses.
CLUSTER_MIN_SEPARATION_M = 0.005


SIZES = {  # sessions: main, per cluster radius, per noise condition; split: test samples per method
    "full": {"main": 1000, "cluster": 100, "noise": 40, "split": 2000},
    "quick": {"main": 40, "cluster": 6, "noise": 3, "split": 100},
}
# What --quick took, measured (its help says so; issue 28: it once claimed "under 60 s").
QUICK_TOOK = "20 s wall measured 2026-12-25 on the shared 2-core development machine; 105 s seen there under load"
# --quick rebuilds the split with fewer samples per configuration (same code path, other samples).
QUICK_SPLIT_SAMPLES_PER_GROUP = 200


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quick", action="store_true",
                   help=f"fewer sessions, same code path ({QUICK_TOOK}); writes under runs/")
    p.add_argument("--json", action="store_true",
                   help="print the figures as one JSON object on stdout (what was written goes to stderr)")
    p.add_argument("--seed", type=int, default=0, help="seed of every simulated session [0]")
    p.add_argument("--out", default=None, help="folder for benchmarks.md and img/ [docs/, or runs/bench-quick with --quick]")
    p.add_argument("--methods", default=None, help="comma-separated; default deterministic, geometric and every shipped network")
    p.add_argument("--no-cards", action="store_true", help="do not write the figures into the shipped model cards")


def default_methods() -> dict[str, dict]:
    """name → get_estimator arguments: the two classical methods and each shipped network."""
    out = {"deterministic": {"method": "deterministic"}, "geometric": {"method": "geometric"}}
    for onnx in sorted(SHIPPED.glob("*.onnx")):
        out[f"network:{onnx.stem}"] = {"method": "network", "model": str(onnx)}
    return out


def simulate(protocol: str, rng: np.random.Generator, n: int, profile: str | None = None, **kw) -> list:
    if profile is not None:
        kw["noise"] = noise_profile(profile)
    out = []
    for _ in range(n):
        if protocol == "paper":
            placement = physical.sample_placement(rng, "paper", int(rng.integers(len(physical.PAPER_BIASES))))
            out.append(physical.simulate_press_session(rng, placement=placement, user=paper_user(0), **kw))
        else:
            out.append(physical.simulate_press_session(rng, placement="desk", **kw))
    return out


@dataclass
class SplitSample:
    """One held-out sample of a training set seen as a session: its presses and a reference pose."""
    presses: list
    truth: Pose


def paper_split(card: dict, n: int, rng: np.random.Generator, quick: bool) -> tuple[dict, dict]:
    """The paper's own protocol: the held-out 20 % of the ``paper`` network's training set, rebuilt
    from its card (same source, seed and split), ``n`` samples of it as sessions. Returns
    (Condition against the QR label — what the paper measured —, Condition against the true pose)
    sharing one results dict, and the dataset's meta."""
    d = card["data"]
    if d.get("source") not in ("simulator", "simulator collections") or d.get("profile") != "paper":
        raise HapticAlignError(f"the paper split is rebuilt from a simulated paper dataset; this card's is {d.get('source')!r}")
    per_group = QUICK_SPLIT_SAMPLES_PER_GROUP if quick else d["samples_per_group"]
    src = training_data.SimulatorSource(profile="paper", groups=d["groups"], seed=d["seed"], duration_s=d["duration_s"],
                                  augmentation=d.get("augmentation") or "sessions")
    ds = dataset.build(src, per_group, seed=d["seed"], split=d["split"], test_fraction=d["test_fraction"], label=d["label"])
    if quick:
        check = "not checked (--quick draws fewer samples per configuration)"
    elif not d.get("fingerprint"):
        check = "not checked (the card records no dataset fingerprint)"
    elif d["fingerprint"] != ds["meta"]["fingerprint"]:
        raise HapticAlignError("the rebuilt paper split is not the one the model was trained on (dataset fingerprint "
                               "differs: the simulator changed since training); retrain the paper recipe")
    else:
        check = "verified (the rebuilt samples match the dataset fingerprint in the card)"
    whole = whole_split_figures(ds)
    idx = np.sort(rng.choice(np.flatnonzero(ds["test"]), size=n, replace=False))
    by_ref = {"label": [], "truth": []}
    for i in idx:
        c = int(ds["counts"][i])
        presses = [Press(hmd_position=ds["hmd_W"][i, k].astype(float), fingertip_position=ds["fingertip_W"][i, k].astype(float),
                         pen_position=ds["pen_position_D"][i, k].astype(float),
                         pen_orientation=Rotation.from_quat(ds["pen_quat_D"][i, k].astype(float)),
                         fingertip_orientation=Rotation.from_quat(ds["fingertip_quat_W"][i, k].astype(float)))
                   for k in range(c)]
        for ref in by_ref:
            pose = Pose.from_quat(ds[f"{ref}_position_W"][i], ds[f"{ref}_quat_W"][i])
            by_ref[ref].append(SplitSample(presses, pose))
    label = Condition(by_ref["label"])
    truth = Condition(by_ref["truth"], results=label.results)
    return {"label": label, "truth": truth}, {**ds["meta"], "augmentation": src.augmentation,
                                              "test_samples": int(ds["test"].sum()), "check": check,
                                              "whole_split": whole}


def whole_split_figures(ds: dict) -> dict:
    """The shipped ``paper`` network on every test sample at once (batched onnxruntime): the figure
    to set beside the paper's, which is over its whole test split. RMSEs against label and truth."""
    est = NetworkEstimator(SHIPPED / "paper.onnx", threads=0)
    t = ds["test"]
    pos, rot = est.estimate_batch(ds["hmd_W"][t], ds["fingertip_W"][t], ds["pen_position_D"][t], ds["pen_quat_D"][t],
                                  ds["counts"][t])
    out = {"samples": int(t.sum())}
    for ref in ("label", "truth"):
        tab = metrics.pose_error_table(pos, rot, ds[f"{ref}_position_W"][t], Rotation.from_quat(ds[f"{ref}_quat_W"][t]))
        out[ref] = {"distance_rmse_mm": rms(tab["distance"] * 1000), "distance_mean_mm": float(np.mean(tab["distance"]) * 1000),
                    "distance_median_mm": float(np.median(tab["distance"]) * 1000),
                    "rotation_rmse_deg_paper_euler": metrics.rmse(tab["euler_axis_deg"]).tolist(),
                    "geodesic_rmse_deg": rms(tab["geodesic_deg"])}
    return out


def run_methods(cond: Condition, estimators: dict) -> None:
    for name, est in estimators.items():
        t = np.full((len(cond.sessions), 3), np.nan)
        q = np.tile([0.0, 0.0, 0.0, 1.0], (len(cond.sessions), 1))
        ps, rs = np.full_like(t, np.nan), np.full_like(t, np.nan)
        outl = [[] for _ in cond.sessions]
        fails, t0 = 0, time.perf_counter()
        for i, s in enumerate(cond.sessions):
            try:
                e = est.estimate(s.presses)
                t[i], q[i] = e.pose.translation, e.pose.quat_xyzw
                if e.position_std_m is not None and e.rotation_std_deg is not None:
                    ps[i], rs[i] = e.position_std_m, e.rotation_std_deg
                outl[i] = list(e.outliers or [])
            except HapticAlignError:
                fails += 1
        cond.results[name] = Result(t, q, fails, time.perf_counter() - t0, ps, rs, outl)
    if cond.sessions and hasattr(cond.sessions[0], "user"):   # simulated sessions: the oracle too
        ot, oq = oracle.oracle_estimates(cond.sessions)
        cond.results[ORACLE] = Result(ot, oq, int(np.sum(~np.all(np.isfinite(ot), axis=1))))


# ---------------------------------------------------------------- driver


def run_benchmark(seed: int = 0, quick: bool = False, method_args: dict | None = None, progress=print) -> dict:
    sizes = SIZES["quick" if quick else "full"]
    method_args = method_args or default_methods()
    estimators = {}
    for name, a in method_args.items():
        a = dict(a)
        estimators[name] = get_estimator(a.pop("method"), **a)
    # The geometric fit once more per profile, told that profile's tracker figures (bench/estimators.py)
    matched = {prof: {**estimators, MATCHED: get_estimator("geometric", noise=matched_tracker(noise_profile(prof)))}
               for prof in PROFILES} if "geometric" in estimators else {prof: estimators for prof in PROFILES}
    methods = list(matched[PROFILES[0]])
    t_start = time.time()
    res = {"profiles": {}}
    for j, prof in enumerate(PROFILES):
        estimators = matched[prof]
        pr = res["profiles"][prof] = {"main": {}, "clusters": {}, "noise": {}, "fisher": {}}
        for k, proto in enumerate(("paper", "desk")):
            rng = np.random.default_rng([seed, 1000 + k, j])
            main = Condition(simulate(proto, rng, sizes["main"], prof))
            run_methods(main, estimators)
            pr["main"][proto] = main
            pr["fisher"][proto] = fisher(main)
            progress(f"{prof} {proto}: main {len(main.sessions)} sessions ({time.time() - t_start:.0f} s)")
            pr["clusters"][proto] = {}
            for r in CLUSTERS_M:
                c = Condition(simulate(proto, rng, sizes["cluster"], prof, cluster_radius_m=r,
                                       min_separation_m=CLUSTER_MIN_SEPARATION_M))
                run_methods(c, estimators)
                pr["clusters"][proto][r] = c
            progress(f"{prof} {proto}: clusters ({time.time() - t_start:.0f} s)")
            pr["noise"][proto] = {}
            # the clean condition gross errors are measured against: the same sessions without them
            # (paired: the sessions' own spread does not enter the cost), a block per error size
            clean = Condition(simulate(proto, rng, sizes["noise"] * len(NOISE_SIZES_M), prof, n_presses=NOISE_PRESSES))
            run_methods(clean, estimators)
            pr["noise"][proto][(0, 0)] = clean
            gross_rng = np.random.default_rng([seed, 2000 + k, j])
            n_block = sizes["noise"]
            for cnt in NOISE_COUNTS:
                for b, size in enumerate(NOISE_SIZES_M):
                    c = Condition([with_gross_errors(s, gross_rng, cnt, (size, size))
                                   for s in clean.sessions[b * n_block:(b + 1) * n_block]])
                    run_methods(c, estimators)
                    pr["noise"][proto][(cnt, round(size * 100))] = c
            progress(f"{prof} {proto}: noisy presses ({time.time() - t_start:.0f} s)")
    # the detailed tables describe the default profile
    res.update(res["profiles"][PROFILES[0]])
    estimators = matched[PROFILES[0]]
    paper_card = SHIPPED / "paper.json"
    if PAPER_NET in estimators and paper_card.exists():
        try:
            split, meta = paper_split(json.loads(paper_card.read_text()), sizes["split"],
                                      np.random.default_rng([seed, 3000]), quick)
        except HapticAlignError as e:
            res["split_error"] = str(e)
            progress(f"paper split: skipped: {e}")
        else:
            run_methods(split["label"], estimators)
            res["split"], res["split_meta"] = split, meta
            progress(f"paper split: {len(split['label'].sessions)} held-out samples ({time.time() - t_start:.0f} s)")
    res["methods"] = methods
    res["method_args"] = {**method_args, **({MATCHED: {"method": "geometric", "noise": "each profile's own figures (matched_tracker)"}}
                                            if MATCHED in methods else {})}
    res["seconds"] = time.time() - t_start
    res["seed"], res["quick"], res["sizes"] = seed, quick, sizes
    return res


def card_figures(res: dict, name: str) -> dict:
    """The figures a model card carries: per protocol RMSEs; σ for runtime from the held-out ``desk`` protocol."""
    out = {"command": "hapticalign bench accuracy" + (" --quick" if res["quick"] else "") + f" --seed {res['seed']}",
           "noise_profile": PROFILES[0]}
    for proto, cond in res["main"].items():
        e = errors(cond, name)
        out[proto] = {
            "sessions": e["n"], "failures": e["failures"],
            "distance_rmse_mm": rms(e["distance"]), "distance_mean_mm": float(np.mean(e["distance"])),
            "position_rmse_mm_paper_axes": [rms(e["x"]), rms(e["y"]), rms(e["z"])],
            "rotation_rmse_deg_paper_euler": [rms(e["rx"]), rms(e["ry"]), rms(e["rz"])],
            "geodesic_rmse_deg": rms(e["geodesic"]),
            "distance_rmse_over_fisher_known": rms(e["distance"]) / res["fisher"][proto]["known"]["distance_rmse_mm"],
            "distance_rmse_over_bound_known_full": rms(e["distance"]) / res["fisher"][proto]["known_full"]["distance_rmse_mm"],
        }
    if "split" in res:
        out["paper_split_whole"] = res["split_meta"]["whole_split"]
        for ref, cond in res["split"].items():
            e = errors(cond, name)
            out[f"paper_split_vs_{ref}"] = {
                "samples": e["n"], "failures": e["failures"], "distance_rmse_mm": rms(e["distance"]),
                "distance_mean_mm": float(np.mean(e["distance"])),
                "position_rmse_mm_paper_axes": [rms(e["x"]), rms(e["y"]), rms(e["z"])],
                "rotation_rmse_deg_paper_euler": [rms(e["rx"]), rms(e["ry"]), rms(e["rz"])],
                "geodesic_rmse_deg": rms(e["geodesic"]),
            }
    e = errors(res["main"]["desk"], name)
    out["position_rmse_m"] = metrics.rmse(e["signed_W_m"]).tolist()  # internal {W} axes: runtime's σ
    out["rotation_rmse_deg"] = metrics.rmse(e["rotvec_deg"]).tolist()
    return out


def update_cards(res: dict) -> list[str]:
    written = []
    for name, a in res["method_args"].items():
        if a.get("method") != "network":
            continue
        card_p = Path(a["model"]).with_suffix(".json")
        card = json.loads(card_p.read_text())
        card["scoreboard"] = card_figures(res, name)
        card_p.write_text(json.dumps(card, indent=2) + "\n")
        written.append(str(card_p))
    return written


def summary(res: dict, path) -> dict:
    """The figures the text report prints, as one object (``--json``): per method and protocol the
    distance RMSE (mm), paper-Euler rotation RMSE (deg), geodesic RMSE (deg) and failures; per noise
    profile and protocol the oracle's figures and each method's against it."""
    def fig(e):
        return {"distance_rmse_mm": rms(e["distance"]), "rotation_rmse_deg_paper_euler": [rms(e["rx"]), rms(e["ry"]), rms(e["rz"])],
                "geodesic_rmse_deg": rms(e["geodesic"]), "failures": int(e["failures"])}

    out = {"markdown": str(path), "seconds": round(float(res["seconds"]), 1), "methods": list(res["methods"]),
           "main": {proto: {m: fig(errors(res["main"][proto], m)) for m in res["methods"]} for proto in ("paper", "desk")},
           "profiles": {}}
    for prof, pr in res["profiles"].items():
        out["profiles"][prof] = {}
        for proto, cond in pr["main"].items():
            orc = scoreboard.figures(cond, ORACLE)
            out["profiles"][prof][proto] = {
                "oracle": {"distance_rmse_mm": orc["dist"], "geodesic_rmse_deg": orc["geo"]},
                "methods": {m: {"distance_rmse_mm": x["dist"], "geodesic_rmse_deg": x["geo"],
                                "times_oracle": x["dist"] / orc["dist"], "sigma_z_rms_position": x["z_pos"],
                                "sigma_z_rms_rotation": x["z_rot"]}
                            for m in res["methods"] for x in [scoreboard.figures(cond, m)]}}
    return json.loads(json.dumps(out, default=float).replace("NaN", "null"))


def run(args) -> int:
    method_args = default_methods()
    if args.methods:
        wanted = [m for m in args.methods.split(",") if m]
        method_args = {m: method_args.get(m, {"method": m}) for m in wanted}
    # with --json, stdout carries the one object only: progress goes to stderr
    progress = (lambda *a: print(*a, file=sys.stderr, flush=True)) if args.json else print
    res = run_benchmark(args.seed, args.quick, method_args, progress=progress)
    out = Path(args.out) if args.out else (Path("runs/bench-quick") if args.quick else DOCS)
    path = write_markdown(res, out)
    if args.json:
        print(f"wrote {path} ({res['seconds']:.0f} s)", file=sys.stderr)
        print(json.dumps(summary(res, path), allow_nan=False))
        if not args.quick and not args.no_cards and args.out is None:
            for c in update_cards(res):
                print(f"scoreboard written into {c}", file=sys.stderr)
        return 0
    print(f"wrote {path} ({res['seconds']:.0f} s)")
    for m in res["methods"]:
        for proto in ("paper", "desk"):
            e = errors(res["main"][proto], m)
            print(f"  {proto:<5} {m:<16} distance RMSE {rms(e['distance']):8.3f} mm  rotation RMSE (Euler x y z) "
                  f"{rms(e['rx']):.3f} {rms(e['ry']):.3f} {rms(e['rz']):.3f} °  geodesic {rms(e['geodesic']):.3f} °  "
                  f"failures {e['failures']}")
    if "split" in res:
        w = res["split_meta"]["whole_split"]
        for ref in ("label", "truth"):
            print(f"  whole split ({w['samples']} samples) vs {ref:<5} network:paper distance RMSE "
                  f"{w[ref]['distance_rmse_mm']:8.3f} mm  rotation RMSE (Euler x y z) "
                  + " ".join(f"{v:.3f}" for v in w[ref]["rotation_rmse_deg_paper_euler"]) + " °")
    for ref, cond in res.get("split", {}).items():
        for m in res["methods"]:
            e = errors(cond, m)
            print(f"  split vs {ref:<5} {m:<16} distance RMSE {rms(e['distance']):8.3f} mm  rotation RMSE (Euler x y z) "
                  f"{rms(e['rx']):.3f} {rms(e['ry']):.3f} {rms(e['rz']):.3f} °  failures {e['failures']}")
    for prof, pr in res["profiles"].items():
        for proto, cond in pr["main"].items():
            orc = scoreboard.figures(cond, ORACLE)
            print(f"  [{prof} {proto}] oracle {orc['dist']:.3f} mm {orc['geo']:.3f} °; white bound "
                  f"{pr['fisher'][proto]['known']['distance_rmse_mm']:.3f} mm, full bound "
                  f"{pr['fisher'][proto]['known_full']['distance_rmse_mm']:.3f} mm")
            for m in res["methods"]:
                x = scoreboard.figures(cond, m)
                cost = scoreboard.pooled_gross_cost(pr["noise"][proto], m)
                print(f"  [{prof} {proto}] {m:<16} {x['dist']:8.3f} mm {x['geo']:.3f} °  × oracle {x['dist'] / orc['dist']:.3f}"
                      f"  σ z-RMS {x['z_pos']:.2f} / {x['z_rot']:.2f}  gross cost (1-3) {cost:.3f}")
    for proto, fb in res["fisher"].items():
        print(f"  {proto:<5} bound distance RMSE, white noise: offset known {fb['known']['distance_rmse_mm']:.3f} mm, "
              f"unknown {fb['unknown']['distance_rmse_mm']:.3f} mm; full noise model: known "
              f"{fb['known_full']['distance_rmse_mm']:.3f} mm, unknown {fb['unknown_full']['distance_rmse_mm']:.3f} mm")
    if not args.quick and not args.no_cards and args.out is None:
        for c in update_cards(res):
            print(f"  scoreboard written into {c}")
    return 0
