"""``hapticalign estimate``: JSON Lines sessions in, one JSON line per session out (the offline contract).

Input, one session per line: ``{"presses": [{"hmd_position": [x,y,z], "fingertip_position": [x,y,z],
"fingertip_orientation": [x,y,z,w], "pen_position": [x,y,z], "pen_orientation": [x,y,z,w]}, ...]}``
with world quantities in the ``--world`` convention (metres) and the pen pose T_D_P in {D}
(metres). ``fingertip_orientation`` is the index-tip joint's orientation exactly as the runtime
reports it (OpenXR ``XR_HAND_JOINT_INDEX_TIP_EXT``, Unity ``XRHandJointID.IndexTip``); the joint
keeps its own axes (frame contract v2, docs/conventions.md). It is optional except for
``deterministic``, which takes R_F_P relative to that joint frame (the identity: a pen grip). An
``"id"`` on the session is echoed back.

Output, exactly one line per input line, in order: the pose of {D} in {W} in the same convention
(``position``, ``orientation`` x, y, z, w; {D} keeps the OpenHaptics axes), ``frame_contract``, ``method``, ``position_std_m``, ``rotation_std_deg``
(per axis of that convention), ``covariance`` (6×6, δθ rad then δt m, same axes), ``outliers``,
``warnings``, ``residuals_m`` and method extras; or ``{"error": "..."}``. An error is also written
to stderr with its input line number (``hapticalign estimate: line N: ...``). Presses are numbered
from 1, as the daemon numbers them. A key the contract does not have (a misspelt ``pen_positon``,
an extra field) is an error naming it and the nearest valid key.

Exit status: 0 every line got a pose, 1 some got errors, 2 usage error (unknown method or world,
unreadable file, bad ``--model``).
"""
from __future__ import annotations

import argparse
import difflib
import io
import json
import math
import sys

import numpy as np

from hapticalign import conventions
from hapticalign.core import PRESS_FIELDS, Press, press_from_json
from hapticalign.errors import ConfigError, EstimationError, HapticAlignError, InputError
from hapticalign.models.estimators import TRACKER_METHODS, get_estimator


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--method", default="geometric", help="estimation method (geometric, deterministic, network, ...) [geometric]")
    parser.add_argument("--world", default="openxr", help="world convention of the input and output: openxr or unity [openxr]")
    parser.add_argument("--model", default=None, metavar="PATH", help="model file for methods that load one (network)")
    parser.add_argument("--tracker", default=None, metavar="NAME",
                        help="tracker model for geometric / deterministic: hand-tracking (published headset figures) or white "
                             "(no systematic error) [hand-tracking]")
    parser.add_argument("file", nargs="?", default="-", metavar="FILE|-", help="JSON Lines input, '-' for stdin [-]")


SESSION_KEYS = ("presses", "id", "fingertip_offset_prior")
PRESS_KEYS = PRESS_FIELDS + ("fingertip_orientation",)


def refuse_unknown_keys(obj: dict, valid, where: str) -> None:
    """InputError naming the first key of ``obj`` not in ``valid`` and the nearest valid one."""
    for key in obj:
        if key not in valid:
            near = difflib.get_close_matches(str(key), list(valid), n=1, cutoff=0.6)
            hint = f"; did you mean {near[0]!r}?" if near else f"; valid keys: {', '.join(valid)}"
            raise InputError(f"{where}unknown key {str(key)[:60]!r}{hint}")


def session_from_json(obj, world: str) -> tuple[list[Press], object]:
    """Validated internal-convention presses (and the session's id, if any) from one parsed line.
    Presses are numbered from 1 in errors, as the daemon numbers them."""
    if not isinstance(obj, dict):
        raise InputError(f"expected a JSON object with 'presses', got {type(obj).__name__}")
    refuse_unknown_keys(obj, SESSION_KEYS, "")
    if "presses" not in obj:
        raise InputError("missing field 'presses'")
    raw = obj["presses"]
    if not isinstance(raw, list):
        raise InputError(f"'presses': expected a list, got {type(raw).__name__}")
    presses = []
    for i, item in enumerate(raw, start=1):
        if isinstance(item, dict):
            refuse_unknown_keys(item, PRESS_KEYS, f"press {i}: ")
        # Validated in the caller's convention first (the axis maps preserve norms), then converted.
        p = press_from_json(item, i)
        presses.append(
            Press(
                hmd_position=conventions.position_to_internal(p.hmd_position, world),
                fingertip_position=conventions.position_to_internal(p.fingertip_position, world),
                pen_position=p.pen_position,
                pen_orientation=p.pen_orientation,
                fingertip_orientation=None
                if p.fingertip_orientation is None
                else conventions.orientation_to_internal(p.fingertip_orientation, world),
            )
        )
    return presses, obj.get("id")


