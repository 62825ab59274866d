"""What a replay found: per press and for the final pose, against what the session recorded.

``Tolerance``: the decisions must be identical; the final pose must agree within 0.1 mm and
0.01° (replay uses the recorded samples bit for bit, so a deterministic estimator reproduces the
pose to ~1e-9 m; the slack only absorbs float summation order). Poses are T_W_D in internal {W}
(metres, quaternion x, y, z, w); the recorded base_pose messages are read back under the frame
contract they carry (``recorded_base_pose``).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.conventions import axis_map, position_to_internal
from hapticalign.core import Estimate, Pose, pose_error
from hapticalign.daemon.wire.payloads import pose_from_message


@dataclass(frozen=True)
class Tolerance:
    """How far a replay may drift from the recording and still pass: mm and degrees on the final pose."""

    position_mm: float = 0.1
    rotation_deg: float = 0.01


@dataclass
class PressOutcome:
    """One replayed capture next to the recorded one (``recorded`` None when the file has none)."""

    index: int
    press_time_ns: int
    accepted: bool
    reason: str | None
    detail: str
    info: dict
    press: dict | None
    recorded: dict | None

    @property
    def matches(self) -> bool:
        r = self.recorded
        return r is not None and bool(r.get("accepted")) == self.accepted and r.get("reason") == self.reason

    def to_json(self) -> dict:
        out = {"index": self.index, "press_time_ns": self.press_time_ns, "accepted": self.accepted,
               "reason": self.reason, "detail": self.detail, "info": self.info, "press": self.press,
               "recorded": None if self.recorded is None else {
                   "accepted": bool(self.recorded.get("accepted")), "reason": self.recorded.get("reason"),
                   "detail": self.recorded.get("detail", "")},
               "match": self.matches}
        return out


def estimate_json(est: Estimate, n_presses: int) -> dict:
    """An estimate in internal {W}: position m, quaternion (x, y, z, w) with w >= 0, σ per axis."""
    q = est.pose.quat_xyzw
    q = -q if q[3] < 0 else q
    out = {"n_presses": int(n_presses), "method": est.method, "position": est.pose.translation.tolist(),
           "orientation": q.tolist(), "position_std_m": np.asarray(est.position_std_m, dtype=float).tolist(),
           "rotation_std_deg": np.asarray(est.rotation_std_deg, dtype=float).tolist(),
           "outliers": [int(i) for i in est.outliers]}
    return out


def difference(a: Pose, b: Pose) -> dict:
    """``a`` against ``b``: position difference (mm, norm and per {W} axis) and geodesic angle (deg)."""
    dpos, ang = pose_error(a, b)
    return {"position_mm": float(np.linalg.norm(dpos) * 1e3), "position_axes_mm": (dpos * 1e3).tolist(),
            "rotation_deg": float(ang)}


@dataclass
class ReplayReport:
    """What a replay found; ``to_json()`` is the ``hapticalign replay --json`` output."""

    path: str
    complete: bool
    warnings: list[str]
    config_source: str
    method: str
    recorded_method: str
    presses: list[PressOutcome]
    estimates: list[dict]
    state: str
    finish_reason: str | None
    estimate: Estimate | None
    estimate_error: str | None
    recorded_final: dict | None
    recorded_captures: int
    truth: dict | None
    tolerance: Tolerance
    session: dict = field(default_factory=dict)
    # what the replay ran with, for the replay of the check presses after it (``replay.checks``); not in to_json
    config: object = None
    estimator: object = None
    session_presses: list = field(default_factory=list)

    @property
    def final_pose(self) -> Pose | None:
        return None if self.estimate is None else self.estimate.pose

    def recorded_pose(self) -> Pose | None:
        msg = self.recorded_final
        if msg is None:
            return None
        return recorded_base_pose(msg)

    def pose_difference(self) -> dict | None:
        """Replayed final pose against the recorded final pose (None when either is missing)."""
        rec = self.recorded_pose()
        if rec is None or self.estimate is None:
            return None
        return difference(self.estimate.pose, rec)

    def problems(self) -> list[str]:
        """Every way the replay disagrees with the recording beyond the tolerance; empty when it agrees."""
        out = []
        recorded = [p for p in self.presses if p.recorded is not None]
        last_recorded = max((p.index for p in recorded), default=0)
        for p in self.presses:
            if p.recorded is None and not self.complete and p.index > last_recorded:
                continue  # judged after the cut: the daemon's decision was lost with the rest of the file
            if p.recorded is None:
                out.append(f"press {p.index}: replay {'accepted' if p.accepted else 'rejected (' + str(p.reason) + ')'} it; the recording has no capture for it")
            elif not p.matches:
                r = p.recorded
                out.append(f"press {p.index}: replay {'accepted' if p.accepted else 'rejected (' + str(p.reason) + ')'} it, "
                           f"the recording {'accepted' if r.get('accepted') else 'rejected (' + str(r.get('reason')) + ')'} it")
        if self.recorded_captures > len(recorded):
            out.append(f"the recording has {self.recorded_captures} captures, replay made {len(self.presses)}")
        if not self.compares_methods:   # another method's pose is a comparison, not a disagreement
            out += self._pose_findings()
        return out

    def _pose_findings(self) -> list[str]:
        """How the final pose differs from the recorded one beyond the tolerance."""
        out = []
        rec = self.recorded_pose()
        if rec is not None and self.estimate is None:
            out.append(f"the recording has a final pose, replay has none ({self.estimate_error or 'too few presses'})")
        elif rec is None and self.estimate is not None and self.state == "finished":
            out.append("replay finished with a pose; the recording has none")
        diff = self.pose_difference()
        if diff is not None:
            if diff["position_mm"] > self.tolerance.position_mm:
                out.append(f"final position differs by {diff['position_mm']:.4f} mm (tolerance {self.tolerance.position_mm} mm)")
            if diff["rotation_deg"] > self.tolerance.rotation_deg:
                out.append(f"final rotation differs by {diff['rotation_deg']:.5f}° (tolerance {self.tolerance.rotation_deg}°)")
        return out

    @property
    def compares_methods(self) -> bool:
        """Replayed with another estimator than the recording's (``replay --method``): the capture
        decisions must still agree, the pose is a comparison between the two methods."""
        return self.method != self.recorded_method

    def comparison(self) -> list[str]:
        """With another method: where one of the two methods has no pose (empty otherwise; the pose
        difference itself is ``difference``)."""
        return [f for f in self._pose_findings() if "differs by" not in f] if self.compares_methods else []

    @property
    def ok(self) -> bool:
        return not self.problems()

    def to_json(self) -> dict:
        truth_err = None
        if self.truth is not None and self.estimate is not None:
            truth_err = difference(self.estimate.pose, Pose.from_quat(self.truth["position"], self.truth["orientation"]))
        return {
            "path": self.path,
            "complete": self.complete,
            "warnings": list(self.warnings),
            "session_id": self.session.get("session_id"),
            "software_version": self.session.get("software_version"),
            "config_source": self.config_source,
            "method": self.method,
            "recorded_method": self.recorded_method,
            "presses": [p.to_json() for p in self.presses],
            "accepted": sum(p.accepted for p in self.presses),
            "rejected": {r: sum(1 for p in self.presses if not p.accepted and p.reason == r)
                         for r in sorted({p.reason for p in self.presses if not p.accepted})},
            "estimates": list(self.estimates),
            "state": self.state,
            "finish_reason": self.finish_reason,
            "estimate": None if self.estimate is None else estimate_json(self.estimate, sum(p.accepted for p in self.presses)),
            "estimate_error": self.estimate_error,
            "recorded": {
                "captures": self.recorded_captures,
                "final": None if self.recorded_pose() is None else {
                    **self.recorded_pose().to_json(), "n_presses": self.recorded_final.get("n_presses"),
                    "method": self.recorded_final.get("method")},
            },
            "difference": self.pose_difference(),
            "truth_error": truth_err,
            "tolerance": dataclasses.asdict(self.tolerance),
            "problems": self.problems(),
            "compares_methods": self.compares_methods,
            "comparison": self.comparison(),
            "ok": self.ok,
        }


# ---------------------------------------------------------------------------------- loading


def recorded_base_pose(msg: dict) -> Pose:
    """A recorded ``/base_pose`` message back to internal T_W_D, under the frame contract it was
    published with. Messages without ``frame_contract`` are v1 (before 2026-12), whose rotation was
    published as Mᵀ R M; the XR samples of such a recording are internal values and replay as they are."""
    convention = msg.get("convention", "internal")
    if "frame_contract" in msg or convention == "internal":
        return pose_from_message(msg, convention=convention)
    m = axis_map(convention)
    rot = Rotation.from_matrix(m @ Rotation.from_quat(np.asarray(msg["orientation"], dtype=float)).as_matrix() @ m.T)
    return Pose(rot, position_to_internal(msg["position"], convention))
