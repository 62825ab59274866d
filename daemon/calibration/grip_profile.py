"""A user's grip profile: their fingertip offset o in {P} (m) and grip rotation R_F_P over their sessions. No threads.

Each ``geometric`` session estimates o with a posterior σ (``fingertip_offset_P``,
``fingertip_offset_std_m``; a few mm from 9 presses, the prior's where the stylus turned little).
The profile combines them per axis as independent measurements of the user's grip, each also off
by how the grip itself differs from session to session (``between_session_std_m``, τ):

    ō = Σ wₖ oₖ / Σ wₖ,   wₖ = 1 / (sₖ² + τ²),   σ_ō = (Σ wₖ)^-½ · √max(1, Σ wₖ (oₖ − ō)² / (K − 1))

(the last factor, the Birge ratio, widens σ_ō where the sessions scatter more than they claim).

The prior the next session gets is ō with σ = √(σ_ō² + τ²): the next grip is one more draw. So a
profile from one session claims no less than that session's own σ (and τ on top), never 1 mm;
only many sessions bring σ_ō down, and the prior never below τ.

**Grip rotation** (for ``deterministic``, whose chain needs R_F_P): a session calibrated by
``geometric`` gives, per press, R_F_P,i = R_W_F,i⁻¹ · R_W_D · R_D_P,i (the tracked fingertip
rotation against the pen's, through the calibrated base), so its mean over the presses
(``Rotation.mean``) is that session's grip rotation, with a per-axis σ of the spread over the
presses / √n and the pose's own rotation σ in quadrature. Sessions combine as the offset does,
on their rotation vectors relative to the mean, with τ_R = ``BETWEEN_SESSION_ROTATION_STD_DEG``
for what differs between sessions (the grip, and the tracker's orientation bias of the session).

Files: ``<state dir>/grip/<user>.json``, written atomically as the calibration file is.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.daemon.calibration.store import write_atomically

FORMAT = "hapticalign.grip_profile"
# Assumed: how much one user's fingertip position on the stylus differs between sessions, per axis
# (m); of the order of the per-press grip jitter of the noise model (1.5 mm).
BETWEEN_SESSION_STD_M = 0.0015
# Assumed: how much a user's grip rotation as tracked differs between sessions, per axis (deg): the
# grip itself, and the hand tracker's orientation bias, which is new each session (a few degrees).
BETWEEN_SESSION_ROTATION_STD_DEG = 3.0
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
    mean, std = _weighted(o, np.array([s["std_m"] for s in sessions], dtype=float), tau)
    out = {"mean_m": mean.tolist(), "std_m": std.tolist(), "prior_std_m": np.sqrt(std**2 + tau**2).tolist(),
           "n_sessions": len(sessions)}
    rot = combine_rotations([s for s in sessions if s.get("rotation_F_P") is not None])
    if rot is not None:
        out.update(rot)
    return out


def _weighted(values: np.ndarray, std: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis weighted mean of K measurements (K, 3) with σ (K, 3) and τ between them, and its σ
    widened by the Birge ratio where they scatter more than they claim (module doc)."""
    w = 1.0 / (std**2 + tau**2)
    mean = (w * values).sum(axis=0) / w.sum(axis=0)
    sd = 1.0 / np.sqrt(w.sum(axis=0))
    if len(values) >= 2:
        sd = sd * np.sqrt(np.maximum(1.0, (w * (values - mean) ** 2).sum(axis=0) / (len(values) - 1)))
    return mean, sd


def combine_rotations(sessions: list[dict], tau_deg: float = BETWEEN_SESSION_ROTATION_STD_DEG) -> dict | None:
    """The grip rotation of ``sessions`` (each ``{"rotation_F_P": [x, y, z, w], "rotation_std_deg": [3]}``):
    ``rotation_F_P`` (the weighted mean, quaternion x, y, z, w), its σ per axis of R_F_P's rotation
    vector (deg) and the prior σ for the next session; None when there are none."""
    if not sessions:
        return None
    rots = Rotation.from_quat([s["rotation_F_P"] for s in sessions])
    std = np.array([s["rotation_std_deg"] for s in sessions], dtype=float)
    centre = rots.mean()
    # small rotations about the plain mean: the weighted mean of their rotation vectors, applied to it
    vec = (rots * centre.inv()).as_rotvec(degrees=True)
    mean_vec, sd = _weighted(vec, std, tau_deg)
    mean = Rotation.from_rotvec(mean_vec, degrees=True) * centre
    return {"rotation_F_P": mean.as_quat(canonical=True).tolist(), "rotation_std_deg": sd.tolist(),
            "prior_rotation_std_deg": np.sqrt(sd**2 + tau_deg**2).tolist(), "n_rotation_sessions": len(sessions)}


