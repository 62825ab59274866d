"""``hapticalign bench estimators``: accuracy of every estimator and the Fisher bound on the same sessions.

Sessions come from the physical-setup simulator (``hapticalign.sim_devices.physical``) under each
noise profile asked for (``--noise``: ``field``, the default profile, and ``legacy``, both by
default); for each method it prints the distance error (RMSE, mean, median, p99.9, mm), the
per-axis position RMSE (mm), the per-axis rotation RMSE (deg) both as the paper defines it (Euler,
Unity axes) and as the left rotation vector in internal {W}, and the σ calibration: the RMS of
error/σ per axis (1 is ideal). The Fisher rows are the first-order bound for the simulator's white
fingertip noise, with the user's true offset known and unknown (marginalised, no prior); the
oracle row is the rigid fit with the true offset on the inlier presses (``hapticalign.bench.oracle``),
and each method's RMSE is also given as a multiple of it. ``--noise anisotropic`` is a profile of the
benches' own (``BENCH_PROFILES``): no shared error, white jitter 3× along the view ray. For the
geometric methods the table counts the good presses named gross (false exclusions), per 1,000
good presses.

Method names beyond the registry's: ``geometric:<tracker>`` (a named tracker model,
models/estimators/noise.py, e.g. ``geometric:white``); ``geometric:matched``, the geometric fit
given the simulated profile's own figures as its tracker model (``matched_tracker``: what a lab
that has measured its tracker gets; the default ``geometric`` is told nothing); and
``geometric:inliers``, the geometric fit on the presses the simulator did not give a gross error
(no outlier search): what gross errors cost a fit that knew which presses they hit.

``--latency``: instead, the wall time of one ``estimate`` as the daemon calls it (on the first 6, 7,
8, 9 presses of each simulated session), p50 / p99 / max per press count.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.bench import bounds, metrics, oracle
from hapticalign.errors import HapticAlignError
from hapticalign.models.estimators import FingertipNoiseModel, get_estimator
from hapticalign.sim_devices.physical import NoiseProfile, simulate_press_session

DEFAULT_METHODS = ("geometric", "geometric:matched", "deterministic")
# Profiles only the benches name (the simulator's own are in sim_devices/physical/noise.py):
# ``anisotropic``, a tracker with no shared error and white jitter 3× larger along the view ray
# than across (legacy's 2 / 6 mm, its bias and field taken out: a depth-based hand tracker such
# as HoloLens 2's, issue 27).
BENCH_PROFILES = {
    "anisotropic": lambda: NoiseProfile.legacy().replace(name="anisotropic", fingertip_bias_std_m=0.0,
                                                         fingertip_bias_field_m=0.0),
}


def noise_profile(name: str) -> NoiseProfile:
    """A simulator profile by name (``NoiseProfile.named``) or one of ``BENCH_PROFILES``."""
    return BENCH_PROFILES[name]() if name in BENCH_PROFILES else NoiseProfile.named(name)


def matched_tracker(profile: NoiseProfile) -> FingertipNoiseModel:
    """The geometric fit's tracker model with a simulated profile's own figures: its white error
    along / across the view ray, its constant bias and its field's σ per axis; the field's
    correlation length is the middle of a ``gaussian`` field's range, or for ``sinusoids`` (plane
    waves of wavelength λ·U(0.7, 1.3)) the squared-exponential length with the same curvature at
    0, √3·λ / (2π·√E[u²]). The grip jitter stays the estimator's own (1.5 mm, assumed)."""
    if profile.field_kind == "gaussian":
        length = float(np.mean(profile.field_length_range_m))
    else:
        length = float(np.sqrt(3.0) * profile.bias_length_scale_m / (2 * np.pi * np.sqrt(1.0 + 0.6**2 / 12)))
    return FingertipNoiseModel(along_ray_std_m=max(profile.fingertip_sigma_along_m, 1e-4),
                               across_ray_std_m=max(profile.fingertip_sigma_across_m, 1e-4),
                               bias_std_m=profile.fingertip_bias_std_m, bias_field_std_m=profile.fingertip_bias_field_m,
                               bias_length_m=length)


