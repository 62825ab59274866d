"""``hapticalign bench accuracy``: the paper's tables for every method; regenerates docs/benchmarks.md.

Two protocols, every method on the same simulated sessions (``hapticalign.sim_devices.physical``),
under each noise profile of ``PROFILES`` (``field``, the default, fitted to measured hand-tracking
error; ``legacy``, the model before issue 19), beside the oracle fit (``hapticalign.bench.oracle``):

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
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.bench import bounds, metrics, oracle, scoreboard
from hapticalign.bench.bounds import BOUNDS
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
CLUSTERS_M = (0.03, 0.06, 0.09, 0.10, 0.12)
NOISE_COUNTS = (1, 2, 3, 4, 5)
# Noise profiles every scoreboard shows: the first is the default the detailed tables describe.
PROFILES = ("field", "legacy")
# Sessions with gross errors have this many presses, as has the clean condition they are set against.
NOISE_PRESSES = 9
NOISE_SIZES_M = (0.01, 0.02, 0.03)
# Presses clustered within a few cm cannot keep the 3.2 cm rule; assumed floor between presses.
CLUSTER_MIN_SEPARATION_M = 0.005

# The paper's figures (Tables 1, 3–8), mm and degrees, its axes.
PAPER_T1 = {  # metric: (min, mean, max, median, p99.9)
    "distance": (0.022, 2.178, 17.783, 1.760, 11.692),
    "x": (0, 0.629, 4.210, 0.466, 2.933), "y": (0, 0.678, 2.848, 0.5912, 2.213), "z": (0, 1.713, 17.670, 1.117, 11.644),
    "rx": (None, 0.533, 2.340, 0.420, 2.238), "ry": (None, 0.288, 1.039, 0.239, 0.980), "rz": (None, 0.086, 0.170, 0.085, 0.162),
}
PAPER_T3 = {6: (2.722, 0.849, 0.844, 2.445), 7: (2.743, 0.854, 0.842, 2.467), 8: (2.720, 0.847, 0.8434, 2.443), 9: (2.717, 0.848, 0.837, 2.442)}
PAPER_T4 = {6: (0.730, 0.367, 0.092), 7: (0.733, 0.368, 0.092), 8: (0.732, 0.368, 0.092), 9: (0.727, 0.368, 0.092)}
PAPER_T5 = {0.03: (0.749, 0.392, 0.094), 0.06: (0.740, 0.379, 0.093), 0.09: (0.738, 0.372, 0.093),
            0.10: (0.737, 0.373, 0.093), 0.12: (0.736, 0.371, 0.093)}
PAPER_T6 = {  # (count, cm): distance RMSE, x, y, z (mm)
    (1, 1): (2.732, 0.851, 0.842, 2.456), (1, 2): (2.750, 0.850, 0.842, 2.476), (1, 3): (2.879, 0.854, 0.838, 2.618),
    (2, 1): (2.750, 0.850, 0.846, 2.475), (2, 2): (2.866, 0.848, 0.840, 2.605), (2, 3): (3.011, 0.857, 0.838, 2.763),
    (3, 1): (2.756, 0.858, 0.841, 2.481), (3, 2): (2.941, 0.854, 0.838, 2.687), (3, 3): (3.129, 0.867, 0.835, 2.888),
    (4, 1): (2.768, 0.858, 0.840, 2.494), (4, 2): (2.995, 0.860, 0.838, 2.744), (4, 3): (3.297, 0.863, 0.833, 3.071),
    (5, 1): (2.797, 0.848, 0.840, 2.530), (5, 2): (3.048, 0.855, 0.836, 2.803), (5, 3): (3.331, 0.864, 0.830, 3.108),
}
PAPER_T7 = {(1, 3): (0.731, 0.367, 0.092), (2, 3): (0.731, 0.368, 0.092), (3, 3): (0.733, 0.368, 0.092),
            (4, 3): (0.732, 0.368, 0.092), (5, 3): (0.731, 0.368, 0.092)}
PAPER_NOISE_FREE = (2.726, 0.850, 0.842, 2.449, 0.731, 0.368, 0.092)
PAPER_T8 = {"network": PAPER_NOISE_FREE, "deterministic": (30.854, 23.778, 16.228, 12.084, 17.817, 4.648, 4.465)}

# The paper's figures sit beside the rows of the faithful reproduction.
PAPER_NET = "network:paper"

SIZES = {  # sessions: main, per cluster radius, per noise condition; split: test samples per method
    "full": {"main": 1000, "cluster": 100, "noise": 40, "split": 2000},
    "quick": {"main": 40, "cluster": 6, "noise": 3, "split": 100},
}
# --quick rebuilds the split with fewer samples per configuration (same code path, other samples).
QUICK_SPLIT_SAMPLES_PER_GROUP = 200


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quick", action="store_true", help="fewer sessions, same code path (under 60 s); writes under runs/")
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


@dataclass
class Result:
    """Estimates of one method on a list of sessions (NaN rows where the method failed)."""
    t: np.ndarray
    q: np.ndarray
    failures: int = 0
    seconds: float = 0.0
    pos_std: np.ndarray | None = None      # (N, 3) m, the method's reported σ (NaN where none)
    rot_std: np.ndarray | None = None      # (N, 3) deg
    outliers: list | None = None           # per session, the presses the method named as outliers


@dataclass
class Condition:
    sessions: list
    results: dict = field(default_factory=dict)

    @property
    def truth_t(self):
        return np.array([s.truth.translation for s in self.sessions])

    @property
    def truth_q(self):
        return np.array([s.truth.quat_xyzw for s in self.sessions])


def simulate(protocol: str, rng: np.random.Generator, n: int, profile: str | None = None, **kw) -> list:
    if profile is not None:
        kw["noise"] = physical.NoiseProfile.named(profile)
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


def errors(cond: Condition, name: str) -> dict:
    """Error columns in the paper's axes: distance, |Δ| per axis (mm), Euler per axis and geodesic (deg)."""
    r = cond.results[name]
    ok = np.all(np.isfinite(r.t), axis=1)
    tab = metrics.pose_error_table(r.t[ok], Rotation.from_quat(r.q[ok]), cond.truth_t[ok], Rotation.from_quat(cond.truth_q[ok]))
    d = tab["position_signed"] * 1000
    # internal (forward, left, up) → paper/Unity (right, up, forward): |x| = |left|, |y| = |up|, |z| = |forward|
    axis = np.abs(d[:, [1, 2, 0]])
    return {"distance": tab["distance"] * 1000, "x": axis[:, 0], "y": axis[:, 1], "z": axis[:, 2],
            "rx": tab["euler_axis_deg"][:, 0], "ry": tab["euler_axis_deg"][:, 1], "rz": tab["euler_axis_deg"][:, 2],
            "geodesic": tab["geodesic_deg"], "signed_W_m": tab["position_signed"], "rotvec_deg": tab["rotvec_deg"],
            "n": int(ok.sum()), "failures": r.failures}


