"""``hapticalign bench grip``: what a known grip buys, and whether a grip profile's σ is honest.

1. Offset known to ``--prior-mm`` (1 mm): ``geometric`` with the prior centred on the simulated
   user's true fingertip offset plus an error drawn at that σ, on 9-press sessions with clean
   (``NoiseProfile.low``) and noisy (``NoiseProfile.default``) hand tracking. RMSE of the distance
   and of the rotation (geodesic) against the known-offset Fisher floor (``known_bounds``: ``white``,
   the independent errors; ``full``, with the tracker's shared bias: the floor of a noisy session),
   and the same ratio for ``geometric_matched`` (the same fit told the profile's own tracker
   figures, bench/estimators.py ``matched_tracker``: on clean sessions a tracker without
   systematic error) and for Kabsch on the true offset (only the pose to estimate).
2. Profile honesty: per simulated user, ``--profile-sessions`` noisy sessions estimated with the
   default prior, each one's own evidence (``session_evidence``: the prior taken out) combined by
   daemon/calibration/grip_profile.py after 1, 3 and all of them, as the daemon does; the RMS over users
   and axes of (profile mean − true offset) / profile σ should be ≤ 1 (honest), and its σ after one
   session is quoted.
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.bench.estimators import matched_tracker
from hapticalign.core import pose_error
from hapticalign.daemon.calibration.grip_profile import combine, grip_rotation_of, session_evidence
from hapticalign.errors import HapticAlignError
from hapticalign.models.estimators import fisher_bound, get_estimator
from hapticalign.models.estimators.closed_form import kabsch
from hapticalign.models.estimators.geometric import GeometricEstimator
from hapticalign.sim_devices.physical import NoiseProfile, sample_user, simulate_press_session


def known_bounds(sim, prior_std_m: float | None = None) -> dict | None:
    """Known-offset Fisher floors of one simulated session (6×6, δθ rad, δt m): ``white`` (the
    tracker's white error and the user's press-to-press grip variation, ``press_offset_std_m``,
    which no known mean offset removes) and ``full`` (the same plus the tracker's shared bias, as
    bench/bounds.py's ``known_full``). Without the grip variation the floor of a clean session is
    one no estimator can reach: Kabsch on the true mean offset lands at 2.4× it. With
    ``prior_std_m``, also ``white_prior`` and ``full_prior``: the same floors when the offset is
    known only to that σ per axis (a Gaussian prior), which is what a grip profile gives: a prior
    1 mm off moves the fit by about 1 mm, which no estimator can tell from the presses."""
    hmd = np.array([p.hmd_position for p in sim.presses])
    grip = np.eye(3) * float(sim.user.press_offset_std_m) ** 2
    white = np.array([sim.noise.fingertip_white_covariance(h, f) + grip for h, f in zip(hmd, sim.true_fingertips_W)])
    shared = sim.noise.fingertip_bias_joint_covariance(hmd, sim.true_fingertips_W)
    o = sim.user.fingertip_offset_P
    try:
        out = {"white": fisher_bound(sim.presses, sim.truth, white, offset_known=True, offset_P=o),
               "full": fisher_bound(sim.presses, sim.truth, white, offset_known=True, offset_P=o, bias_covariance=shared)}
        if prior_std_m is not None:
            prior = np.full(3, prior_std_m)
            out["white_prior"] = fisher_bound(sim.presses, sim.truth, white, offset_known=False, offset_P=o,
                                              offset_prior_std_m=prior)
            out["full_prior"] = fisher_bound(sim.presses, sim.truth, white, offset_known=False, offset_P=o,
                                             offset_prior_std_m=prior, bias_covariance=shared)
        return out
    except HapticAlignError:
        return None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--sessions", type=int, default=300, help="sessions per noise profile [300]")
    parser.add_argument("--prior-mm", type=float, default=1.0, help="σ of the known offset per axis (mm) [1]")
    parser.add_argument("--users", type=int, default=40, help="users for the profile honesty part [40]")
    parser.add_argument("--profile-sessions", type=int, default=6, help="sessions per user for the profile [6]")
    parser.add_argument("--seed", type=int, default=0, help="random seed [0]")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")


def _ratios(rows, bounds) -> dict:
    dt = np.array([r[0] for r in rows])
    ang = np.array([r[1] for r in rows])
    out = {"distance_rmse_mm": float(np.sqrt(np.mean(dt**2)) * 1000), "rotation_rmse_deg": float(np.sqrt(np.mean(ang**2)))}
    for key in ("white", "full", "white_prior", "full_prior"):
        c = np.array([b[key] for b in bounds])
        d = np.sqrt(np.mean(np.trace(c[:, 3:, 3:], axis1=1, axis2=2)))
        r = np.degrees(np.sqrt(np.mean(np.trace(c[:, :3, :3], axis1=1, axis2=2))))
        out[f"distance_ratio_{key}"] = out["distance_rmse_mm"] / (d * 1000)
        out[f"rotation_ratio_{key}"] = out["rotation_rmse_deg"] / r
    return out


def known_offset(sessions: int, prior_mm: float, seed: int) -> dict:
    out = {}
    for label, noise in (("clean", NoiseProfile.low()), ("noisy", NoiseProfile.default())):
        rng = np.random.default_rng(seed)
        geo, mat, cen, kab, bounds, failed = [], [], [], [], [], 0
        tracker = matched_tracker(noise)
        for _ in range(sessions):
            sim = simulate_press_session(rng, noise=noise, n_presses=9)
            b = known_bounds(sim, prior_mm * 1e-3)
            o = np.asarray(sim.user.fingertip_offset_P, dtype=float)
            prior = o + rng.normal(0.0, prior_mm * 1e-3, 3)
            prior_std = np.full(3, prior_mm * 1e-3)
            try:
                est = GeometricEstimator(offset_prior_P=prior, offset_prior_std_m=prior_std).estimate(sim.presses)
                matched = GeometricEstimator(noise=tracker, offset_prior_P=prior, offset_prior_std_m=prior_std).estimate(sim.presses)
                centred = GeometricEstimator(offset_prior_P=o, offset_prior_std_m=prior_std).estimate(sim.presses)
            except HapticAlignError:
                failed += 1
                continue
            if b is None:
                continue
            a = np.array([p.pen_position + p.pen_orientation.apply(o) for p in sim.presses])
            k = kabsch(a, np.array([p.fingertip_position for p in sim.presses]))
            dpos, ang = pose_error(est.pose, sim.truth)
            geo.append((np.linalg.norm(dpos), ang))
            dpos, ang = pose_error(matched.pose, sim.truth)
            mat.append((np.linalg.norm(dpos), ang))
            dpos, ang = pose_error(centred.pose, sim.truth)
            cen.append((np.linalg.norm(dpos), ang))
            dpos, ang = pose_error(k, sim.truth)
            kab.append((np.linalg.norm(dpos), ang))
            bounds.append(b)
        out[label] = {"sessions": len(geo), "failed": failed, "geometric": _ratios(geo, bounds), "geometric_matched": _ratios(mat, bounds),
                      "geometric_prior_on_truth": _ratios(cen, bounds), "kabsch_true_offset": _ratios(kab, bounds)}
    return out


def profile_honesty(users: int, per_user: int, seed: int) -> dict:
    """Per simulated user, ``per_user`` noisy sessions estimated by ``geometric`` with the default
    prior, each one's own evidence on the offset and its grip rotation combined as the daemon does
    (daemon/calibration/grip_profile.py); the RMS z of (profile − truth)/σ after 1, 3 and all sessions, for
    the offset and for the rotation. Then one more session of that user by ``deterministic``,
    with the nominal grip, with the profile of all ``per_user`` sessions (offset and rotation),
    and with the user's true grip: distance RMSE (mm) and geodesic rotation RMSE (deg)."""
    rng = np.random.default_rng(seed + 1)
    est = get_estimator("geometric")
    counts = sorted({1, min(3, per_user), per_user})
    z = {k: [] for k in counts}
    zr = {k: [] for k in counts}
    std1, rstd1 = [], []
    det = {"nominal": [], "profile": [], "true_grip": []}
    for _ in range(users):
        user = sample_user(rng)
        o = np.asarray(user.fingertip_offset_P, dtype=float)
        r_true = user.fingertip_rotation_P.inv()            # R_F_P
        got = []
        for _ in range(per_user):
            sim = simulate_press_session(rng, user=user, n_presses=9)
            try:
                e = est.estimate(sim.presses)
            except HapticAlignError:
                continue
            # as the daemon adds a session: its own evidence, the estimator's prior taken out
            own = session_evidence(e.extras["fingertip_offset_P"], e.extras["fingertip_offset_std_m"], est.o_prior, est.o_std)
            if own is None:
                continue
            q, rsd = grip_rotation_of(sim.presses, e)
            got.append({"offset_P": own[0].tolist(), "std_m": own[1].tolist(), "rotation_F_P": q.tolist(),
                        "rotation_std_deg": rsd.tolist()})
        for k in counts:
            if len(got) >= k:
                p = combine(got[:k])
                z[k].extend(((np.array(p["mean_m"]) - o) / np.array(p["std_m"])).tolist())
                dr = (r_true * Rotation.from_quat(p["rotation_F_P"]).inv()).as_rotvec(degrees=True)
                zr[k].extend((dr / np.array(p["rotation_std_deg"])).tolist())
                if k == 1:
                    std1.append(p["std_m"])
                    rstd1.append(p["rotation_std_deg"])
        if len(got) < per_user:
            continue
        p = combine(got)
        sim = simulate_press_session(rng, user=user, n_presses=9)
        for key, opts in (("nominal", {}), ("profile", {"offset_P": p["mean_m"], "rotation_F_P": p["rotation_F_P"]}),
                          ("true_grip", {"offset_P": o, "rotation_F_P": r_true.as_quat()})):
            dpos, ang = pose_error(get_estimator("deterministic", **opts).estimate(sim.presses).pose, sim.truth)
            det[key].append((float(np.linalg.norm(dpos)), float(ang)))

    def rms(v):
        return float(np.sqrt(np.mean(np.square(v)))) if len(v) else float("nan")

    return {"users": users, "sessions_per_user": per_user,
            "z_rms": {str(k): rms(v) for k, v in z.items() if v},
            "rotation_z_rms": {str(k): rms(v) for k, v in zr.items() if v},
            "one_session_std_mm_median": (np.median(std1, axis=0) * 1000).tolist() if std1 else None,
            "one_session_rotation_std_deg_median": np.median(rstd1, axis=0).tolist() if rstd1 else None,
            "deterministic": {k: {"users": len(v), "distance_rmse_mm": rms([x[0] for x in v]) * 1000,
                                  "rotation_rmse_deg": rms([x[1] for x in v])} for k, v in det.items()}}


def format_table(res: dict) -> str:
    lines = [f"known grip: geometric with the fingertip offset known to {res['prior_mm']:g} mm per axis, 9-press sessions (seed {res['seed']})",
             "floors: white / full = offset known exactly (white errors; plus the tracker's shared bias); "
             "white_prior / full_prior = offset known to the prior's σ",
             "profile   sessions  method                    distance mm  ×white  ×full  ×white_prior  ×full_prior  "
             "rotation °  ×white  ×full  ×white_prior  ×full_prior"]
    for label in ("clean", "noisy"):
        r = res["known_offset"][label]
        for m in ("geometric", "geometric_matched", "geometric_prior_on_truth", "kabsch_true_offset"):
            x = r[m]
            lines.append(f"{label:<9} {r['sessions']:>8}  {m:<25} {x['distance_rmse_mm']:>11.2f}  {x['distance_ratio_white']:>6.2f}  "
                         f"{x['distance_ratio_full']:>5.2f}  {x['distance_ratio_white_prior']:>12.2f}  {x['distance_ratio_full_prior']:>11.2f}  "
                         f"{x['rotation_rmse_deg']:>10.3f}  {x['rotation_ratio_white']:>6.2f}  {x['rotation_ratio_full']:>5.2f}  "
                         f"{x['rotation_ratio_white_prior']:>12.2f}  {x['rotation_ratio_full_prior']:>11.2f}")
    p = res["profile"]
    lines.append(f"grip profile over {p['users']} users × {p['sessions_per_user']} noisy sessions: RMS z of (mean − true)/σ, offset "
                 + ", ".join(f"{k} session(s) {v:.2f}" for k, v in p["z_rms"].items())
                 + "; rotation " + ", ".join(f"{k} session(s) {v:.2f}" for k, v in p["rotation_z_rms"].items()))
    lines.append("  σ after one session (median, {P} x, y, z): offset "
                 + ", ".join(f"{v:.1f}" for v in p["one_session_std_mm_median"]) + " mm; rotation "
                 + ", ".join(f"{v:.1f}" for v in p["one_session_rotation_std_deg_median"]) + "°")
    lines.append("deterministic on one more session per user: " + "; ".join(
        f"{k} grip {v['distance_rmse_mm']:.2f} mm, {v['rotation_rmse_deg']:.2f}° (n {v['users']})"
        for k, v in p["deterministic"].items()))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if args.sessions < 1 or args.users < 1 or args.profile_sessions < 1 or args.prior_mm <= 0:
        print("hapticalign bench grip: error: --sessions, --users, --profile-sessions ≥ 1 and --prior-mm > 0", file=sys.stderr)
        return 2
    res = {"prior_mm": args.prior_mm, "seed": args.seed,
           "known_offset": known_offset(args.sessions, args.prior_mm, args.seed),
           "profile": profile_honesty(args.users, args.profile_sessions, args.seed)}
    print(json.dumps(res) if args.json else format_table(res))
    return 0
