"""``hapticalign bench network``: the shipped networks on fresh sessions no network trained on,
against ``geometric``, the hybrid's own pre-fit and the oracle (``hapticalign.bench.oracle``).

Sessions: ``accuracy.simulate`` (the scoreboard's protocols) under one noise profile, with a seed
stream of their own (``[seed, 7000 + protocol]``), so they are neither the scoreboard's sessions
nor any training set's: ``desk`` = new users at new placements, ``paper`` = the paper's user at
its placements with fresh noise. Per method: distance RMSE (mm), geodesic RMSE (deg), ratio to
the oracle, σ z-RMS (position, rotation; 1 is honest) and, against ``geometric``, the paired
difference of squared distance errors with its standard error over sessions: a network "wins"
only where that difference is negative by more than two standard errors.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.bench import metrics, oracle
from hapticalign.errors import HapticAlignError
from hapticalign.models.estimators import get_estimator
from hapticalign.models.network import canonical, inputs
from hapticalign.models.network.runtime import SHIPPED_DIR

PREFIT = "gn pre-fit"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sessions", type=int, default=300, help="sessions per protocol [300]")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--profile", default="field", help="the simulator's noise profile [field]")
    p.add_argument("--protocols", default="desk,paper", help="comma-separated: desk, paper [desk,paper]")
    p.add_argument("--models", default=None, help="comma-separated .onnx paths [every shipped model]")
    p.add_argument("--json", default=None, help="also write the figures to this file")


def _prefit_estimates(sessions) -> tuple[np.ndarray, np.ndarray]:
    """The ``hybrid`` recipe's Gauss–Newton pre-fit alone (a zero correction), on the last 9 presses."""
    t, q = np.full((len(sessions), 3), np.nan), np.tile([0.0, 0.0, 0.0, 1.0], (len(sessions), 1))
    for i, s in enumerate(sessions):
        h, f, p, qq = inputs.press_arrays(s.presses[-inputs.MAX_PRESSES:])
        r, tt, _, _ = canonical.gn_fit(h[None], f[None], p[None], qq[None], np.array([len(h)]))
        t[i], q[i] = tt[0], Rotation.from_matrix(r[0]).as_quat()
    return t, q


def run_protocol(protocol: str, sessions, methods: dict) -> dict:
    truth_t = np.array([s.truth.translation for s in sessions])
    truth_q = np.array([s.truth.quat_xyzw for s in sessions])
    est = {}
    for name, e in methods.items():
        t = np.full((len(sessions), 3), np.nan)
        q = np.tile([0.0, 0.0, 0.0, 1.0], (len(sessions), 1))
        ps, rs = np.full_like(t, np.nan), np.full_like(t, np.nan)
        t0 = time.perf_counter()
        for i, s in enumerate(sessions):
            try:
                r = e.estimate(s.presses)
            except HapticAlignError:
                continue
            t[i], q[i] = r.pose.translation, r.pose.quat_xyzw
            if r.position_std_m is not None and r.rotation_std_deg is not None:
                ps[i], rs[i] = r.position_std_m, r.rotation_std_deg
        est[name] = (t, q, ps, rs, time.perf_counter() - t0)
    est[PREFIT] = (*_prefit_estimates(sessions), None, None, 0.0)
    est[oracle.ORACLE] = (*oracle.oracle_estimates(sessions), None, None, 0.0)
    orc = oracle.rmse_mm(est[oracle.ORACLE][0], truth_t)
    d_geo = np.linalg.norm(est["geometric"][0] - truth_t, axis=1) * 1000 if "geometric" in est else None
    out = {"sessions": len(sessions), "methods": {}}
    for name, (t, q, ps, rs, secs) in est.items():
        ok = np.all(np.isfinite(t), axis=1)
        d = np.linalg.norm(t - truth_t, axis=1) * 1000
        geo = metrics.geodesic_deg(Rotation.from_quat(q[ok]), Rotation.from_quat(truth_q[ok]))
        row = {"distance_rmse_mm": oracle.rmse_mm(t, truth_t), "geodesic_rmse_deg": float(np.sqrt(np.mean(geo**2))),
               "over_oracle": oracle.rmse_mm(t, truth_t) / orc, "failures": int((~ok).sum()), "seconds": round(secs, 2)}
        if ps is not None:
            row["z_rms_position"], row["z_rms_rotation"] = oracle.z_rms(t, q, ps, rs, truth_t, truth_q)
        if d_geo is not None and name != "geometric":
            both = ok & np.isfinite(d_geo)
            diff = d[both] ** 2 - d_geo[both] ** 2
            row["vs_geometric_mse_diff_mm2"] = float(diff.mean())
            row["vs_geometric_mse_diff_se_mm2"] = float(diff.std(ddof=1) / np.sqrt(len(diff)))
        out["methods"][name] = row
    return out


def run_benchmark(sessions: int, seed: int, profile: str, protocols, models) -> dict:
    from hapticalign.bench.accuracy import simulate

    methods = {"geometric": get_estimator("geometric")}
    for m in models:
        methods[f"network:{Path(m).stem}"] = get_estimator("network", model=str(m))
    res = {"profile": profile, "seed": seed, "protocols": {}}
    for k, proto in enumerate(("desk", "paper")):
        if proto in protocols:
            ss = simulate(proto, np.random.default_rng([seed, 7000 + k]), sessions, profile)
            res["protocols"][proto] = run_protocol(proto, ss, methods)
    return res


def format_result(res: dict) -> str:
    lines = []
    for proto, r in res["protocols"].items():
        lines.append(f"[{res['profile']} {proto}] {r['sessions']} fresh sessions (seed {res['seed']})")
        lines.append(f"  {'method':<16} {'dist mm':>8} {'geo °':>7} {'×oracle':>8} {'z pos':>6} {'z rot':>6}  vs geometric: Δ MSE mm² (± SE)")
        for name, m in r["methods"].items():
            z = (f"{m['z_rms_position']:6.2f} {m['z_rms_rotation']:6.2f}" if "z_rms_position" in m else f"{'–':>6} {'–':>6}")
            vs = (f"  {m['vs_geometric_mse_diff_mm2']:+8.2f} ± {m['vs_geometric_mse_diff_se_mm2']:.2f}"
                  if "vs_geometric_mse_diff_mm2" in m else "")
            lines.append(f"  {name:<16} {m['distance_rmse_mm']:8.3f} {m['geodesic_rmse_deg']:7.3f} {m['over_oracle']:8.3f} {z}{vs}")
    return "\n".join(lines)


def run(args) -> int:
    models = [Path(m) for m in args.models.split(",")] if args.models else sorted(SHIPPED_DIR.glob("*.onnx"))
    protocols = [p for p in args.protocols.split(",") if p]
    t0 = time.time()
    res = run_benchmark(args.sessions, args.seed, args.profile, protocols, models)
    res["seconds"] = round(time.time() - t0, 1)
    print(format_result(res))
    print(f"({res['seconds']:.0f} s)")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0
