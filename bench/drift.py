"""``hapticalign bench drift``: the drift watch (daemon/drift_watch.py) on simulated check presses.

Each trial: one simulated user and device placement; a 9-press session calibrated with
``geometric``; then ``--quiet`` check presses with the device where it was (any alarm is a false
alarm), then the device bumped (``--bump-mm`` along a random direction, or ``--bump-deg`` about a
random axis through the device origin) and check presses until the alarm (``--max-after`` at most:
a miss). Check presses are measured as the simulator measures session presses, with a new draw of the
hand tracker's session noise per trial (its bias the same before and after the bump, and not the
calibration session's own).
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import Pose
from hapticalign.daemon.drift_watch import DEFAULT_BASELINE, DEFAULT_CAP, DEFAULT_H, DEFAULT_HV, DEFAULT_K, DEFAULT_KV, DriftWatch
from hapticalign.errors import HapticAlignError
from hapticalign.models.estimators import get_estimator


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--trials", type=int, default=100, help="simulated users / placements [100]")
    parser.add_argument("--quiet", type=int, default=50, help="check presses per trial with the device in place [50]")
    parser.add_argument("--max-after", type=int, default=30, help="check presses after the bump before it counts as missed [30]")
    parser.add_argument("--bump-mm", type=float, default=10.0, help="translation bump (mm) [10]")
    parser.add_argument("--bump-deg", type=float, default=2.0, help="rotation bump about the device origin (deg) [2]")
    parser.add_argument("--k", type=float, default=DEFAULT_K, help=f"CUSUM reference (d² units) [{DEFAULT_K}]")
    parser.add_argument("--h", type=float, default=DEFAULT_H, help=f"CUSUM alarm threshold [{DEFAULT_H}]")
    parser.add_argument("--kv", type=float, default=DEFAULT_KV, help=f"vector CUSUM reference (Mahalanobis length) [{DEFAULT_KV}]")
    parser.add_argument("--hv", type=float, default=DEFAULT_HV, help=f"vector CUSUM alarm threshold [{DEFAULT_HV}]")
    parser.add_argument("--baseline", type=int, default=DEFAULT_BASELINE, help=f"check presses of the baseline [{DEFAULT_BASELINE}]")
    parser.add_argument("--cap", type=float, default=DEFAULT_CAP, help=f"per-press d² cap [{DEFAULT_CAP}]")
    parser.add_argument("--seed", type=int, default=0, help="random seed [0]")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")


def _checks(rng, sn, truth: Pose, user, n: int):
    """``n`` check presses at the placement ``truth`` measured with the tracker noise ``sn`` (one
    SessionNoise for the whole use: the same tracking bias before and after a bump), as
    ``simulate_press_session`` measures its presses; places may repeat (no separation rule)."""
    from hapticalign.core import Press
    from hapticalign.sim_devices.physical import TouchKinematics
    from hapticalign.sim_devices.physical.motion import hmd_from_eye, sample_press_targets
    from hapticalign.sim_devices.physical.session import HEAD_MOVE_STD_M, HEAD_ROLL_STD_DEG

    out = []
    for tgt in sample_press_targets(rng, TouchKinematics(), truth, user, n, min_separation_m=0.0):
        f_true = tgt.T_W_F.translation
        hmd_true = hmd_from_eye(user, rng.normal(0.0, HEAD_MOVE_STD_M, 3), f_true, np.radians(rng.normal(0.0, HEAD_ROLL_STD_DEG)))
        f_meas, _ = sn.measure_fingertip(rng, tgt.T_W_F, hmd_true.translation)
        out.append(Press(hmd_position=sn.measure_hmd(rng, hmd_true).translation, fingertip_position=f_meas.translation,
                         pen_position=tgt.T_D_P.translation.copy(), pen_orientation=tgt.T_D_P.rotation))
    return out


def _bumped(truth: Pose, rng, mm: float, deg: float) -> Pose:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    if mm:
        return Pose(truth.rotation, truth.translation + axis * mm * 1e-3)
    # about the device origin, an axis in {D}: T_W_D' = T_W_D · Rot
    return truth @ Pose(Rotation.from_rotvec(np.radians(deg) * axis), np.zeros(3))


def run_benchmark(trials=100, quiet=50, max_after=30, bump_mm=10.0, bump_deg=2.0, k=DEFAULT_K, h=DEFAULT_H,
                  cap=DEFAULT_CAP, seed=0, kv=DEFAULT_KV, hv=DEFAULT_HV, baseline=DEFAULT_BASELINE) -> dict:
    from hapticalign.sim_devices.physical import NoiseProfile, sample_placement, sample_user, simulate_press_session

    rng = np.random.default_rng(seed)
    est = get_estimator("geometric")
    out = {"trials": 0, "quiet_presses": quiet, "max_after": max_after, "k": k, "h": h, "cap": cap, "kv": kv, "hv": hv, "baseline": baseline, "seed": seed,
           "false_alarms": 0, "failed_calibrations": 0, "bumps": {}}
    detect = {f"{bump_mm:g} mm": [], f"{bump_deg:g} deg": []}
    quiet_d2 = []
    for trial in range(trials):
        user = sample_user(rng)
        truth = sample_placement(rng, "desk", user=user)
        try:
            cal = est.estimate(simulate_press_session(rng, placement=truth, user=user, n_presses=9).presses)
        except HapticAlignError:
            out["failed_calibrations"] += 1
            continue
        out["trials"] += 1
        for label, (mm, deg) in ((f"{bump_mm:g} mm", (bump_mm, 0.0)), (f"{bump_deg:g} deg", (0.0, bump_deg))):
            watch = DriftWatch(cal, k=k, h=h, cap=cap, kv=kv, hv=hv, baseline=baseline)
            sn = NoiseProfile.default().sample_session(rng)
            false = False
            for press in _checks(rng, sn, truth, user, quiet):
                r = watch.check(press)
                quiet_d2.append(r.d2)
                false |= r.alarm
            out["false_alarms"] += false
            if false:
                continue   # a trial that alarmed already cannot time the bump
            n = None
            for i, press in enumerate(_checks(rng, sn, _bumped(truth, rng, mm, deg), user, max_after), 1):
                if watch.check(press).alarm:
                    n = i
                    break
            detect[label].append(n)
    for label, ns in detect.items():
        found = np.array([n for n in ns if n is not None], dtype=float)
        out["bumps"][label] = {
            "trials": len(ns), "missed": sum(n is None for n in ns),
            "presses_p50": float(np.median(found)) if len(found) else None,
            "presses_p95": float(np.percentile(found, 95)) if len(found) else None,
            "presses_max": int(found.max()) if len(found) else None,
        }
    d2 = np.array(quiet_d2)
    out["quiet_d2_mean"] = float(d2.mean()) if len(d2) else None
    out["quiet_d2_p99"] = float(np.percentile(d2, 99)) if len(d2) else None
    out["quiet_runs"] = 2 * out["trials"]
    return out


def format_table(res: dict) -> str:
    lines = [f"drift watch (CUSUM k={res['k']:g}, h={res['h']:g}, cap={res['cap']:g}; vector CUSUM kv={res['kv']:g}, hv={res['hv']:g}, baseline {res['baseline']}) on {res['trials']} simulated "
             f"users/placements (seed {res['seed']}, geometric 9-press calibrations, {res['failed_calibrations']} failed)",
             f"no bump: {res['false_alarms']} false alarms in {res['quiet_runs']} runs of {res['quiet_presses']} check presses "
             f"(d² mean {res['quiet_d2_mean']:.2f}, χ²₃ expects 3; p99 {res['quiet_d2_p99']:.1f}, χ²₃ 11.3)"]
    for label, b in res["bumps"].items():
        lines.append(f"bump {label}: flagged within p50 {b['presses_p50']}, p95 {b['presses_p95']}, max {b['presses_max']} "
                     f"check presses; missed {b['missed']} of {b['trials']} (max {res['max_after']})")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if args.trials < 1 or args.quiet < 0 or args.max_after < 1:
        print("hapticalign bench drift: error: --trials and --max-after must be ≥ 1, --quiet ≥ 0", file=sys.stderr)
        return 2
    res = run_benchmark(args.trials, args.quiet, args.max_after, args.bump_mm, args.bump_deg, args.k, args.h, args.cap,
                        args.seed, args.kv, args.hv, args.baseline)
    print(json.dumps(res) if args.json else format_table(res))
    return 0
