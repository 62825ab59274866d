"""``hapticalign bench drift``: the drift watch (daemon/calibration/drift_watch.py) on simulated check presses.

Each trial: one simulated user and device placement; a 9-press session calibrated with
``geometric``; then ``--quiet`` check presses with the device where it was (any alarm is a false
alarm), then the device bumped (``--bump-mm`` along a random direction, or ``--bump-deg`` about a
random axis through ``--pivot``: ``base``, the middle of the Touch's base on the table, where a
knock turns it, or ``origin``, the OpenHaptics origin in the middle of the workspace, the smallest
lever) and check presses until the alarm (``--max-after`` at most: a miss). Check presses are
measured as the simulator measures session presses (the ``field`` noise profile), with a new draw
of the hand tracker's session noise per trial (its bias and field the same before and after the
bump, and not the calibration session's own). The output gives, per bump, how far it moved the
fingertips of the check presses after it (mm), so a miss can be read against the noise.

Refinement (daemon/calibration/check_refine.py): a refiner follows each watch as the daemon's does; at the end of
the quiet presses the pose is estimated again from the session's presses and the check presses it
folded in, and its distance error against the simulated truth is compared with the session's own
(the check presses' tracker bias is not the session's: a later use of the headset, the harder
case). After the bump: how many of the bump's check presses were folded in before the alarm, and
how many remain folded once the alarm came (the refiner takes out every press from the change point
the alarm names on: none should remain), counted both against that change point and against the
bump itself (the simulator's truth), with how far the named change point lies from the bump.
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import Pose, pose_error
from hapticalign.daemon.calibration.check_refine import CheckRefiner
from hapticalign.daemon.calibration.drift_watch import DEFAULT_GATE, DEFAULT_H, DEFAULT_H_NOISE, DEFAULT_K, DriftWatch
from hapticalign.errors import HapticAlignError
from hapticalign.models.estimators import get_estimator
from hapticalign.core import Press
from hapticalign.sim_devices.physical import NoiseProfile, sample_placement, sample_user, simulate_press_session
from hapticalign.sim_devices.physical.kinematics import ELBOW_OFFSET_RAD, LOWER_ARM_M, TABLE_Y_M, UPPER_ARM_M, TouchKinematics
from hapticalign.sim_devices.physical.motion import hmd_from_eye, sample_press_targets
from hapticalign.sim_devices.physical.session import HEAD_MOVE_STD_M, HEAD_ROLL_STD_DEG


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--trials", type=int, default=100, help="simulated users / placements [100]")
    parser.add_argument("--quiet", type=int, default=50, help="check presses per trial with the device in place [50]")
    parser.add_argument("--max-after", type=int, default=30, help="check presses after the bump before it counts as missed [30]")
    parser.add_argument("--bump-mm", type=float, default=10.0, help="translation bump (mm) [10]")
    parser.add_argument("--bump-deg", type=float, default=2.0, help="rotation bump (deg) [2]")
    parser.add_argument("--pivot", choices=("base", "origin"), default="base",
                        help="what the rotation bump turns about: the base on the table, or the OpenHaptics origin [base]")
    parser.add_argument("--h", type=float, default=DEFAULT_H, help=f"change statistic's alarm threshold (χ²₆ units) [{DEFAULT_H}]")
    parser.add_argument("--gate", type=float, default=DEFAULT_GATE, help=f"d² over which a press is kept out of the model [{DEFAULT_GATE}]")
    parser.add_argument("--k", type=float, default=DEFAULT_K, help=f"innovation CUSUM reference (d² units) [{DEFAULT_K}]")
    parser.add_argument("--h-noise", type=float, default=DEFAULT_H_NOISE, help=f"innovation CUSUM threshold [{DEFAULT_H_NOISE}]")
    parser.add_argument("--seed", type=int, default=0, help="random seed [0]")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")


def _checks(rng, sn, truth: Pose, user, n: int):
    """``n`` check presses at the placement ``truth`` measured with the tracker noise ``sn`` (one
    SessionNoise for the whole use: the same tracking bias before and after a bump), as
    ``simulate_press_session`` measures its presses; places may repeat (no separation rule)."""
    out = []
    for tgt in sample_press_targets(rng, TouchKinematics(), truth, user, n, min_separation_m=0.0):
        f_true = tgt.T_W_F.translation
        hmd_true = hmd_from_eye(user, rng.normal(0.0, HEAD_MOVE_STD_M, 3), f_true, np.radians(rng.normal(0.0, HEAD_ROLL_STD_DEG)))
        f_meas, _ = sn.measure_fingertip(rng, tgt.T_W_F, hmd_true.translation)
        out.append(Press(hmd_position=sn.measure_hmd(rng, hmd_true).translation, fingertip_position=f_meas.translation,
                         pen_position=tgt.T_D_P.translation.copy(), pen_orientation=tgt.T_D_P.rotation))
    return out


def base_pivot_D() -> np.ndarray:
    """The middle of the Touch's base on the table, in {D} (m): below the waist axis (through the
    shoulder), at the simulated table's height."""
    # upper arm straight up, lower arm straight down: the gimbal centre sits on the waist axis
    up_down = TouchKinematics().positions([[0.0, np.pi / 2, -np.pi - ELBOW_OFFSET_RAD, 0.0, 0.0, 0.0]])[0]
    shoulder = up_down - np.array([0.0, UPPER_ARM_M - LOWER_ARM_M, 0.0])
    return np.array([shoulder[0], TABLE_Y_M, shoulder[2]])