def offset_prior_from_json(obj: dict) -> tuple[np.ndarray, np.ndarray] | None:
    """A session line's ``"fingertip_offset_prior": {"mean_m": [x, y, z], "std_m": [sx, sy, sz]}``
    (the fingertip offset in {P}, metres: a grip profile) as (mean, σ); None when absent.
    {P} is the stylus's own frame, the same in every world convention."""
    raw = obj.get("fingertip_offset_prior")
    if raw is None:
        return None
    if not isinstance(raw, dict) or set(raw) - {"mean_m", "std_m"} or not {"mean_m", "std_m"} <= set(raw):
        raise InputError("'fingertip_offset_prior': expected {\"mean_m\": [x, y, z], \"std_m\": [sx, sy, sz]} (metres, {P})")
    out = []
    for key in ("mean_m", "std_m"):
        v = raw[key]
        if not isinstance(v, list) or len(v) != 3 or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            raise InputError(f"'fingertip_offset_prior.{key}': expected 3 numbers (metres), got {json.dumps(v)[:80]}")
        a = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(a)) or np.any(np.abs(a) > 0.5):
            raise InputError(f"'fingertip_offset_prior.{key}': {a.tolist()} is not a fingertip offset (finite, within 0.5 m)")
        out.append(a)
    if np.any(out[1] <= 0):
        raise InputError(f"'fingertip_offset_prior.std_m': every σ must be > 0 m, got {out[1].tolist()}")
    return out[0], out[1]


def with_offset_prior(estimator, obj):
    """``estimator``, or a copy of it whose fingertip-offset prior is the line's own (geometric only)."""
    prior = offset_prior_from_json(obj) if isinstance(obj, dict) else None
    if prior is None:
        return estimator
    if not hasattr(estimator, "o_prior"):
        raise InputError(f"'fingertip_offset_prior': method {getattr(estimator, 'name', '?')!r} takes no offset prior (geometric does)")
    import copy

    est = copy.copy(estimator)
    est.o_prior, est.o_std = prior
    return est


def estimate_to_json(est, world: str) -> dict:
    """The Estimate as the output line's object, world quantities in ``world``."""
    out = est.to_json()
    out["frame_contract"] = conventions.FRAME_CONTRACT_VERSION
    pose = conventions.world_pose_from_internal(est.pose, world)
    out["position"] = pose.translation.tolist()
    out["orientation"] = pose.quat_xyzw.tolist()
    out["position_std_m"] = conventions.axis_std_from_internal(est.position_std_m, world).tolist()
    out["rotation_std_deg"] = conventions.axis_std_from_internal(est.rotation_std_deg, world).tolist()
    if est.covariance is not None:
        out["covariance"] = conventions.world_covariance_from_internal(np.asarray(est.covariance), world).tolist()
    return out


def _finite_json(obj):
    # JSON has no NaN/inf; the contract's consumers get null instead.
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_json(v) for v in obj]
    if isinstance(obj, np.generic):
        return _finite_json(obj.item())
    return obj


def process_line(line: str, estimator, world: str) -> dict:
    """One input line → one output object (a pose or an error); never raises for bad input."""
    text = line.strip()
    if not text:
        return {"error": "empty line: expected one JSON session object"}
    try:
        obj = json.loads(text)
    except (json.JSONDecodeError, ValueError) as exc:
        return {"error": f"not valid JSON: {exc}"}
    sid = obj.get("id") if isinstance(obj, dict) else None
    try:
        presses, sid = session_from_json(obj, world)
        est = with_offset_prior(estimator, obj).estimate(presses)
        out = estimate_to_json(est, world)
    except (InputError, EstimationError) as exc:
        out = {"error": str(exc)}
    except HapticAlignError as exc:
        out = {"error": f"{type(exc).__name__}: {exc}"}
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        # Numerical trouble deep in a solver is this session's problem, not the run's.
        out = {"error": f"estimation failed: {type(exc).__name__}: {exc}"}
    if sid is not None:
        out = {"id": sid, **out}
    return _finite_json(out)


def run(args: argparse.Namespace) -> int:
    if args.world not in conventions.WORLD_CONVENTIONS or args.world == "internal":
        print(f"hapticalign estimate: error: unknown --world {args.world!r}; expected openxr or unity", file=sys.stderr)
        return 2
    options = {} if args.model is None else {"model": args.model}
    if args.tracker is not None:
        if args.method not in TRACKER_METHODS:
            print(f"hapticalign estimate: error: method {args.method!r} takes no --tracker", file=sys.stderr)
            return 2
        options["tracker"] = args.tracker
    try:
        estimator = get_estimator(args.method, **options)
    except ConfigError as exc:
        if args.model is not None and "unexpected keyword argument 'model'" in str(exc):
            exc = ConfigError(f"method {args.method!r} takes no --model")
        print(f"hapticalign estimate: error: {exc}", file=sys.stderr)
        return 2
    except HapticAlignError as exc:
        print(f"hapticalign estimate: error: {exc}", file=sys.stderr)
        return 2
    try:
        if args.file == "-":
            # Bytes that are not UTF-8 must spoil one line (an error line), not end the run.
            buf = getattr(sys.stdin, "buffer", None)
            stream = io.TextIOWrapper(buf, encoding="utf-8", errors="replace") if buf is not None else sys.stdin
        else:
            stream = open(args.file, encoding="utf-8", errors="replace")
    except OSError as exc:
        print(f"hapticalign estimate: error: cannot read {args.file}: {exc.strerror}", file=sys.stderr)
        return 2
    failed = 0
    where = "stdin" if args.file == "-" else args.file
    try:
        for number, line in enumerate(stream, start=1):
            out = process_line(line, estimator, args.world)
            if "error" in out:
                failed += 1
                print(f"hapticalign estimate: {where} line {number}: {out['error']}", file=sys.stderr, flush=True)
            sys.stdout.write(json.dumps(out) + "\n")
            sys.stdout.flush()
    finally:
        if args.file != "-":
            stream.close()
    return 1 if failed else 0
