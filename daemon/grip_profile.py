"""A user's grip profile: their fingertip offset o in {P} (m) over their sessions. No threads.

Each ``geometric`` session estimates o with a posterior σ (``fingertip_offset_P``,
``fingertip_offset_std_m``; a few mm from 9 presses, the prior's where the stylus turned little).
The profile combines them per axis as independent measurements of the user's grip, each also off
by how the grip itself differs from session to session (``between_session_std_m``, τ):

    ō = Σ wₖ oₖ / Σ wₖ,   wₖ = 1 / (sₖ² + τ²),   σ_ō = (Σ wₖ)^-½ · √max(1, Σ wₖ (oₖ − ō)² / (K − 1))

(the last factor, the Birge ratio, widens σ_ō where the sessions scatter more than they claim).

The prior the next session gets is ō with σ = √(σ_ō² + τ²): the next grip is one more draw. So a
profile from one session claims no less than that session's own σ (and τ on top), never 1 mm;
only many sessions bring σ_ō down, and the prior never below τ.

Files: ``<state dir>/grip/<user>.json``, written atomically as the calibration file is.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from hapticalign.daemon.calibration_store import write_atomically

FORMAT = "hapticalign.grip_profile"
# Assumed: how much one user's fingertip position on the stylus differs between sessions, per axis
# (m); of the order of the per-press grip jitter of the noise model (1.5 mm).
BETWEEN_SESSION_STD_M = 0.0015
MAX_SESSIONS = 50          # the newest kept: a grip changes over months
USER_RE = re.compile(r"^[A-Za-z0-9._-]{1,64}$")


def _path(state_dir, user: str) -> Path:
    if not USER_RE.match(user or "") or user in (".", ".."):
        raise ValueError(f"user id {user!r}: letters, digits, '.', '_' or '-' only, 1-64 of them")
    return Path(state_dir) / "grip" / f"{user}.json"


def combine(sessions: list[dict], tau: float = BETWEEN_SESSION_STD_M) -> dict | None:
    """The profile of ``sessions`` (each ``{"offset_P": [3], "std_m": [3]}``, m): mean, its σ, and
    the prior σ for the next session (see the module doc); None when there are none."""
    if not sessions:
        return None
    o = np.array([s["offset_P"] for s in sessions], dtype=float)
    s = np.array([s["std_m"] for s in sessions], dtype=float)
    w = 1.0 / (s**2 + tau**2)
    mean = (w * o).sum(axis=0) / w.sum(axis=0)
    std = 1.0 / np.sqrt(w.sum(axis=0))
    if len(o) >= 2:
        # sessions that scatter more than their σ say: widen by the scatter (Birge ratio), never narrow
        birge = (w * (o - mean) ** 2).sum(axis=0) / (len(o) - 1)
        std = std * np.sqrt(np.maximum(1.0, birge))
    return {"mean_m": mean.tolist(), "std_m": std.tolist(), "prior_std_m": np.sqrt(std**2 + tau**2).tolist(),
            "n_sessions": len(sessions)}


def load(state_dir, user: str) -> dict | None:
    """The stored profile of ``user`` (``sessions`` list plus ``combine``'s figures), or None when
    there is none or it is not a readable profile (ValueError for a bad user id)."""
    path = _path(state_dir, user)
    try:
        rec = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(rec, dict) or rec.get("format") != FORMAT or rec.get("user") != user:
        return None
    try:
        sessions = [{"offset_P": [float(x) for x in s["offset_P"]], "std_m": [float(x) for x in s["std_m"]],
                     "session_id": str(s.get("session_id", ""))} for s in rec["sessions"]]
        if any(len(s["offset_P"]) != 3 or len(s["std_m"]) != 3 or not all(np.isfinite(s["offset_P"] + s["std_m"]))
               or min(s["std_m"]) <= 0 for s in sessions):
            return None
    except (KeyError, TypeError, ValueError):
        return None
    return {"user": user, "sessions": sessions, **(combine(sessions) or {})}


def add_session(state_dir, user: str, offset_P, std_m, session_id: str) -> dict:
    """Add one session's offset estimate to ``user``'s profile, store it atomically; the new profile."""
    path = _path(state_dir, user)
    old = load(state_dir, user)
    sessions = (old["sessions"] if old else []) + [
        {"offset_P": [float(x) for x in offset_P], "std_m": [float(x) for x in std_m], "session_id": str(session_id)}]
    sessions = sessions[-MAX_SESSIONS:]
    rec = {"format": FORMAT, "user": user, "frame": "P", "unit": "m", "sessions": sessions, **combine(sessions)}
    write_atomically(path, json.dumps(rec, indent=1).encode("utf-8"))
    return {"user": user, **rec}


def session_evidence(post_mean, post_std, prior_mean, prior_std) -> tuple[np.ndarray, np.ndarray] | None:
    """What one session itself says about the offset, its prior taken out again (per axis, Gaussian):
    precision 1/s² = 1/σ_post² − 1/σ_prior², mean s²(m_post/σ_post² − m_prior/σ_prior²). A session
    estimated with the profile as its prior would otherwise count the profile twice. None when the
    presses added (almost) nothing to the prior (the stylus hardly turned)."""
    pm, ps = np.asarray(post_mean, dtype=float), np.asarray(post_std, dtype=float)
    qm, qs = np.asarray(prior_mean, dtype=float), np.asarray(prior_std, dtype=float)
    precision = 1.0 / ps**2 - 1.0 / qs**2
    if not np.all(np.isfinite(precision)) or np.any(precision <= 0.05 / qs**2):
        return None
    var = 1.0 / precision
    return var * (pm / ps**2 - qm / qs**2), np.sqrt(var)
