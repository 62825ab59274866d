"""The last final calibration on disk: written atomically, read back with every check. No threads.

One JSON file per station, ``<state dir>/calibration.json``. It holds the pose T_W_D in the
*internal* world ({W}: x forward, y left, z up; metres), so a restart under another published
world convention still publishes it right; its covariance (6×6 over δθ rad, δt m, internal axes)
and σ; residuals (m) and outliers; method and model sha256; session id and MCAP path; the world
convention it was published in, the headset's ``world_id`` it was made in, the user id and the
wall-clock time (ns since 1970); for a pose refined by check presses, how many
(``refined_by_checks``), those presses and the session's own pose (``reference``); the session's
presses and offset prior, so refinement goes on after a restart. A ``sha256`` over the rest of the content tells a damaged file
from a good one; ``format`` and ``station`` tell a foreign one, ``frame_contract`` one written
under another frame contract (docs/conventions.md).

Writing: a temporary file in the same directory, fsync, rename over the old one, fsync of the
directory: after a SIGKILL or a power cut the file is the old calibration or the new one, never a
mixture.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hapticalign.conventions import FRAME_CONTRACT_VERSION
from hapticalign.core import Estimate, Pose

FORMAT = "hapticalign.calibration"
VERSION = 1
FILENAME = "calibration.json"
# A calibration file is a few kB; anything far larger is not one (and is not read into memory).
MAX_BYTES = 1_000_000


@dataclass
class Loaded:
    """What ``load`` found: the record when it is good, else None and a warning naming why."""

    record: dict | None
    warning: str | None


def _floats(v) -> list | None:
    if v is None:
        return None
    return [None if not math.isfinite(float(x)) else float(x) for x in np.asarray(v, dtype=float).ravel()]


def _digest(body: dict) -> str:
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _pose_fields(est: Estimate) -> dict:
    """An estimate's pose, covariance, σ and fingertip offset as the file holds them."""
    extras = est.extras or {}
    return {
        "position": [float(x) for x in est.pose.translation],
        "orientation": [float(x) for x in est.pose.quat_xyzw],
        "covariance": None if est.covariance is None else np.asarray(est.covariance, dtype=float).reshape(6, 6).tolist(),
        "position_std_m": _floats(est.position_std_m),
        "rotation_std_deg": _floats(est.rotation_std_deg),
        "fingertip_offset_P": _floats(extras.get("fingertip_offset_P")),
        "fingertip_offset_std_m": _floats(extras.get("fingertip_offset_std_m")),
    }


def make_record(est: Estimate, *, station: str, session_id: str, mcap_path: str | None, world_convention: str,
                world_id: str | None, user: str | None, unix_time_ns: int, model_sha256: str | None,
                n_presses: int, reference: Estimate | None = None, check_presses=(),
                session_presses: list | None = None, offset_prior: dict | None = None) -> dict:
    """The file's content for one final estimate ``est`` (internal {W}); see the module doc. A pose
    refined by check presses (daemon/calibration/check_refine.py) also holds the session's own pose the drift
    watch keeps as its ``reference`` and the ``check_presses`` folded in ((check number, Press)
    pairs; stored as ``Press.to_json``, internal {W}, with ``check``: the number), ``n_presses``
    counting them too. ``session_presses`` (``Press.to_json`` dicts) and ``offset_prior``
    (``{"mean_m", "std_m"}``, the session's fingertip-offset prior, {P}) let a restarted daemon go
    on refining: the session's presses refit with its own prior."""
    extras = est.extras or {}
    cov = None if est.covariance is None else np.asarray(est.covariance, dtype=float).reshape(6, 6).tolist()
    refined = {} if reference is None else {
        "refined_by_checks": len(check_presses), "check_presses": [{"check": int(k), **p.to_json()} for k, p in check_presses],
        "reference": _pose_fields(reference)}
    body = {
        "format": FORMAT,
        "version": VERSION,
        "frame_contract": FRAME_CONTRACT_VERSION,
        "station": str(station),
        "session_id": str(session_id or ""),
        "mcap_path": None if not mcap_path else str(mcap_path),
        "world_convention": str(world_convention),
        "world_id": None if world_id is None else str(world_id),
        "user": None if user is None else str(user),
        "unix_time_ns": int(unix_time_ns),
        "method": str(est.method),
        "model_sha256": model_sha256,
        "n_presses": int(n_presses),
        "position": [float(x) for x in est.pose.translation],
        "orientation": [float(x) for x in est.pose.quat_xyzw],
        "covariance": cov,
        "position_std_m": _floats(est.position_std_m),
        "rotation_std_deg": _floats(est.rotation_std_deg),
        "residuals_m": _floats(est.residuals_m),
        "outliers": [int(i) for i in est.outliers],
        "warnings": [str(w) for w in est.warnings],
        "fingertip_offset_P": _floats(extras.get("fingertip_offset_P")),
        "fingertip_offset_std_m": _floats(extras.get("fingertip_offset_std_m")),
        "variance_factor": None if extras.get("variance_factor") is None else float(extras["variance_factor"]),
        **refined,
        **({} if session_presses is None else {"session_presses": list(session_presses)}),
        **({} if offset_prior is None else {"offset_prior": {"mean_m": _floats(offset_prior["mean_m"]),
                                                             "std_m": _floats(offset_prior["std_m"])}}),
    }
    return {**body, "sha256": _digest(body)}