def session_grip_rotation(fingertip_rotations_W: Rotation, pen_rotations_D: Rotation, rotation_W_D: Rotation,
                          rotation_std_deg) -> tuple[np.ndarray, np.ndarray]:
    """One session's grip rotation R_F_P (quaternion x, y, z, w) and its σ per axis (deg), from the
    tracked fingertip rotations R_W_F,i, the pen's R_D_P,i and the calibrated R_W_D with its σ
    (deg per axis) (module doc). Needs at least 2 presses."""
    per_press = fingertip_rotations_W.inv() * rotation_W_D * pen_rotations_D
    n = len(per_press)
    if n < 2:
        raise ValueError("a grip rotation needs at least 2 presses with a fingertip rotation")
    mean = per_press.mean()
    spread = (per_press * mean.inv()).as_rotvec(degrees=True)
    sd = np.sqrt(np.var(spread, axis=0, ddof=1) / n + np.asarray(rotation_std_deg, dtype=float) ** 2)
    return mean.as_quat(canonical=True), sd


def grip_rotation_of(presses, estimate) -> tuple[np.ndarray, np.ndarray] | None:
    """``session_grip_rotation`` of a calibrated session: its presses (``core.Press``) that the
    estimate kept and that carry a fingertip rotation, through the estimate's pose and rotation σ;
    None when fewer than 2 such presses remain."""
    dropped = set(estimate.outliers)
    keep = [p for i, p in enumerate(presses) if i not in dropped and p.fingertip_orientation is not None]
    if len(keep) < 2:
        return None
    return session_grip_rotation(Rotation.concatenate([p.fingertip_orientation for p in keep]),
                                 Rotation.concatenate([p.pen_orientation for p in keep]),
                                 estimate.pose.rotation, estimate.rotation_std_deg)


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
                     "session_id": str(s.get("session_id", "")), **_rotation_fields(s)} for s in rec["sessions"]]
        if any(len(s["offset_P"]) != 3 or len(s["std_m"]) != 3 or not all(np.isfinite(s["offset_P"] + s["std_m"]))
               or min(s["std_m"]) <= 0 for s in sessions):
            return None
    except (KeyError, TypeError, ValueError):
        return None
    return {"user": user, "sessions": sessions, **(combine(sessions) or {})}


def _rotation_fields(s: dict) -> dict:
    """A stored session's grip rotation, checked (a unit quaternion, three σ > 0), or nothing."""
    if s.get("rotation_F_P") is None:
        return {}
    q = [float(x) for x in s["rotation_F_P"]]
    sd = [float(x) for x in s["rotation_std_deg"]]
    if len(q) != 4 or len(sd) != 3 or not all(np.isfinite(q + sd)) or min(sd) <= 0 or abs(np.linalg.norm(q) - 1) > 1e-6:
        raise ValueError("bad grip rotation")
    return {"rotation_F_P": q, "rotation_std_deg": sd}


def add_session(state_dir, user: str, offset_P, std_m, session_id: str, rotation_F_P=None, rotation_std_deg=None) -> dict:
    """Add one session's offset estimate (and, when given, its grip rotation R_F_P as a quaternion
    x, y, z, w with σ per axis in deg: ``session_grip_rotation``) to ``user``'s profile, store it
    atomically; the new profile."""
    path = _path(state_dir, user)
    old = load(state_dir, user)
    new = {"offset_P": [float(x) for x in offset_P], "std_m": [float(x) for x in std_m], "session_id": str(session_id)}
    if rotation_F_P is not None:
        new.update(_rotation_fields({"rotation_F_P": rotation_F_P, "rotation_std_deg": rotation_std_deg}))
    sessions = (old["sessions"] if old else []) + [new]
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
