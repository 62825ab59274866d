"""``hapticalign replay``: re-run a recorded session through the daemon's capture code and compare.

    hapticalign replay SESSION.mcap [--method M] [--model PATH] [--json]
    hapticalign replay SESSION.mcap --checks CHECK.mcap ...   # with these check recordings (default: found in checks/)
    hapticalign replay RECORD_DIR                      # every session in it, each with its check recordings
    hapticalign replay --check tests/sessions          # golden suite: replay + diff every session
    hapticalign replay --regenerate tests/sessions     # rewrite the expected outputs (review the diff)

Exit status: 0 the replay agrees with the recording within the tolerance (decisions identical,
final pose within --tolerance-mm / --tolerance-deg; with check recordings also every check press's
judgement, the alarm, each refined pose and the final published one); 1 it does not (or a golden session differs
from its expected output); 2 the file cannot be replayed (corrupt, foreign, not a session).
``--method M`` other than the recorded one is a comparison: the decisions must still agree (exit 1
if not), the pose is compared with the recorded method's and reported, exit 0.

Poses are printed with their world frame named: in the convention the session was published in
(the app's; ``openxr`` for a recording that does not say), then in internal {W}.
"""
from __future__ import annotations

import json
import logging
import sys

from pathlib import Path

from hapticalign.conventions import axis_std_from_internal, position_from_internal
from hapticalign.daemon.replay import session as rp