def write_atomically(final: Path, data: bytes) -> Path:
    """Write ``data`` to ``final`` atomically: a temp file in the same directory, fsync, rename,
    fsync of the directory. Either the old file or the whole new one is there after a crash."""
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{final.stem}-", suffix=".tmp", dir=final.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, final)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    try:
        dfd = os.open(final.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass   # some filesystems refuse a directory fsync; the rename itself is still atomic
    return final


def save(directory: str | os.PathLike, record: dict) -> Path:
    """Write ``record`` as ``<directory>/calibration.json`` atomically; returns the path. OSError
    when the directory cannot be written."""
    return write_atomically(Path(directory) / FILENAME, json.dumps(record, indent=1, allow_nan=False).encode("utf-8"))


def _check(rec, station: str) -> str | None:
    """Why ``rec`` is not a calibration of ``station`` (None when it is one)."""
    if not isinstance(rec, dict):
        return f"not a calibration record (a JSON {type(rec).__name__}, not an object)"
    if rec.get("format") != FORMAT:
        return f"foreign file: format {str(rec.get('format'))[:60]!r}, expected {FORMAT!r}"
    if rec.get("version") != VERSION:
        return f"unknown calibration file version {str(rec.get('version'))[:20]!r}, expected {VERSION}"
    body = {k: v for k, v in rec.items() if k != "sha256"}
    try:
        if rec.get("sha256") != _digest(body):
            return "damaged: its sha256 does not match its content"
    except (TypeError, ValueError) as exc:
        return f"damaged: {exc}"
    if rec.get("frame_contract") != FRAME_CONTRACT_VERSION:
        return (f"made under frame contract {str(rec.get('frame_contract'))[:20]}, this daemon uses "
                f"{FRAME_CONTRACT_VERSION} (docs/conventions.md): recalibrate")
    if rec.get("station") != station:
        return f"foreign file: made by station {str(rec.get('station'))[:60]!r}, this is {station!r}"
    try:
        ref = rec.get("reference")
        for where, r in (("", rec),) + ((("reference ", ref),) if ref is not None else ()):
            if not isinstance(r, dict):
                return f"bad {where}pose: expected an object"
            pos = np.asarray(r["position"], dtype=float)
            q = np.asarray(r["orientation"], dtype=float)
            if pos.shape != (3,) or q.shape != (4,) or not np.all(np.isfinite(pos)) or not np.all(np.isfinite(q)) \
                    or abs(np.linalg.norm(q) - 1.0) > 1e-6:
                return f"bad {where}pose: position must be 3 finite numbers and orientation a unit quaternion"
            if r.get("covariance") is not None and np.asarray(r["covariance"], dtype=float).shape != (6, 6):
                return f"bad {where}covariance: expected 6×6"
        int(rec["unix_time_ns"])
        str(rec["method"])
    except (KeyError, TypeError, ValueError) as exc:
        return f"missing or bad field: {exc}"
    return None


def load(directory: str | os.PathLike, *, station: str) -> Loaded:
    """The stored calibration of ``station`` in ``directory``; a missing file is no warning, a
    damaged or foreign one is (and its record is never returned)."""
    path = Path(directory) / FILENAME
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        return Loaded(None, None)
    except OSError as exc:
        return Loaded(None, f"{path}: cannot read: {exc.strerror}")
    if size > MAX_BYTES:
        return Loaded(None, f"{path}: not restored: {size} bytes is too large for a calibration file")
    try:
        rec = json.loads(path.read_bytes().decode("utf-8"))
    except OSError as exc:
        return Loaded(None, f"{path}: cannot read: {exc.strerror}")
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        return Loaded(None, f"{path}: not restored: damaged, not JSON ({str(exc)[:120]})")
    why = _check(rec, station)
    if why is not None:
        return Loaded(None, f"{path}: not restored: {why}")
    return Loaded(rec, None)


def reference_from_record(rec: dict) -> Estimate:
    """The pose the drift watch compares check presses with: a refined calibration's ``reference``
    (its session's own pose), else the calibration itself."""
    ref = rec.get("reference")
    if ref is None:
        return estimate_from_record(rec)
    return estimate_from_record({"method": rec["method"], **ref})


def estimate_from_record(rec: dict) -> Estimate:
    """The stored calibration as an internal-{W} Estimate (extras: the offset, when stored)."""
    nan3 = [math.nan] * 3

    def arr(key, default):
        v = rec.get(key)
        return np.array(default if v is None else [math.nan if x is None else x for x in v], dtype=float)

    extras = {}
    if rec.get("fingertip_offset_P") is not None:
        extras["fingertip_offset_P"] = list(rec["fingertip_offset_P"])
    if rec.get("fingertip_offset_std_m") is not None:
        extras["fingertip_offset_std_m"] = list(rec["fingertip_offset_std_m"])
    if rec.get("variance_factor") is not None:
        extras["variance_factor"] = float(rec["variance_factor"])
    if rec.get("model_sha256"):
        extras["model_sha256"] = rec["model_sha256"]
    return Estimate(
        pose=Pose.from_quat(rec["position"], rec["orientation"]),
        method=str(rec["method"]),
        position_std_m=arr("position_std_m", nan3),
        rotation_std_deg=arr("rotation_std_deg", nan3),
        covariance=None if rec.get("covariance") is None else np.asarray(rec["covariance"], dtype=float),
        residuals_m=None if rec.get("residuals_m") is None else arr("residuals_m", []),
        outliers=[int(i) for i in rec.get("outliers") or []],
        warnings=[str(w) for w in rec.get("warnings") or []],
        extras=extras,
    )