def rms(v) -> float:
    return float(metrics.rmse(np.asarray(v)))


def fisher(cond: Condition) -> dict:
    """Mean lower bounds over the sessions (``hapticalign.bench.bounds``)."""
    return bounds.summarise([bounds.session_bounds(s) for s in cond.sessions])


# ---------------------------------------------------------------- markdown


def f(x, d=3) -> str:
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "–"
    return f"{x:.{d}f}"


def table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


LABEL = {"distance": "Distance error (mm)", "x": "Distance x-axis error (mm)", "y": "Distance y-axis error (mm)",
         "z": "Distance z-axis error (mm)", "rx": "Rotation x-axis error (deg)", "ry": "Rotation y-axis error (deg)",
         "rz": "Rotation z-axis error (deg)", "geodesic": "Geodesic rotation error (deg)"}


def table1(cond: Condition, methods: list[str], paper_col: bool) -> str:
    rows = []
    for m in methods:
        e = errors(cond, m)
        for k in LABEL:
            s = metrics.summary(e[k])
            ours = [f(s[x]) for x in ("min", "mean", "max", "median", "p99.9", "rmse")]
            paper = PAPER_T1.get(k) if (paper_col and m == PAPER_NET) else None
            pp = " / ".join(f(v) for v in paper) if paper else "–"
            rows.append([m, LABEL[k], *ours, pp])
    return table(["method", "metric", "min", "mean", "max", "median", "99.9 %", "RMSE", "paper (min / mean / max / median / 99.9 %)"], rows)


