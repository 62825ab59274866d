"""The summary scoreboard of ``hapticalign bench accuracy``: per noise profile and protocol, every
method beside the oracle fit and the two first-order bounds, with σ's honesty and what gross
errors cost (``hapticalign.bench.oracle``); one plot per profile.

Inputs are the ``Condition`` objects of ``hapticalign.bench.accuracy`` (``sessions``, ``results``
name → ``Result`` with ``t``, ``q``, ``pos_std``, ``rot_std``, ``outliers``).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.bench import metrics, oracle
from hapticalign.bench.oracle import ORACLE

# Paper Table 8 (distance RMSE mm; rx / ry / rz RMSE °), beside its rows on the `paper` protocol.
PAPER_T8 = {"network:paper": (2.726, 0.731, 0.368, 0.092), "deterministic": (30.854, 17.817, 4.648, 4.465)}


def _fmt(x, d=3) -> str:
    return "–" if x is None or not np.isfinite(x) else f"{x:.{d}f}"


def _table(header, rows) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return "\n".join(out + ["| " + " | ".join(r) + " |" for r in rows])


def figures(cond, name: str) -> dict:
    """Distance RMSE (mm), geodesic RMSE (deg), z-RMS (position, rotation), failures of one method."""
    r = cond.results[name]
    truth_t = np.array([s.truth.translation for s in cond.sessions])
    truth_q = np.array([s.truth.quat_xyzw for s in cond.sessions])
    ok = np.all(np.isfinite(r.t), axis=1)
    geo = metrics.geodesic_deg(Rotation.from_quat(r.q[ok]), Rotation.from_quat(truth_q[ok])) if ok.any() else np.array([np.nan])
    zp, zr = oracle.z_rms(r.t, r.q, r.pos_std, r.rot_std, truth_t, truth_q)
    return {"dist": oracle.rmse_mm(r.t, truth_t), "geo": float(np.sqrt(np.mean(geo**2))), "z_pos": zp, "z_rot": zr,
            "n": int(ok.sum()), "failures": int(r.failures)}


def outlier_naming(cond, name: str) -> tuple[int, int, int]:
    """(gross presses named, gross presses injected, good presses named) over a condition."""
    r = cond.results[name]
    if r.outliers is None:
        return 0, 0, 0
    found = injected = false = 0
    for s, out in zip(cond.sessions, r.outliers):
        g, o = set(s.gross_indices), set(out)
        found, injected, false = found + len(g & o), injected + len(g), false + len(o - g)
    return found, injected, false


def gross_costs(noise_conds: dict, name: str) -> dict:
    """Per gross condition (count, cm) → cost (``oracle.gross_cost``) against the clean key (0, 0)."""
    clean = noise_conds[(0, 0)]
    base = figures(clean, name)["dist"] / figures(clean, ORACLE)["dist"]
    return {k: oracle.gross_cost(figures(c, name)["dist"] / figures(c, ORACLE)["dist"], base)
            for k, c in noise_conds.items() if k != (0, 0)}


def pooled_gross_cost(noise_conds: dict, name: str, counts=(1, 2, 3)) -> float:
    """The cost of 1–3 gross errors (the issue's target range), all their sessions pooled:
    (method ÷ oracle RMSE over them) ÷ (the same on the clean sessions)."""
    def ratio(conds):
        t = np.concatenate([c.results[name].t for c in conds])
        to = np.concatenate([c.results[ORACLE].t for c in conds])
        truth = np.concatenate([[s.truth.translation for s in c.sessions] for c in conds])
        return oracle.rmse_mm(t, truth) / oracle.rmse_mm(to, truth)

    gross = [c for k, c in noise_conds.items() if k[0] in counts]
    return oracle.gross_cost(ratio(gross), ratio([noise_conds[(0, 0)]]))


def main_table(cond, fb: dict, methods: list[str], noise_conds: dict, paper_col: bool) -> str:
    """One protocol under one profile: every method, the oracle and the bounds."""
    orc = figures(cond, ORACLE)
    wb, fbnd = fb["known"]["distance_rmse_mm"], fb["known_full"]["distance_rmse_mm"]
    rows = []
    for m in methods + [ORACLE]:
        x = figures(cond, m)
        cost = pooled_gross_cost(noise_conds, m) if m != ORACLE else None
        p = PAPER_T8.get(m) if paper_col else None
        rows.append([f"`{m}`", str(x["n"]), _fmt(x["dist"]), _fmt(x["geo"]), _fmt(x["dist"] / orc["dist"], 2),
                     _fmt(x["dist"] / wb, 2), _fmt(x["dist"] / fbnd, 2), _fmt(x["z_pos"], 2), _fmt(x["z_rot"], 2),
                     _fmt(cost, 2), f"{p[0]:.3f} mm; {p[1]:.3f} / {p[2]:.3f} / {p[3]:.3f} °" if p else "–"])
    for key, label in (("known", "bound: white noise only, offset known"), ("known_full", "bound: full noise model, offset known"),
                       ("unknown_full", "bound: full noise model, offset unknown")):
        d = fb[key]["distance_rmse_mm"]
        rows.append([label, str(fb[key]["sessions"]), _fmt(d), _fmt(fb[key]["geodesic_rmse_deg"]), _fmt(d / orc["dist"], 2),
                     "–", "–", "–", "–", "–", "–"])
    return _table(["method", "sessions", "dist RMSE mm", "rotation RMSE ° (geodesic)", "× oracle", "× white bound",
                   "× full bound", "σ z-RMS pos", "σ z-RMS rot", "gross cost (1–3 errors)", "paper (Table 8: dist; rx / ry / rz)"], rows)


def gross_table(noise_conds: dict, methods: list[str]) -> str:
    """Gross errors: each condition's RMSE, × the inliers' floor, cost, the outliers named, σ z-RMS."""
    rows = []
    for key, cond in noise_conds.items():
        orc = figures(cond, ORACLE)["dist"]
        costs = {m: gross_costs(noise_conds, m) for m in methods}
        for m in methods:
            x = figures(cond, m)
            found, inj, false = outlier_naming(cond, m)
            label = "clean" if key == (0, 0) else f"{key[0]} × {key[1]} cm"
            rows.append([label, f"`{m}`", _fmt(x["dist"]), _fmt(orc), _fmt(x["dist"] / orc, 2),
                         "1 (reference)" if key == (0, 0) else _fmt(costs[m][key], 2),
                         f"{found} / {inj}" if inj else "–", str(false), _fmt(x["z_pos"], 2), _fmt(x["z_rot"], 2)])
    return _table(["gross errors", "method", "dist RMSE mm", "oracle (inliers) mm", "× oracle", "cost", "gross named",
                   "good presses named", "σ z-RMS pos", "σ z-RMS rot"], rows)


def cluster_table(cluster_conds: dict, methods: list[str]) -> str:
    rows = []
    for r, cond in cluster_conds.items():
        orc = figures(cond, ORACLE)["dist"]
        for m in methods:
            x = figures(cond, m)
            rows.append([f"{r * 100:.0f} cm", f"`{m}`", _fmt(x["dist"]), _fmt(orc), _fmt(x["dist"] / orc, 2),
                         _fmt(x["z_pos"], 2), _fmt(x["z_rot"], 2)])
    return _table(["cluster radius", "method", "dist RMSE mm", "oracle mm", "× oracle", "σ z-RMS pos", "σ z-RMS rot"], rows)


def plot_profile(pr: dict, methods: list[str], profile: str, path: Path) -> None:
    """Distance RMSE per method and the oracle, per protocol, with the bounds as lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    protos = list(pr["main"])
    fig, axes = plt.subplots(1, len(protos), figsize=(6 * len(protos), 4), squeeze=False)
    names = methods + [ORACLE]
    for ax, proto in zip(axes[0], protos):
        cond, fb = pr["main"][proto], pr["fisher"][proto]
        vals = [figures(cond, m)["dist"] for m in names]
        ax.bar(range(len(names)), vals, color=["tab:gray" if m == ORACLE else "tab:blue" for m in names])
        for key, style, label in (("known", ":", "white-noise bound"), ("known_full", "--", "full-noise bound")):
            ax.axhline(fb[key]["distance_rmse_mm"], ls=style, color="tab:red", label=label)
        ax.set_xticks(range(len(names)), names, rotation=20, fontsize=8)
        ax.set_yscale("log")
        ax.set_ylabel("distance RMSE (mm)")
        ax.set_title(f"profile {profile}, protocol {proto}")
        ax.grid(True, which="both", axis="y", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def section(res: dict, methods: list[str], img_dir: Path) -> list[str]:
    """The markdown of the summary scoreboard, every profile (plots written into ``img_dir``)."""
    parts = ["## Scoreboard — every noise profile, beside the oracle and the bounds", "",
             "*Oracle*: the rigid fit (Kabsch) with the user's true fingertip offset on the presses without a gross "
             "error: what the simulated error leaves to any method. *White bound*: the first-order Fisher bound for the "
             "white part of the fingertip noise alone; *full bound*: with the shared bias and field too (neither has "
             "the gimbal's error or the grip's variation, which the oracle does obey). σ z-RMS: RMS of error/σ per axis "
             "(1 honest; below 1 σ too large). Gross cost: (RMSE ÷ oracle) on the sessions with 1–3 gross errors of "
             "1–3 cm among 9 presses, pooled, over the same on clean 9-press sessions (1.15 = the gross errors cost "
             "15 %); each condition, 4 and 5 errors too, in the gross-error tables."]
    for prof, pr in res["profiles"].items():
        png = f"scoreboard_{prof}.png"
        plot_profile(pr, methods, prof, img_dir / png)
        parts += ["", f"### Profile `{prof}`", ""]
        for proto in pr["main"]:
            parts += [f"#### Protocol `{proto}`", "", main_table(pr["main"][proto], pr["fisher"][proto], methods,
                                                             pr["noise"][proto], proto == "paper"), ""]
        parts += [f"#### Gross errors, protocol `desk` (9 presses per session)", "", gross_table(pr["noise"]["desk"], methods), "",
                  f"#### Clustered presses, protocol `desk`", "", cluster_table(pr["clusters"]["desk"], methods), "",
                  f"![profile {prof}](img/{png})"]
    return parts
