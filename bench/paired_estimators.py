"""Paired comparison of one estimator in two checkouts on the same simulated sessions.

A ratio of RMSEs between two runs of ``bench estimators`` with different seeds varies by a few
per cent from the sessions alone; run on the *same* sessions, the spread that matters is that of
the per-session differences, which is much smaller. So each checkout runs

    python -m hapticalign.bench.paired_estimators run --out A.json [--noise ...] [--sessions N]

from its own root (the sessions come from the simulator with the seed, clean and with 1–3 gross
errors as ``bench estimators --gross`` adds them, ``with_gross_errors``), writing per session the
squared distance error of each method, its error/σ per axis and the good presses it named gross;
then

    python -m hapticalign.bench.paired_estimators compare A.json B.json

prints, per profile, method and clean / gross, B's RMSE over A's with its standard error (delta
method on the per-session squared errors: with aᵢ, bᵢ the squared errors of session i and
R² = b̄/ā, Var(log R) ≈ ¼·Var(bᵢ/b̄ − aᵢ/ā)/n), how many standard errors B lies above A, both
runs' × oracle, σ z-RMS and false exclusions per 1,000 good presses. It refuses to compare runs
whose sessions differ (a fingerprint of every session's fingertip positions), so the simulator
must be the same in both checkouts; runs of different lengths are compared on the sessions they
share (the first ones: each profile's sessions come from one seeded stream, in order).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import sys

import numpy as np

from hapticalign.bench import oracle
from hapticalign.bench.estimators import make_estimator, noise_profile, with_gross_errors
from hapticalign.errors import HapticAlignError
from hapticalign.sim_devices.physical import simulate_press_session

DEFAULT_NOISE = "field,legacy,low,anisotropic"
DEFAULT_METHODS = "geometric,geometric:white"


def run_profile(noise: str, sessions: int, seed: int, methods, gross_span=(1, 3), presses: int | None = 9,
                placement: str = "desk") -> dict:
    """Per-session figures of ``methods`` on ``sessions`` sessions of profile ``noise``, each clean
    and with K1–K2 gross errors of 1–3 cm (the random streams of ``bench estimators``)."""
    rng = np.random.default_rng(seed)
    gross_rng = np.random.default_rng([seed, 1])
    profile = noise_profile(noise)
    estimators = {m: make_estimator(m, profile) for m in methods}
    prints = []
    out = {kind: {"oracle_sq": [], "good": [], "methods": {m: {"sq": [], "z_pos": [], "z_rot": [], "false": [],
                                                                   "failures": 0} for m in methods}}
           for kind in ("clean", "gross")}
    for _ in range(sessions):
        sim = simulate_press_session(rng, placement=placement, noise=profile, n_presses=presses)
        gross_sim = with_gross_errors(sim, gross_rng, int(gross_rng.integers(gross_span[0], gross_span[1] + 1)), (0.01, 0.03))
        digest = hashlib.sha256()
        for kind, s in (("clean", sim), ("gross", gross_sim)):
            digest.update(np.array([p.fingertip_position for p in s.presses]).tobytes())
            bad = set(int(i) for i in s.gross_indices)
            o = oracle.oracle_pose(s)
            rec = out[kind]
            rec["oracle_sq"].append(float(np.sum((o.translation - s.truth.translation) ** 2)) if o is not None else float("nan"))
            rec["good"].append(len(s.presses) - len(bad))
            for m, est in estimators.items():
                r = rec["methods"][m]
                try:
                    e = est.estimate(s.presses)
                except HapticAlignError:
                    r["failures"] += 1
                    r["sq"].append(float("nan"))
                    r["z_pos"].append([float("nan")] * 3)
                    r["z_rot"].append([float("nan")] * 3)
                    r["false"].append(0)
                    continue
                d = e.pose.translation - s.truth.translation
                dth = (e.pose.rotation * s.truth.rotation.inv()).as_rotvec(degrees=True)
                r["sq"].append(float(d @ d))
                r["z_pos"].append((d / e.position_std_m).tolist())
                r["z_rot"].append((dth / e.rotation_std_deg).tolist())
                r["false"].append(len(set(e.outliers) - bad))
        prints.append(digest.hexdigest()[:16])
    return {"noise": noise, "sessions": sessions, "seed": seed, "presses": presses, "gross": list(gross_span),
            "fingerprints": prints, **out}


def _first(p: dict, n: int) -> dict:
    """The profile's run cut to its first ``n`` sessions (a run of fewer sessions with the same
    seed has exactly those: each profile's sessions come from one stream, in order)."""
    cut = {"oracle_sq": None, "good": None}
    out = {k: v for k, v in p.items() if k not in ("clean", "gross")}
    out["fingerprints"] = p["fingerprints"][:n]
    for kind in ("clean", "gross"):
        rec = p[kind]
        out[kind] = {k: rec[k][:n] for k in cut}
        out[kind]["methods"] = {m: {**{k: r[k][:n] for k in ("sq", "z_pos", "z_rot", "false")},
                                    "failures": int(np.sum(~np.isfinite(np.array(r["sq"][:n]))))}
                                for m, r in rec["methods"].items()}
    return out