def with_gross_errors(sim, rng: np.random.Generator, k: int, size_m: tuple[float, float]):
    """The same simulated session with ``k`` of its presses given a gross fingertip error (random
    direction, size uniform in ``size_m``, m), as the simulator's ``gross_errors`` adds them. Set
    against the session without them, the cost of gross errors is measured on paired sessions:
    the spread of the sessions themselves (a ratio of RMSEs over a few hundred sessions varies by
    ±10 % between seeds) does not enter it."""
    k = int(k)
    if k <= 0:
        return sim
    chosen = set(int(i) for i in rng.choice(len(sim.presses), size=k, replace=False))
    presses = []
    for i, p in enumerate(sim.presses):
        if i in chosen:
            d = rng.normal(size=3)
            p = replace(p, fingertip_position=p.fingertip_position + d / np.linalg.norm(d) * rng.uniform(*size_m))
        presses.append(p)
    return replace(sim, presses=presses, gross_indices=sorted(set(sim.gross_indices) | chosen))


def make_estimator(method: str, profile: NoiseProfile):
    """The estimator a bench method name stands for (module doc)."""
    base, _, variant = method.partition(":")
    if base != "geometric" or not variant:
        return get_estimator(method)
    if variant == "matched":
        return get_estimator("geometric", noise=matched_tracker(profile))
    if variant == "inliers":
        return get_estimator("geometric", max_outliers=0)
    return get_estimator("geometric", tracker=variant)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--profile", choices=("desk", "paper"), default="desk", help="device placements [desk]")
    parser.add_argument("--sessions", type=int, default=1000, help="number of simulated sessions [1000]")
    parser.add_argument("--seed", type=int, default=0, help="random seed [0]")
    parser.add_argument("--noise", default="field,legacy",
                        help="comma-separated noise profiles: the simulator's (field, legacy, low, none) or the benches' "
                             "(anisotropic: legacy's 2 / 6 mm white jitter across / along the view ray, no shared error) "
                             "[field,legacy]")
    parser.add_argument("--presses", type=int, default=None, help="presses per session [random 6-9]")
    parser.add_argument("--gross", default=None, metavar="K or K1-K2",
                        help="also run the same sessions with this many 1-3 cm gross errors added (uniform in K1-K2) and "
                             "print what they cost: (RMSE / oracle) with them over the same without")
    parser.add_argument("--methods", default=",".join(DEFAULT_METHODS), help="comma-separated methods [geometric,deterministic]")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    parser.add_argument("--latency", action="store_true",
                        help="time each estimate as the daemon calls it (presses 6…9 of 9-press sessions) instead of the accuracy table")


