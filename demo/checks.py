"""``hapticalign demo --checks N [--bump-at-check K]``: the calibration's life after the demo's session.

The scripted user makes the session's presses (``SESSION_PRESSES``; the daemon finishes the session
at that count) and then N more: with a calibration current, each is a check press for the daemon's
drift watch (docs/daemon.md, "A calibration that lives on"). With ``--bump-at-check K`` the Touch
is moved rigidly by ``--bump-mm`` (default 3 cm) halfway between the press before check K and
check K: the headset's fingertips land that far off for the same stylus motion, as a knocked
device would put them (the scene's ``--bump-at-press``), so the watch's alarm shows.

What the daemon decided is read back from its own check recordings (``<record dir>/checks/``,
one per check press): each check press's capture and judgement (let in, gated, the alarm), each
refined pose (``refined_by_checks``) and the alarm; the refined pose is compared with the
simulation's truth. ``hapticalign replay <record dir>`` reproduces all of it from those files.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from hapticalign.core import pose_error
from hapticalign.daemon.wire import payloads
from hapticalign.errors import RecordingError
from hapticalign.recording.reader import read_recording

SESSION_PRESSES = 8
DEFAULT_BUMP_MM = "0,30,0"
SECONDS_PER_PRESS = 2.5   # the scene's move (1-2 s) and hold (0.5 s), with room: what each check adds to --timeout


def add_arguments(parser) -> None:
    g = parser.add_argument_group("check presses after the calibration (the drift watch, docs/demo.md)")
    g.add_argument("--checks", type=int, default=0, metavar="N",
                   help=f"after the session's {SESSION_PRESSES} presses the user makes N check presses (default 0)")
    g.add_argument("--bump-at-check", type=int, default=None, metavar="K",
                   help="move the Touch rigidly just before check press K (1-based; needs --checks >= K)")
    g.add_argument("--bump-mm", default=DEFAULT_BUMP_MM, metavar="X,Y,Z",
                   help=f"the move: the Touch's shift in the world, mm, internal axes (default {DEFAULT_BUMP_MM}: 3 cm)")


def check_arguments(args) -> str | None:
    """What is wrong with the check options, or None."""
    n, k = args.checks, args.bump_at_check
    if n < 0:
        return f"--checks: {n} is not a number of check presses (0 or more)"
    if k is not None and not 1 <= k <= n:
        return f"--bump-at-check: {k} is not one of the {n} check presses (1…{n}; give --checks N too)"
    return None


def scene_arguments(args) -> list[str]:
    """The scene's options for the check presses: the longer script, and the move."""
    if not args.checks:
        return []
    out = ["--presses", str(SESSION_PRESSES + args.checks)]
    if args.bump_at_check is not None:
        out += ["--bump-at-press", str(SESSION_PRESSES + args.bump_at_check - 1), "--bump-mm", args.bump_mm]
    return out


def finish_count(args, n_scripted: int) -> int:
    """The daemon's ``session.finish_count``: the session's presses; every scripted press without checks."""
    return SESSION_PRESSES if args.checks else n_scripted


def wait_for_script(scene, deadline: float) -> bool:
    """Wait for the scene process to play its whole script and exit (its ``--linger`` after the last
    press gives the daemon time to judge it). False when the deadline came first."""
    while scene.poll() is None:
        if time.monotonic() > deadline:
            return False
        time.sleep(0.1)
    return True


def read_checks(record_dir: Path, session_id: str, truth, convention: str) -> dict:
    """Every check press of calibration ``session_id`` as the daemon recorded it in
    ``record_dir/checks``: judgements, refined poses (their error to ``truth``, internal {W}), the alarm."""
    files = []
    for p in sorted((record_dir / "checks").glob("*.mcap")):
        try:
            rec = read_recording(p)
        except RecordingError as exc:
            raise RecordingError(f"check recording {p}: {exc}") from None
        if rec.session.get("session_id") == session_id:
            files.append(rec)
    files.sort(key=lambda r: int(r.session.get("first_check") or 0))
    presses, refined, seen = [], [], set()
    for rec in files:
        for m in rec.messages(("/capture", "/base_pose")):
            msg = m.message
            if m.topic == "/capture" and msg.get("check"):
                d = msg.get("drift") or {}
                presses.append({"index": msg.get("index"), "accepted": bool(msg.get("accepted")), "reason": msg.get("reason"),
                                "judged": "drift" in msg, "gated": d.get("gated"), "alarm": d.get("alarm"),
                                "d2": d.get("d2"), "residual_mm": None if d.get("residual_m") is None else
                                round(d["residual_m"] * 1e3, 2), "file": Path(rec.path).name})
            elif m.topic == "/base_pose" and msg.get("final") and msg.get("t_ns") not in seen:
                seen.add(msg.get("t_ns"))
                after = presses[-1]["index"] if presses else None
                pose = payloads.pose_from_message(msg, convention=convention)
                dpos, ang = pose_error(pose, truth)
                refined.append({"after_check": after, "refined_by_checks": msg.get("refined_by_checks"),
                                "n_presses": msg.get("n_presses"), "position_error_mm": round(float(np.linalg.norm(dpos)) * 1e3, 2),
                                "rotation_error_deg": round(float(ang), 3)})
    alarm = next((p["index"] for p in presses if p["alarm"]), None)
    return {"files": len(files), "presses": presses, "refined": refined, "alarm_at_check": alarm,
            "refined_by_checks": refined[-1]["refined_by_checks"] if refined else 0}


def format_checks(c: dict, bump_at: int | None) -> list[str]:
    """The text summary's lines for the check presses."""
    out = [f"  check presses: {len(c['presses'])} in {c['files']} check recordings"
           + (f"; the Touch moved before check {bump_at}" if bump_at is not None else "")]
    by_check = {}
    for r in c["refined"]:
        by_check.setdefault(r["after_check"], []).append(r)
    for p in c["presses"]:
        if not p["accepted"]:
            what = f"rejected ({p['reason']})"
        elif not p["judged"]:
            what = "not judged (the world not confirmed)"
        else:
            what = ("ALARM: device moved or tracking degraded" if p["alarm"] else "gated (far off)" if p["gated"]
                    else "let in") + f", residual {p['residual_mm']} mm, d² {p['d2'] if p['d2'] is None else round(p['d2'], 2)}"
        out.append(f"    check {p['index']:<2} {what}")
        for r in by_check.get(p["index"], []):
            out.append(f"      refined pose: refined_by_checks {r['refined_by_checks']}, {r['n_presses']} presses, "
                       f"error {r['position_error_mm']:.2f} mm, {r['rotation_error_deg']:.3f} deg")
    if c["alarm_at_check"] is not None:
        out.append(f"  drift alarm at check {c['alarm_at_check']}: the next button-1 press starts a new session")
    return out