def summary_row(e: dict) -> list[float]:
    return [rms(e["distance"]), rms(e["x"]), rms(e["y"]), rms(e["z"]), rms(e["rx"]), rms(e["ry"]), rms(e["rz"]), rms(e["geodesic"])]


def by_count(cond: Condition, methods: list[str], paper_col: bool) -> str:
    counts = np.array([len(s.presses) for s in cond.sessions])
    rows = []
    for m in methods:
        e = errors(cond, m)
        ok = np.all(np.isfinite(cond.results[m].t), axis=1)
        c = counts[ok]
        for n in (6, 7, 8, 9):
            sel = c == n
            if not np.any(sel):
                continue
            sub = {k: e[k][sel] for k in ("distance", "x", "y", "z", "rx", "ry", "rz", "geodesic")}
            vals = summary_row(sub)
            paper = (PAPER_T3[n] + PAPER_T4[n]) if (paper_col and m == PAPER_NET) else None
            rows.append([m, str(n), str(int(sel.sum())), *[f(v) for v in vals],
                         " / ".join(f(v) for v in paper) if paper else "–"])
    return table(["method", "N", "sessions", "dist RMSE mm", "x mm", "y mm", "z mm", "rx °", "ry °", "rz °", "geodesic °",
                  "paper (dist / x / y / z mm; rx / ry / rz °)"], rows)


def cond_table(conds: dict, methods: list[str], keyfmt, paper: dict | None, paper_idx: slice) -> str:
    rows = []
    for key, cond in conds.items():
        for m in methods:
            e = errors(cond, m)
            vals = summary_row(e)
            p = paper.get(key) if (paper and m == PAPER_NET) else None
            rows.append([keyfmt(key), m, str(e["n"]), *[f(v) for v in vals], " / ".join(f(v) for v in p) if p else "–"])
    return rows


def fisher_table(fb: dict, cond: Condition, methods: list[str]) -> str:
    rows = []
    for m in methods:
        e = errors(cond, m)
        d, g = rms(e["distance"]), rms(e["geodesic"])
        rows.append([m, f(d), *[f(d / fb[k]["distance_rmse_mm"], 2) for k in BOUNDS],
                     f(g), *[f(g / fb[k]["geodesic_rmse_deg"], 2) for k in ("known", "known_full")]])
    for k, (_, _, label) in BOUNDS.items():
        rows.append([f"bound: {label}", f(fb[k]["distance_rmse_mm"]), *["1" if j == k else "–" for j in BOUNDS],
                     f(fb[k]["geodesic_rmse_deg"]), *["1" if j == k else "–" for j in ("known", "known_full")]])
    return table(["method", "dist RMSE mm", "÷ known", "÷ unknown", "÷ known, full", "÷ unknown, full",
                  "geodesic RMSE °", "÷ known", "÷ known, full"], rows)


# ---------------------------------------------------------------- plots