def run_benchmark(profile: str = "desk", sessions: int = 1000, seed: int = 0, methods=DEFAULT_METHODS,
                  noise: str = "field", presses: int | None = None, gross_span: tuple[int, int] = (0, 0)) -> dict:
    """Simulate ``sessions`` sessions under the noise profile ``noise``, estimate each with every
    method, return the figures (mm, deg). With ``gross_span`` the same sessions (same seed) each
    get K1…K2 gross errors of 1–3 cm (``with_gross_errors``), drawn from a second stream."""
    rng = np.random.default_rng(seed)
    gross_rng = np.random.default_rng([seed, 1])
    profile_noise = noise_profile(noise)
    estimators = {m: make_estimator(m, profile_noise) for m in methods}
    rows = {m: {"t": [], "r": [], "t_true": [], "r_true": [], "pstd": [], "rstd": [], "outliers": 0, "failures": 0, "seconds": 0.0} for m in methods}
    per_session_bounds = []
    truths_t, truths_r = [], []
    gross_total = 0
    good_total = 0
    gross_found = {m: 0 for m in methods}
    false_named = {m: 0 for m in methods}
    oracle_err = []
    for _ in range(sessions):
        sim = simulate_press_session(rng, placement=profile, noise=profile_noise, n_presses=presses)
        if gross_span[1] > 0:
            sim = with_gross_errors(sim, gross_rng, int(gross_rng.integers(gross_span[0], gross_span[1] + 1)), (0.01, 0.03))
        o = oracle.oracle_pose(sim)
        if o is not None:
            oracle_err.append(o.translation - sim.truth.translation)
        truths_t.append(sim.truth.translation)
        truths_r.append(sim.truth.rotation)
        per_session_bounds.append(bounds.session_bounds(sim))
        gross = set(int(i) for i in getattr(sim, "gross_indices", []) or [])
        gross_total += len(gross)
        good_total += len(sim.presses) - len(gross)
        for m, est in estimators.items():
            row = rows[m]
            t0 = time.perf_counter()
            try:
                e = est.estimate([p for i, p in enumerate(sim.presses) if i not in gross] if m == "geometric:inliers"
                                 else sim.presses)
            except HapticAlignError:
                row["failures"] += 1
                continue
            finally:
                row["seconds"] += time.perf_counter() - t0
            row["t"].append(e.pose.translation)
            row["r"].append(e.pose.rotation)
            row["t_true"].append(sim.truth.translation)
            row["r_true"].append(sim.truth.rotation)
            row["pstd"].append(e.position_std_m)
            row["rstd"].append(e.rotation_std_deg)
            row["outliers"] += len(e.outliers)
            gross_found[m] += len(gross & set(e.outliers))
            false_named[m] += len(set(e.outliers) - gross)
    out = {"profile": profile, "noise": noise, "presses": presses, "gross": list(gross_span), "sessions": sessions, "seed": seed, "methods": {}, "fisher": {},
           "oracle": {"distance_rmse_mm": float(np.sqrt(np.mean(np.sum(np.square(oracle_err), axis=1))) * 1000)
                      if oracle_err else float("nan"), "sessions": len(oracle_err)}}
    for m, row in rows.items():
        if not row["t"]:
            out["methods"][m] = {"failures": row["failures"]}
            continue
        table = metrics.pose_error_table(
            np.array(row["t"]), Rotation.concatenate(row["r"]), np.array(row["t_true"]), Rotation.concatenate(row["r_true"])
        )
        dist = metrics.summary(table["distance"] * 1000)
        pstd, rstd = np.array(row["pstd"], dtype=float), np.array(row["rstd"], dtype=float)
        # A method that reports no σ (zero or NaN) has no calibration to show.
        has_sigma = bool(np.all(np.isfinite(pstd)) and np.all(pstd > 0) and np.all(np.isfinite(rstd)) and np.all(rstd > 0))
        z_pos = table["position_signed"] / pstd if has_sigma else None
        z_rot = table["rotvec_deg"] / rstd if has_sigma else None
        out["methods"][m] = {
            "distance_mm": {k: dist[k] for k in ("rmse", "mean", "median", "p99.9", "max")},
            "position_rmse_mm": (metrics.rmse(table["position_signed"]) * 1000).tolist(),
            "rotation_euler_rmse_deg": metrics.rmse(table["euler_axis_deg"]).tolist(),
            "rotation_rotvec_rmse_deg": metrics.rmse(table["rotvec_deg"]).tolist(),
            "geodesic_rmse_deg": float(metrics.rmse(table["geodesic_deg"])),
            "sigma_ratio_position": metrics.rmse(z_pos).tolist() if has_sigma else None,
            "sigma_ratio_rotation": metrics.rmse(z_rot).tolist() if has_sigma else None,
            "failures": row["failures"],
            "outliers_reported": row["outliers"],
            "ms_per_session": 1000 * row["seconds"] / max(1, len(row["t"]) + row["failures"]),
            "x_oracle": dist["rmse"] / out["oracle"]["distance_rmse_mm"],
        }
    for m in rows:
        if m.startswith("geometric") and m != "geometric:inliers" and "distance_mm" in out["methods"][m]:
            out["methods"][m]["gross_errors_injected"] = gross_total
            out["methods"][m]["gross_errors_flagged"] = gross_found[m]
            # good presses named gross, per 1,000 good presses (sessions that failed count none)
            out["methods"][m]["false_exclusions"] = false_named[m]
            out["methods"][m]["false_exclusions_per_1000"] = 1000.0 * false_named[m] / max(1, good_total)
    out["fisher"] = bounds.summarise(per_session_bounds)
    return out