def paired_ratio(a, b) -> tuple[float, float]:
    """(RMSE of b over RMSE of a, its standard error) from per-session squared errors, over the
    sessions where both are finite (module doc)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    ok = np.isfinite(a) & np.isfinite(b)
    a, b = a[ok], b[ok]
    ma, mb = a.mean(), b.mean()
    ratio = float(np.sqrt(mb / ma))
    if len(a) < 2:
        return ratio, float("nan")
    var_log = 0.25 * np.var(b / mb - a / ma, ddof=1) / len(a)
    return ratio, ratio * float(np.sqrt(var_log))


def figures(rec: dict, m: str) -> dict:
    """× oracle, σ z-RMS per axis (position, rotation), false exclusions per 1,000 good presses."""
    r = rec["methods"][m]
    sq, osq = np.array(r["sq"]), np.array(rec["oracle_sq"])
    ok = np.isfinite(sq) & np.isfinite(osq)
    return {"x_oracle": float(np.sqrt(sq[ok].mean() / osq[ok].mean())),
            "z_pos": np.sqrt(np.nanmean(np.square(r["z_pos"]), axis=0)).tolist(),
            "z_rot": np.sqrt(np.nanmean(np.square(r["z_rot"]), axis=0)).tolist(),
            "false_per_1000": 1000.0 * sum(r["false"]) / max(1, sum(rec["good"])), "failures": r["failures"]}


def compare(a: dict, b: dict) -> list[str]:
    lines = ["profile      method              kind   B/A RMSE ± se   (SEs)  | × oracle A → B | "
             "σ z-RMS pos B | false/1000 A → B"]
    for noise, pa in a["profiles"].items():
        pb = b["profiles"].get(noise)
        if pb is None:
            continue
        n = min(len(pa["fingerprints"]), len(pb["fingerprints"]))
        pa, pb = _first(pa, n), _first(pb, n)
        if pa["fingerprints"] != pb["fingerprints"]:
            raise SystemExit(f"paired_estimators: the '{noise}' sessions differ between the runs (not the same simulator/seed)")
        lines.append(f"{noise}: {n} sessions, paired")
        for m in pa["clean"]["methods"]:
            if m not in pb["clean"]["methods"]:
                continue
            for kind in ("clean", "gross"):
                ratio, se = paired_ratio(pa[kind]["methods"][m]["sq"], pb[kind]["methods"][m]["sq"])
                fa, fb = figures(pa[kind], m), figures(pb[kind], m)
                lines.append(f"{noise:<12} {m:<19} {kind:<6} {ratio:.3f} ± {se:.3f} ({(ratio - 1) / se if se > 0 else 0.0:+5.1f}) | "
                             f"{fa['x_oracle']:.3f} → {fb['x_oracle']:.3f} | "
                             + " ".join(f"{z:.2f}" for z in fb["z_pos"])
                             + f" | {fa['false_per_1000']:.1f} → {fb['false_per_1000']:.1f}")
            cost = figures(pb["gross"], m)["x_oracle"] / figures(pb["clean"], m)["x_oracle"]
            lines.append(f"{noise:<12} {m:<19} B's gross cost (× oracle gross / clean) {cost:.3f}")
    return lines


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hapticalign.bench.paired_estimators", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="per-session figures of this checkout's estimators")
    r.add_argument("--out", required=True)
    r.add_argument("--noise", default=DEFAULT_NOISE)
    r.add_argument("--methods", default=DEFAULT_METHODS)
    r.add_argument("--sessions", type=int, default=1000)
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--presses", type=int, default=9, help="presses per session [9]; 0: random 6-9")
    c = sub.add_parser("compare", help="B against A, paired")
    c.add_argument("a")
    c.add_argument("b")
    args = parser.parse_args(argv)
    if args.command == "run":
        methods = [m for m in args.methods.split(",") if m]
        res = {"profiles": {n: run_profile(n, args.sessions, args.seed, methods, presses=args.presses or None)
                            for n in args.noise.split(",") if n}}
        with open(args.out, "w", encoding="utf-8") as fh:
            json.dump(res, fh)
        return 0
    with open(args.a, encoding="utf-8") as fa, open(args.b, encoding="utf-8") as fb:
        print("\n".join(compare(json.load(fa), json.load(fb))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