def add_arguments(parser) -> None:
    parser.add_argument("session", nargs="?", metavar="SESSION.mcap|DIR",
                        help="a session recorded by the daemon, or a record directory (its sessions and checks/)")
    c = parser.add_mutually_exclusive_group()
    c.add_argument("--checks", nargs="+", metavar="CHECK.mcap",
                   help="replay these check recordings after the session (default: those in checks/ beside it)")
    c.add_argument("--no-checks", action="store_true", help="the session alone, without its check recordings")
    parser.add_argument("--method", metavar="M", help="estimate with M instead of the recorded method")
    parser.add_argument("--model", metavar="PATH", help="ONNX model for --method network")
    parser.add_argument("--json", action="store_true", help="print the full report as one JSON object")
    parser.add_argument("--config-source", choices=rp.CONFIG_SOURCES, default="recorded",
                        help="capture settings: the recorded configuration (default) or this version's defaults")
    parser.add_argument("--tolerance-mm", type=float, default=rp.Tolerance.position_mm,
                        help=f"allowed final position difference (mm, default {rp.Tolerance.position_mm})")
    parser.add_argument("--tolerance-deg", type=float, default=rp.Tolerance.rotation_deg,
                        help=f"allowed final rotation difference (deg, default {rp.Tolerance.rotation_deg})")
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--check", metavar="DIR", help="golden suite: replay every DIR/*.mcap and diff with its .expected.json")
    g.add_argument("--regenerate", metavar="DIR", help="rewrite DIR/*.expected.json from the current code")


def _decision(accepted: bool, reason) -> str:
    return "accepted" if accepted else f"rejected ({reason})"


def _counts(by_reason: dict) -> str:
    """``{"stale": 1, "moving": 2}`` as words: "1 stale, 2 moving"."""
    return ", ".join(f"{n} {reason}" for reason, n in by_reason.items()) or "none"


def _pose_line(est: dict, convention: str) -> str:
    """The final pose in the app's convention, labelled, then in internal {W}."""
    def vec(v, scale=1.0, digits=4):
        return "[" + ", ".join(f"{x * scale:.{digits}f}" for x in v) + "]"

    shown = [(convention, position_from_internal(est["position"], convention),
              axis_std_from_internal(est["position_std_m"], convention))] if convention != "internal" else []
    shown.append(("internal", est["position"], est["position_std_m"]))
    parts = [f"position {vec(p)} m, σ {vec(sd, 1e3, 2)} mm ({name})" for name, p, sd in shown]
    return f"  pose T_W_D: {'; '.join(parts)}; {est['n_presses']} presses"


def print_report(rep: rp.ReplayReport, out=None, checks=None) -> None:
    """The text report of a session's replay, then (``checks``: a ``ChecksReport``) of its check presses."""
    out = out or sys.stdout
    j = rep.to_json()
    convention = (rep.session or {}).get("world_convention_published") or "openxr"
    print(f"{j['path']}: session {j['session_id']}, recorded by hapticalign {j['software_version']}, "
          f"method {j['method']} (recorded {j['recorded_method']}), {j['config_source']} configuration", file=out)
    for w in j["warnings"]:
        print(f"  warning: {w}", file=out)
    t0 = j["presses"][0]["press_time_ns"] if j["presses"] else 0
    for p in j["presses"]:
        rec = p["recorded"]
        recorded = "not recorded" if rec is None else _decision(rec["accepted"], rec["reason"])
        mark = "  " if p["match"] else "!!"
        print(f"{mark} press {p['index']:2d} at {(p['press_time_ns'] - t0) / 1e9:6.2f} s: replay {_decision(p['accepted'], p['reason']):<26}"
              f" recorded {recorded}" + (f"  — {p['detail']}" if p["detail"] else ""), file=out)
    print(f"  state {j['state']}" + (f" ({j['finish_reason']})" if j["finish_reason"] else "")
          + f"; {j['accepted']} accepted, rejected {_counts(j['rejected'])}", file=out)
    est = j["estimate"]
    if est is not None:
        print(_pose_line(est, convention), file=out)
    elif j["estimate_error"]:
        print(f"  no pose: {j['estimate_error']}", file=out)
    d = j["difference"]
    if d is not None:
        against = f"the recorded {j['recorded_method']} pose" if j["compares_methods"] else "recorded pose"
        print(f"  vs {against}: {d['position_mm']:.6f} mm, {d['rotation_deg']:.6f}°"
              + ("" if j["compares_methods"] else
                 f" (tolerance {j['tolerance']['position_mm']} mm, {j['tolerance']['rotation_deg']}°)"), file=out)
    if j["truth_error"] is not None:
        print(f"  vs recorded truth: {j['truth_error']['position_mm']:.2f} mm, {j['truth_error']['rotation_deg']:.3f}°", file=out)
    for note in j["comparison"]:
        print(f"  {j['method']} vs {j['recorded_method']}: {note}", file=out)
    for problem in j["problems"]:
        print(f"  MISMATCH: {problem}", file=out)
    if checks is not None:
        _print_checks(checks, convention, out)
        j["ok"] = j["ok"] and checks.ok
    if not j["ok"]:
        print("  replay DIFFERS from the recording", file=out)
    elif j["compares_methods"]:
        print(f"  the capture decisions agree with the recording; the pose above compares {j['method']} with the "
              f"recorded {j['recorded_method']} (a comparison: exit 0)", file=out)
    else:
        print("  replay agrees with the recording", file=out)


def _print_checks(checks, convention: str, out) -> None:
    """The check presses after the session: each judgement, each refinement, the alarm, the final pose."""
    j = checks.to_json()
    print(f"  check presses: {len(j['presses'])} in {len(j['files'])} check recording(s), {j['judged']} judged by the drift watch",
          file=out)
    refined = {r["after_check"]: r for r in j["refinements"]}
    for p in j["presses"]:
        d, rec = p["drift"], p["recorded"]
        if not p["accepted"]:
            mine = f"rejected ({p['reason']})"
        elif not p["judged"]:
            mine = "not judged (the calibration's world is not confirmed)"
        else:
            mine = ("ALARM" if d["alarm"] else "gated" if d["gated"] else "let in") + f", d² {d['d2'] if d['d2'] is None else round(d['d2'], 2)}"
        theirs = "not recorded" if rec is None else (
            f"rejected ({rec['reason']})" if not rec["accepted"] else "not judged" if not rec["judged"] else
            "ALARM" if rec["alarm"] else "gated" if rec["gated"] else "let in")
        print(f"{'  ' if p['match'] else '!!'} check {p['index']:2d}: replay {mine:<24} recorded {theirs}", file=out)
        r = refined.get(p["index"]) if p["judged"] else None
        if r is not None:
            d = r["difference"]
            print(f"     refined pose: refined_by_checks {r['refined_by_checks']} (checks {r['folded_checks']}), "
                  f"{r['n_presses']} presses" + ("" if d is None else f"; vs recorded {d['position_mm']:.6f} mm, {d['rotation_deg']:.6f}°"),
                  file=out)
    a = j["alarm"]
    if a is not None:
        print(f"  drift alarm at check {a['at_check']} ({a['reason']}), change point at check {a['change_at_check']} "
              f"(from check {a['change_from_check']}), move {a['move']}; recorded at check {j['recorded_alarm_at_check']}",
              file=out)
    final = checks.refinements[-1]["estimate"] if checks.refinements else None
    if final is not None:
        print("  final published pose (refined by check presses):", file=out)
        print(_pose_line(final, convention), file=out)
    d = j["final_difference"]
    if d is not None:
        print(f"  final published pose vs recorded: {d['position_mm']:.6f} mm, {d['rotation_deg']:.6f}°", file=out)
    for w in j["problems"]:
        print(f"  MISMATCH: {w}", file=out)


def run(args) -> int:
    logging.basicConfig(level=logging.ERROR, stream=sys.stderr, format="%(levelname)s: %(message)s")
    if args.regenerate or args.check:
        from hapticalign.daemon.replay import golden

        if args.regenerate:
            for p in golden.regenerate(args.regenerate):
                print(f"wrote {p}")
            return 0
        results = golden.check_dir(args.check)
        if not results:
            print(f"{args.check}: no *.mcap sessions", file=sys.stderr)
            return 1
        for name, problems in results.items():
            print(f"{'ok  ' if not problems else 'FAIL'} {name}")
            for p in problems:
                print(f"     {p}")
        return 0 if all(not p for p in results.values()) else 1
    if not args.session:
        print("hapticalign replay: give SESSION.mcap, a record DIR, --check DIR or --regenerate DIR", file=sys.stderr)
        return 2
    from hapticalign.daemon.replay import life

    tol = rp.Tolerance(args.tolerance_mm, args.tolerance_deg)
    kwargs = dict(method=args.method, model=args.model, config_source=args.config_source, tolerance=tol)
    is_dir = Path(args.session).is_dir()
    if is_dir and args.checks:
        print("hapticalign replay: --checks goes with SESSION.mcap; a record directory's checks/ are found in it",
              file=sys.stderr)
        return 2
    reports = (life.replay_dir(args.session, **kwargs) if is_dir else
               [life.replay_life(args.session, checks=args.checks, discover=not args.no_checks, **kwargs)])
    if args.json:
        j = {"sessions": [r.to_json() for r in reports], "ok": all(r.ok for r in reports)} if is_dir else reports[0].to_json()
        print(json.dumps(j, allow_nan=False))
    else:
        for r in reports:
            for w in r.warnings:
                print(f"hapticalign replay: warning: {w}", file=sys.stderr)
            print_report(r.session, checks=r.checks)
    return 0 if all(r.ok for r in reports) else 1