def run_latency(profile: str = "desk", sessions: int = 100, seed: int = 0, methods=DEFAULT_METHODS,
                min_presses: int = 6, max_presses: int = 9) -> dict:
    """Wall time (ms) of one ``estimate`` per press count, as the daemon runs it: on the first
    ``min_presses``…``max_presses`` presses of each simulated session, one call each (after one
    untimed warm-up call per method). p50 / p99 / max per press count and over all calls."""
    rng = np.random.default_rng(seed)
    sims = [simulate_press_session(rng, placement=profile, n_presses=max_presses) for _ in range(sessions)]
    out = {"profile": profile, "sessions": sessions, "seed": seed, "presses": [min_presses, max_presses], "methods": {}}
    for m in methods:
        est = make_estimator(m, NoiseProfile.default())
        try:
            est.estimate(sims[0].presses)
        except HapticAlignError:
            pass
        times: dict[int, list[float]] = {k: [] for k in range(min_presses, max_presses + 1)}
        failures = 0
        for sim in sims:
            for k in times:
                t0 = time.perf_counter()
                try:
                    est.estimate(sim.presses[:k])
                except HapticAlignError:
                    failures += 1
                times[k].append((time.perf_counter() - t0) * 1e3)

        def figures(v):
            return {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)), "max": float(np.max(v)), "n": len(v)}

        out["methods"][m] = {"by_presses": {str(k): figures(v) for k, v in times.items()},
                             "all": figures(np.concatenate(list(times.values()))), "failures": failures}
    return out


def format_latency(res: dict) -> str:
    lo, hi = res["presses"]
    lines = [f"estimate wall time, ms, on presses {lo}…{hi} of {res['sessions']} simulated '{res['profile']}' sessions "
             f"(seed {res['seed']}): p50 / p99 / max"]
    for m, r in res["methods"].items():
        cells = [f"{k}: {v['p50']:.2f} / {v['p99']:.2f} / {v['max']:.2f}" for k, v in r["by_presses"].items()]
        a = r["all"]
        lines.append(f"  {m:<18} all {a['p50']:.2f} / {a['p99']:.2f} / {a['max']:.2f} (n {a['n']}, failures {r['failures']}) | " + " | ".join(cells))
    return "\n".join(lines)


def _fmt3(v, digits=3) -> str:
    return " ".join(f"{x:.{digits}f}" for x in v)