def _bumped(truth: Pose, rng, mm: float, deg: float, pivot_D: np.ndarray) -> Pose:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    if mm:
        return Pose(truth.rotation, truth.translation + axis * mm * 1e-3)
    # about a point c of {D}, an axis in {D}: T_W_D' = T_W_D · T(c) · Rot · T(−c)
    rot = Rotation.from_rotvec(np.radians(deg) * axis)
    return truth @ Pose(rot, pivot_D - rot.apply(pivot_D))


def run_benchmark(trials=100, quiet=50, max_after=30, bump_mm=10.0, bump_deg=2.0, pivot="base", h=DEFAULT_H,
                  gate=DEFAULT_GATE, k=DEFAULT_K, h_noise=DEFAULT_H_NOISE, seed=0) -> dict:
    rng = np.random.default_rng(seed)
    est = get_estimator("geometric")
    pivot_D = base_pivot_D() if pivot == "base" else np.zeros(3)
    out = {"trials": 0, "quiet_presses": quiet, "max_after": max_after, "h": h, "gate": gate, "k": k, "h_noise": h_noise,
           "pivot": pivot, "pivot_D_m": [round(float(v), 4) for v in pivot_D], "seed": seed,
           "false_alarms": 0, "false_alarm_reasons": {}, "failed_calibrations": 0, "bumps": {}}
    labels = {f"{bump_mm:g} mm": (bump_mm, 0.0), f"{bump_deg:g} deg about the {pivot}": (0.0, bump_deg)}
    detect = {label: [] for label in labels}
    moved_mm = {label: [] for label in labels}
    missed_mm = {label: [] for label in labels}
    quiet_d2, quiet_glr, gated = [], [], 0
    own_mm, refined_mm, folded_quiet, folded_bump = [], [], [], {label: [] for label in labels}
    # after the alarm: folded presses past the bump (truth), past the alarm's change point, and where
    # that change point lies against the bump's first press (0: on it; negative: before the bump)
    after_bump, after_cp, cp_err = ({label: [] for label in labels} for _ in range(3))
    for trial in range(trials):
        user = sample_user(rng)
        truth = sample_placement(rng, "desk", user=user)
        try:
            cal_presses = simulate_press_session(rng, placement=truth, user=user, n_presses=9).presses
            cal = est.estimate(cal_presses)
        except HapticAlignError:
            out["failed_calibrations"] += 1
            continue
        out["trials"] += 1
        for label, (mm, deg) in labels.items():
            watch = DriftWatch(cal, h=h, gate=gate, k=k, h_noise=h_noise)
            # the daemon's refiner, its refits left out here (one at the end of the quiet presses)
            refiner = CheckRefiner(cal_presses, lambda presses: None)
            sn = NoiseProfile.default().sample_session(rng)
            for press in _checks(rng, sn, truth, user, quiet):
                r = watch.check(press)
                refiner.observe(watch.checks, press, r, watch)
                quiet_d2.append(r.d2)
                gated += r.gated
            quiet_glr.append(watch.glr)
            if not watch.alarm and label == next(iter(labels)):
                try:
                    refined = est.estimate(refiner.presses())
                    own_mm.append(float(np.linalg.norm(pose_error(cal.pose, truth)[0]) * 1e3))
                    refined_mm.append(float(np.linalg.norm(pose_error(refined.pose, truth)[0]) * 1e3))
                    folded_quiet.append(refiner.n)
                except HapticAlignError:
                    pass
            if watch.alarm:
                out["false_alarms"] += 1
                out["false_alarm_reasons"][watch.reason] = out["false_alarm_reasons"].get(watch.reason, 0) + 1
                continue   # a trial that alarmed already cannot time the bump
            n, run_mm = None, []
            bumped = _bumped(truth, rng, mm, deg, pivot_D)
            for i, press in enumerate(_checks(rng, sn, bumped, user, max_after), 1):
                # how far the bump moved this fingertip: where the old placement puts the same stylus pose
                x_D = press.pen_position + press.pen_orientation.apply(user.fingertip_offset_P)
                run_mm.append(float(np.linalg.norm(bumped.apply(x_D) - truth.apply(x_D)) * 1e3))
                r = watch.check(press)
                if r.alarm:
                    folded_bump[label].append(sum(1 for c, _ in refiner.folded if c > quiet))
                refiner.observe(watch.checks, press, r, watch)
                if r.alarm:
                    n = i
                    break
            if n is None:
                folded_bump[label].append(sum(1 for c, _ in refiner.folded if c > quiet))
            else:
                after_bump[label].append(sum(1 for c, _ in refiner.folded if c > quiet))
                cut, cp = watch.alarm_change_from, watch.alarm_change_at
                after_cp[label].append(0 if cut is None else sum(1 for c, _ in refiner.folded if c >= cut))
                if cp is not None:
                    cp_err[label].append(cp - (quiet + 1))
            detect[label].append(n)
            moved_mm[label] += run_mm
            if n is None:
                missed_mm[label].append(float(np.median(run_mm)))
    for label, ns in detect.items():
        found = np.array([n for n in ns if n is not None], dtype=float)
        mv = np.array(moved_mm[label])
        out["bumps"][label] = {
            "trials": len(ns), "missed": sum(n is None for n in ns),
            "presses_p50": float(np.median(found)) if len(found) else None,
            "presses_p95": round(float(np.percentile(found, 95)), 1) if len(found) else None,
            "presses_max": int(found.max()) if len(found) else None,
            "fingertip_moved_mm_p5_p50_p95": [round(float(np.percentile(mv, q)), 2) for q in (5, 50, 95)] if len(mv) else None,
            # per missed bump: the median over its check presses of how far it moved their fingertips
            "missed_moved_mm": [round(v, 2) for v in missed_mm[label]],
            "bump_presses_folded_in": {"max": max(folded_bump[label], default=0),
                                       "trials_with_any": sum(1 for v in folded_bump[label] if v)},
            # once the alarm came (flagged trials only)
            "folded_after_alarm": {"past_change_point_max": max(after_cp[label], default=0),
                                   "past_bump_max": max(after_bump[label], default=0),
                                   "past_bump_trials_with_any": sum(1 for v in after_bump[label] if v)},
            "change_point_minus_bump_min_max": ([int(min(cp_err[label])), int(max(cp_err[label]))]
                                                if cp_err[label] else None),
        }
    if own_mm:
        o, r = np.array(own_mm), np.array(refined_mm)
        out["refined"] = {"trials": len(o), "folded_median": float(np.median(folded_quiet)),
                          "session_rmse_mm": round(float(np.sqrt(np.mean(o**2))), 2),
                          "refined_rmse_mm": round(float(np.sqrt(np.mean(r**2))), 2),
                          "better_fraction": round(float(np.mean(r < o)), 3)}
    d2 = np.array([v for v in quiet_d2 if np.isfinite(v)])
    out["quiet_runs"] = len(labels) * out["trials"]
    out["quiet_checks"] = out["quiet_runs"] * quiet
    out["quiet_gated"] = int(gated)
    out["quiet_d2_median"] = float(np.median(d2)) if len(d2) else None
    # χ²₃'s mean is 3; of one capped at the gate (99.9 %) about 2.98; its median 2.37
    out["quiet_d2_mean_ungated"] = float(d2[d2 <= gate].mean()) if len(d2) else None
    out["quiet_d2_p99"] = float(np.percentile(d2, 99)) if len(d2) else None
    out["quiet_glr_at_end_p50_p99"] = [round(float(np.percentile(quiet_glr, q)), 2) for q in (50, 99)] if quiet_glr else None
    return out