def plot_clusters(clusters: dict, methods: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(clusters), figsize=(6 * len(clusters), 4), squeeze=False)
    for ax, (proto, conds) in zip(axes[0], clusters.items()):
        radii = [r * 100 for r in conds]
        for m in methods:
            ax.plot(radii, [rms(errors(c, m)["distance"]) for c in conds.values()], marker="o", label=m)
        ax.set_xlabel("cluster radius (cm)")
        ax.set_ylabel("distance RMSE (mm)")
        ax.set_yscale("log")
        ax.set_title(f"Figure 7 — clustered presses, {proto} protocol")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_distribution(mains: dict, methods: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(mains), figsize=(6 * len(mains), 4), squeeze=False)
    for ax, (proto, cond) in zip(axes[0], mains.items()):
        for i, m in enumerate(methods):
            d = errors(cond, m)["distance"]
            lo, hi = np.percentile(d, [0.1, 99.9])
            ax.vlines(i, d.min(), d.max(), color="tab:blue", lw=1)
            ax.vlines(i, lo, hi, color="tab:red", lw=4)
            ax.hlines(d.mean(), i - 0.25, i + 0.25, color="black", lw=2)
        ax.set_xticks(range(len(methods)), methods, rotation=20, fontsize=8)
        ax.set_ylabel("distance error (mm)")
        ax.set_yscale("log")
        ax.set_title(f"Figure 9 — {proto}: min–max (blue), 0.1–99.9 % (red), mean (black)")
        ax.grid(True, which="both", axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


# ---------------------------------------------------------------- driver


def run_benchmark(seed: int = 0, quick: bool = False, method_args: dict | None = None, progress=print) -> dict:
    sizes = SIZES["quick" if quick else "full"]
    method_args = method_args or default_methods()
    estimators = {}
    for name, a in method_args.items():
        a = dict(a)
        estimators[name] = get_estimator(a.pop("method"), **a)
    methods = list(estimators)
    t_start = time.time()
    res = {"profiles": {}}
    for j, prof in enumerate(PROFILES):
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
            # the clean condition gross errors are measured against: same count of presses, none forced
            clean = Condition(simulate(proto, rng, sizes["noise"] * len(NOISE_SIZES_M), prof, n_presses=NOISE_PRESSES))
            run_methods(clean, estimators)
            pr["noise"][proto][(0, 0)] = clean
            for cnt in NOISE_COUNTS:
                for size in NOISE_SIZES_M:
                    c = Condition(simulate(proto, rng, sizes["noise"], prof, gross_errors=cnt, gross_error_m=(size, size),
                                           n_presses=NOISE_PRESSES))
                    run_methods(c, estimators)
                    pr["noise"][proto][(cnt, round(size * 100))] = c
            progress(f"{prof} {proto}: noisy presses ({time.time() - t_start:.0f} s)")
    # the detailed tables describe the default profile
    res.update(res["profiles"][PROFILES[0]])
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
    res["method_args"] = method_args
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


def table8(cond: Condition, methods: list[str], paper_col: bool) -> list[str]:
    rows = []
    for m in methods:
        vals = summary_row(errors(cond, m))[:7]
        key = "network" if m == PAPER_NET else m
        p = PAPER_T8.get(key) if paper_col else None
        rows.append([m, *[f(v) for v in vals], " / ".join(f(v) for v in p) if p else "–"])
    out = [table(["method", "dist RMSE mm", "x mm", "y mm", "z mm", "rx °", "ry °", "rz °", "paper"], rows)]
    det = "deterministic"
    if det in methods:
        d0 = rms(errors(cond, det)["distance"])
        ratios = ", ".join(f"`{m}` {d0 / rms(errors(cond, m)['distance']):.1f}×" for m in methods if m != det)
        out += ["", f"Deterministic distance RMSE ÷ each method's: {ratios} (paper: 30.854 / 2.726 = 11.3×)."]
    return out


def write_markdown(res: dict, out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    (out / "img").mkdir(exist_ok=True)
    methods = res["methods"]
    cmd = "hapticalign bench accuracy" + (" --quick" if res["quick"] else "") + f" --seed {res['seed']}"
    with_oracle = methods + [ORACLE]   # simulated protocols only: the split's samples have no true offset
    plot_clusters(res["clusters"], with_oracle, out / "img" / "fig7_clusters.png")
    plot_distribution(res["main"], with_oracle, out / "img" / "fig9_distance_distribution.png")
    s = res["sizes"]
    parts = [
        "# Accuracy scoreboard",
        "",
        f"Generated by `{cmd}` ({res['seconds']:.0f} s); do not edit by hand. Every method runs on the same simulated "
        "sessions (`hapticalign.sim_devices.physical`) under each noise profile: `field` (the default, fitted to "
        "measured hand-tracking error: 1 mm jitter, 5 mm session bias per axis, a 10 mm smooth error field, glitches "
        "toward the edge of view, ±5 % gimbal gain; docs/simulation.md) and `legacy` (the model before issue 19: "
        "mostly white jitter, 2/6 mm across/along the view ray, a small bias field, 1 % gross errors). The summary "
        "scoreboard shows both; the detailed tables after it describe `field`. "
        f"Sessions: {s['main']} per protocol for the main tables, {s['cluster']} per cluster radius, {s['noise']} per "
        f"gross-error condition ({NOISE_PRESSES} presses each; {s['noise'] * len(NOISE_SIZES_M)} clean {NOISE_PRESSES}-press "
        "sessions as their reference). Per-axis figures use the paper's (Unity) axes: x right, y up, z forward; rotation errors are "
        "the paper's (Euler per axis, wrapped to ±180°) plus the geodesic angle. The paper's column is its own figure "
        "(its Tables 1–8), shown beside the `network:paper` rows (the faithful reproduction).",
        "",
        "Protocols: **paper split** — the paper's own evaluation: held-out samples of the `paper` network's training "
        "set, against its QR label (and the true pose); **paper** — fresh press sessions of the paper's single user "
        "at its placement moved by one of the 74 translation biases (the placements the `paper` network trained on, "
        "new noise and new presses), against the true pose; **desk** — held-out desk placements (yaw ±30°, 1–2° tilt) "
        "with new simulated users, against the true pose.",
        "",
        "Methods: " + ", ".join(f"`{m}`" for m in methods) + " (`network:<name>` = `models/shipped/<name>.onnx`), "
        "and `oracle` (`hapticalign.bench.oracle`) on the simulated protocols.",
        *network_provenance(res),
        "",
        *scoreboard.section(res, methods, out / "img"),
    ]
    if "split" in res:
        lab, tru = res["split"]["label"], res["split"]["truth"]
        m = res["split_meta"]
        parts += [
            "", "## Protocol `paper split` — the paper's own evaluation", "",
            f"{len(lab.sessions)} samples drawn at random from the held-out {m['test_fraction']:.0%} of the `paper` "
            f"network's training set ({m['test_samples']} test samples), rebuilt from its model card (seed {m['seed']}, "
            f"{m['groups']} configurations × {m['samples_per_group']} samples, augmentation "
            f"`{m.get('augmentation') or 'sessions'}`, split `{m['split']}`). As in the paper, train and test samples "
            "are subsets of the same collection streams. Errors first against the QR-measured label (what the paper "
            f"measured; its column beside `network:paper`), then against the true pose. Rebuild: {m['check']}.", "",
            "### The `paper` network on the whole test split (batched), beside the paper's figure", "",
            table(["against", "samples", "dist RMSE mm", "mean", "median", "rx °", "ry °", "rz °", "geodesic °", "paper"],
                  [[ref, str(m["whole_split"]["samples"]), f(w["distance_rmse_mm"]), f(w["distance_mean_mm"]),
                    f(w["distance_median_mm"]), *[f(v) for v in w["rotation_rmse_deg_paper_euler"]], f(w["geodesic_rmse_deg"]),
                    "2.726 / 2.178 / 1.760 mm; 0.731 / 0.368 / 0.092 °" if ref == "label" else "–"]
                   for ref, w in ((r, m["whole_split"][r]) for r in ("label", "truth"))]), "",
            "### Table 1 — against the label", "", table1(lab, methods, True), "",
            "### Tables 3–4 — RMSE by number of presses, against the label", "", by_count(lab, methods, True), "",
            "### Table 8 — network vs deterministic, against the label", "", *table8(lab, methods, True), "",
            "### Against the true pose", "",
            table(["method", "dist RMSE mm", "x mm", "y mm", "z mm", "rx °", "ry °", "rz °", "geodesic °"],
                  [[mm, *[f(v) for v in summary_row(errors(tru, mm))]] for mm in methods]),
        ]
    if "split_error" in res:
        parts += ["", "## Protocol `paper split` — the paper's own evaluation", "", f"Not run: {res['split_error']}."]
    for proto in ("paper", "desk"):
        main = res["main"][proto]
        parts += ["", f"## Profile `{PROFILES[0]}`, protocol `{proto}`" + (" — fresh sessions" if proto == "paper" else " — held-out placements"), "", f"### Table 1 — error statistics ({len(main.sessions)} sessions)", "",
                  table1(main, with_oracle, proto == "paper"), "",
                  "### Tables 3–4 — RMSE by number of presses", "", by_count(main, with_oracle, proto == "paper"), "",
                  "### Lower bounds and each method's ratio to them", "",
                  "First order, at the true pose, mean over the sessions (`hapticalign.bench.bounds`). *White noise "
                  "only* is the Fisher bound for independent fingertip errors (the white part of the simulator's "
                  "hand-tracking noise). *Full noise model* adds the simulator's systematic fingertip error (the "
                  "per-session constant bias and the smooth bias field, with their exact covariance between presses) "
                  "as a Gaussian error the presses share: a shift common to every press looks like a shift of the "
                  "device, so no estimator can average it out. Gross errors are in neither.", "",
                  fisher_table(res["fisher"][proto], main, with_oracle), "",
                  "### Table 5 / Figure 7 — presses clustered within a radius", ""]
        hdr = ["condition", "method", "sessions", "dist RMSE mm", "x mm", "y mm", "z mm", "rx °", "ry °", "rz °", "geodesic °", "paper"]
        p5 = {k: v for k, v in PAPER_T5.items()} if proto == "paper" else None
        parts.append(table(hdr, cond_table(res["clusters"][proto], with_oracle, lambda r: f"{r * 100:.0f} cm", p5, slice(None))))
        parts += ["", "Paper column: Table 5's rotation RMSE (rx / ry / rz °).", "",
                  "### Tables 6–7 — presses with an added error (count / size)", ""]
        p6 = None
        if proto == "paper":
            p6 = {k: PAPER_T6[k] + (PAPER_T7.get(k, ())) for k in PAPER_T6}
        parts.append(table(hdr, cond_table(res["noise"][proto], with_oracle,
                                     lambda k: "none (9 presses)" if k == (0, 0) else f"{k[0]} / {k[1]} cm", p6, slice(None))))
        parts += ["", "Paper column: Table 6 (dist / x / y / z RMSE mm), then Table 7 (rx / ry / rz °) where it has one."]
        parts += ["", "### Table 8 — network vs deterministic", "", *table8(main, with_oracle, proto == "paper")]
    parts += ["", "## Figures", "", "![Figure 7](img/fig7_clusters.png)", "", "![Figure 9](img/fig9_distance_distribution.png)", ""]
    path = out / "benchmarks.md"
    text = "\n".join(parts)
    # figures of other benches live below KEPT_MARKER in the same file: kept as they are
    old = path.read_text() if path.exists() else ""
    if KEPT_MARKER in old:
        text += "\n" + old[old.index(KEPT_MARKER):]
    path.write_text(text)
    return path


KEPT_MARKER = "<!-- kept: written by hand from other benches; bench accuracy keeps what follows -->"


def network_provenance(res: dict) -> list[str]:
    """A line per shipped network trained on a simulator other than today's default (its card's
    dataset names no noise profile, as before issue 19): what its rows do and do not measure."""
    out = []
    for name, a in res["method_args"].items():
        if a.get("method") != "network":
            continue
        card_p = Path(a["model"]).with_suffix(".json")
        data = json.loads(card_p.read_text()).get("data", {}) if card_p.exists() else {}
        if data.get("noise_profile") != PROFILES[0]:
            out.append(f"`{name}` was trained on the simulator before issue 19 (legacy noise, {{D}} at the inkwell, "
                       "presses over the whole reach) and is not retrained: its rows measure it on sessions unlike its "
                       "training data, and it is not shipped as better than `geometric` (the daemon's default).")
    return ["", *out] if out else []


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


def run(args) -> int:
    method_args = default_methods()
    if args.methods:
        wanted = [m for m in args.methods.split(",") if m]
        method_args = {m: method_args.get(m, {"method": m}) for m in wanted}
    res = run_benchmark(args.seed, args.quick, method_args)
    out = Path(args.out) if args.out else (Path("runs/bench-quick") if args.quick else DOCS)
    path = write_markdown(res, out)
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