def format_table(res: dict) -> str:
    lines = [
        f"estimators on {res['sessions']} simulated '{res['profile']}' sessions (seed {res['seed']}, noise profile "
        f"'{res.get('noise', 'field')}')",
        "distance error mm: RMSE mean median p99.9 | position RMSE mm (W x fwd, y left, z up) | "
        "rotation RMSE deg: Euler (paper, Unity x y z) | δθ (W x y z) | error/σ RMS pos, rot",
    ]
    for m, r in res["methods"].items():
        if "distance_mm" not in r:
            lines.append(f"  {m:<18} all {r['failures']} sessions failed")
            continue
        d = r["distance_mm"]
        lines.append(
            f"  {m:<18} {d['rmse']:.3f} {d['mean']:.3f} {d['median']:.3f} {d['p99.9']:.3f} | {_fmt3(r['position_rmse_mm'])} | "
            f"{_fmt3(r['rotation_euler_rmse_deg'], 4)} | {_fmt3(r['rotation_rotvec_rmse_deg'], 4)} | "
            + (f"{_fmt3(r['sigma_ratio_position'], 2)}, {_fmt3(r['sigma_ratio_rotation'], 2)}" if r["sigma_ratio_position"] else "no σ")
        )
        extra = (f"× oracle {r['x_oracle']:.3f}, failures {r['failures']}, outliers reported {r['outliers_reported']}, "
                 f"{r['ms_per_session']:.1f} ms/session")
        if "gross_errors_injected" in r:
            extra += (f", gross errors flagged {r['gross_errors_flagged']}/{r['gross_errors_injected']}, "
                      f"good presses named {r['false_exclusions']} ({r['false_exclusions_per_1000']:.1f} per 1,000)")
        lines.append(f"  {'':<18} {extra}")
    if "oracle" in res:
        lines.append(f"  oracle (true offset, inliers) distance RMSE {res['oracle']['distance_rmse_mm']:.3f} mm")
    for k, b in res["fisher"].items():
        lines.append(
            f"  bound ({bounds.BOUNDS[k][2]}) distance RMSE {b['distance_rmse_mm']:.3f} mm | position {_fmt3(b['position_rmse_mm'])} mm"
            f" | δθ {_fmt3(b['rotation_rotvec_rmse_deg'], 4)} deg"
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if args.sessions < 1:
        print("hapticalign bench estimators: error: --sessions must be ≥ 1", file=sys.stderr)
        return 2
    methods = tuple(m for m in args.methods.split(",") if m)
    if args.latency:
        res = run_latency(args.profile, args.sessions, args.seed, methods)
        print(json.dumps(res) if args.json else format_latency(res))
        return 0
    profiles = [n for n in args.noise.split(",") if n]
    results = {n: run_benchmark(args.profile, args.sessions, args.seed, methods, noise=n, presses=args.presses)
               for n in profiles}
    if args.gross:
        lo, _, hi = args.gross.partition("-")
        span = (int(lo), int(hi or lo))
        costs = {}
        for n in profiles:
            g = run_benchmark(args.profile, args.sessions, args.seed, methods, noise=n, presses=args.presses, gross_span=span)
            results[n]["with_gross"] = g
            costs[n] = {m: (g["methods"][m]["x_oracle"] / results[n]["methods"][m]["x_oracle"])
                        for m in methods if "x_oracle" in g["methods"].get(m, {}) and "x_oracle" in results[n]["methods"].get(m, {})}
    if args.json:
        print(json.dumps(results[profiles[0]] if len(profiles) == 1 else {"profiles": results}))
    else:
        print("\n".join(format_table(r) for r in results.values()))
        if args.gross:
            for n in profiles:
                g = results[n]["with_gross"]
                lines = [f"with {args.gross} gross errors of 1-3 cm per session ({n}): "
                         f"oracle (inliers) {g['oracle']['distance_rmse_mm']:.3f} mm"]
                for m, c in costs[n].items():
                    gm = g["methods"][m]
                    lines.append(f"  {m:<18} {gm['distance_mm']['rmse']:.3f} mm, × oracle {gm['x_oracle']:.3f}; gross cost "
                                 f"{c:.3f} (× oracle {gm['x_oracle']:.3f} over {results[n]['methods'][m]['x_oracle']:.3f} "
                                 f"clean); gross flagged {gm.get('gross_errors_flagged', '–')}/"
                                 f"{gm.get('gross_errors_injected', '–')}, presses named {gm['outliers_reported']}"
                                 + (f", good presses named {gm['false_exclusions_per_1000']:.1f} per 1,000"
                                    if "false_exclusions_per_1000" in gm else ""))
                print("\n".join(lines))
    return 0