def format_table(res: dict) -> str:
    lines = [f"drift watch (change statistic h={res['h']:g}, gate d²={res['gate']:g}, innovation CUSUM k={res['k']:g} "
             f"h={res['h_noise']:g}) on {res['trials']} simulated users/placements (seed {res['seed']}, geometric 9-press "
             f"calibrations, {res['failed_calibrations']} failed; field noise)",
             f"no bump: {res['false_alarms']} false alarms in {res['quiet_runs']} runs of {res['quiet_presses']} check presses "
             f"({res['quiet_checks']} presses; {res['false_alarm_reasons']}); innovation d² median {res['quiet_d2_median']:.2f} "
             f"(χ²₃ 2.37), mean below the gate {res['quiet_d2_mean_ungated']:.2f} (χ²₃ 2.98), p99 {res['quiet_d2_p99']:.1f} "
             f"(χ²₃ 11.3); {res['quiet_gated']} gated (χ²₃ expects {res['quiet_checks'] / 1000:.0f}); "
             f"change statistic at the end p50/p99 {res['quiet_glr_at_end_p50_p99']}"]
    for label, b in res["bumps"].items():
        lines.append(f"bump {label}: flagged within p50 {b['presses_p50']}, p95 {b['presses_p95']}, max {b['presses_max']} "
                     f"check presses; missed {b['missed']} of {b['trials']} (max {res['max_after']}); "
                     f"the fingertips moved p5/p50/p95 {b['fingertip_moved_mm_p5_p50_p95']} mm"
                     + (f"; the missed ones moved them {b['missed_moved_mm']} mm (median per bump)" if b['missed_moved_mm'] else "")
                     + f"; its check presses folded into the refined pose before the alarm: max {b['bump_presses_folded_in']['max']}, "
                       f"in {b['bump_presses_folded_in']['trials_with_any']} trials; after the alarm still folded: "
                       f"past where it cut (the change point's earliest plausible value) max {b['folded_after_alarm']['past_change_point_max']}, past the bump max "
                       f"{b['folded_after_alarm']['past_bump_max']} (in {b['folded_after_alarm']['past_bump_trials_with_any']} "
                       f"trials); change point − bump's first press min/max {b['change_point_minus_bump_min_max']}")
    if res.get("refined"):
        x = res["refined"]
        lines.append(f"refined by the quiet check presses ({x['folded_median']:g} folded in, median; {x['trials']} trials): distance "
                     f"RMSE {x['session_rmse_mm']} mm (session's own pose) -> {x['refined_rmse_mm']} mm, closer in "
                     f"{x['better_fraction'] * 100:.0f} % of trials")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if args.trials < 1 or args.quiet < 0 or args.max_after < 1:
        print("hapticalign bench drift: error: --trials and --max-after must be ≥ 1, --quiet ≥ 0", file=sys.stderr)
        return 2
    res = run_benchmark(args.trials, args.quiet, args.max_after, args.bump_mm, args.bump_deg, args.pivot, args.h,
                        args.gate, args.k, args.h_noise, args.seed)
    print(json.dumps(res) if args.json else format_table(res))
    return 0
