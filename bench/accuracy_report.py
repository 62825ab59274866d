"""``bench accuracy``'s report: the markdown tables of docs/benchmarks.md, beside the paper's, and
the plots."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from hapticalign.bench import metrics, scoreboard
from hapticalign.bench.accuracy_tables import (NOISE_PRESSES, NOISE_SIZES_M, PAPER_NET, PAPER_T1, PAPER_T3, PAPER_T4,
                                               PAPER_T5, PAPER_T6, PAPER_T7, PAPER_T8, PROFILES, Condition, errors, rms)
from hapticalign.bench.bounds import BOUNDS
from hapticalign.bench.oracle import ORACLE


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
        "toward the edge of view, ±5 % gimbal gain; docs/simulation.md), `legacy` (the model before issue 19: "
        "mostly white jitter, 2/6 mm across/along the view ray, a small bias field, 1 % gross errors), `low` (about "
        "1 mm of white jitter, 0.5/1 mm across/along the ray, nothing systematic, no gross errors) and `anisotropic` "
        "(the benches' own, issue 27: legacy's 2/6 mm view-ray jitter with no bias and no field, a depth-based "
        "hand tracker's structure). The summary scoreboard shows all four; the detailed tables after it describe `field`. "
        f"Sessions: {s['main']} per protocol for the main tables, {s['cluster']} per cluster radius, {s['noise']} per "
        f"gross-error condition ({NOISE_PRESSES} presses each: {s['noise'] * len(NOISE_SIZES_M)} clean {NOISE_PRESSES}-press "
        "sessions, their reference, with the errors added, so the cost is measured on paired sessions). "
        "`geometric:matched` is the geometric fit given each profile's own tracker figures (what a lab that measured "
        "its tracker gets; `geometric` is told only the published hand-tracking figures, docs/estimators.md). Per-axis figures use the paper's (Unity) axes: x right, y up, z forward; rotation errors are "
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
        elif "geometric" in res["method_args"] and "desk" in res.get("main", {}):
            # trained on today's default: say, from this run's held-out desk sessions, whether it beats geometric
            # ("beats": its squared errors lower on average by more than two standard errors, sessions paired)
            desk = res["main"]["desk"]
            net, geo = scoreboard.figures(desk, name)["dist"], scoreboard.figures(desk, "geometric")["dist"]
            d2 = {m: np.sum((desk.results[m].t - desk.truth_t) ** 2, axis=1) for m in (name, "geometric")}
            diff = d2[name] - d2["geometric"]
            diff = diff[np.isfinite(diff)]
            verdict = "beats" if diff.mean() < -2 * diff.std(ddof=1) / np.sqrt(len(diff)) else "does not beat"
            out.append(f"`{name}` was trained on `{PROFILES[0]}` data of today's simulator ({data.get('groups')} "
                       f"groups, {data.get('split')} split; docs/network.md): on the held-out `desk` sessions here it "
                       f"{verdict} `geometric` ({net:.3f} mm against {geo:.3f} mm).")
    return ["", *out] if out else []
