"""The paper's own figures (Tables 1, 3–8; mm and degrees, in its Unity axes) and the error columns
of one simulated condition, as ``bench accuracy`` computes and its report prints them."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.bench import bounds, metrics

# Noise profiles every scoreboard shows: the first is the default the detailed tables describe.
# low and anisotropic since issue 27 (a tracker with no shared error; one with its jitter 3× along the view ray)
PROFILES = ("field", "legacy", "low", "anisotropic")
# Sessions with gross errors have this many presses, as has the clean condition they are set against.
NOISE_PRESSES = 9
NOISE_SIZES_M = (0.01, 0.02, 0.03)


# The paper's figures (Tables 1, 3–8), mm and degrees, its axes.
PAPER_T1 = {  # metric: (min, mean, max, median, p99.9)
    "distance": (0.022, 2.178, 17.783, 1.760, 11.692),
    "x": (0, 0.629, 4.210, 0.466, 2.933), "y": (0, 0.678, 2.848, 0.5912, 2.213), "z": (0, 1.713, 17.670, 1.117, 11.644),
    "rx": (None, 0.533, 2.340, 0.420, 2.238), "ry": (None, 0.288, 1.039, 0.239, 0.980), "rz": (None, 0.086, 0.170, 0.085, 0.162),
}


PAPER_T3 = {6: (2.722, 0.849, 0.844, 2.445), 7: (2.743, 0.854, 0.842, 2.467), 8: (2.720, 0.847, 0.8434, 2.443), 9: (2.717, 0.848, 0.837, 2.442)}


PAPER_T4 = {6: (0.730, 0.367, 0.092), 7: (0.733, 0.368, 0.092), 8: (0.732, 0.368, 0.092), 9: (0.727, 0.368, 0.092)}


PAPER_T5 = {0.03: (0.749, 0.392, 0.094), 0.06: (0.740, 0.379, 0.093), 0.09: (0.738, 0.372, 0.093),
            0.10: (0.737, 0.373, 0.093), 0.12: (0.736, 0.371, 0.093)}


PAPER_T6 = {  # (count, cm): distance RMSE, x, y, z (mm)
    (1, 1): (2.732, 0.851, 0.842, 2.456), (1, 2): (2.750, 0.850, 0.842, 2.476), (1, 3): (2.879, 0.854, 0.838, 2.618),
    (2, 1): (2.750, 0.850, 0.846, 2.475), (2, 2): (2.866, 0.848, 0.840, 2.605), (2, 3): (3.011, 0.857, 0.838, 2.763),
    (3, 1): (2.756, 0.858, 0.841, 2.481), (3, 2): (2.941, 0.854, 0.838, 2.687), (3, 3): (3.129, 0.867, 0.835, 2.888),
    (4, 1): (2.768, 0.858, 0.840, 2.494), (4, 2): (2.995, 0.860, 0.838, 2.744), (4, 3): (3.297, 0.863, 0.833, 3.071),
    (5, 1): (2.797, 0.848, 0.840, 2.530), (5, 2): (3.048, 0.855, 0.836, 2.803), (5, 3): (3.331, 0.864, 0.830, 3.108),
}


PAPER_T7 = {(1, 3): (0.731, 0.367, 0.092), (2, 3): (0.731, 0.368, 0.092), (3, 3): (0.733, 0.368, 0.092),
            (4, 3): (0.732, 0.368, 0.092), (5, 3): (0.731, 0.368, 0.092)}


PAPER_NOISE_FREE = (2.726, 0.850, 0.842, 2.449, 0.731, 0.368, 0.092)


PAPER_T8 = {"network": PAPER_NOISE_FREE, "deterministic": (30.854, 23.778, 16.228, 12.084, 17.817, 4.648, 4.465)}


# The paper's figures sit beside the rows of the faithful reproduction.
PAPER_NET = "network:paper"


@dataclass
class Result:
    """Estimates of one method on a list of sessions (NaN rows where the method failed)."""
    t: np.ndarray
    q: np.ndarray
    failures: int = 0
    seconds: float = 0.0
    pos_std: np.ndarray | None = None      # (N, 3) m, the method's reported σ (NaN where none)
    rot_std: np.ndarray | None = None      # (N, 3) deg
    outliers: list | None = None           # per session, the presses the method named as outliers


@dataclass
class Condition:
    sessions: list
    results: dict = field(default_factory=dict)

    @property
    def truth_t(self):
        return np.array([s.truth.translation for s in self.sessions])

    @property
    def truth_q(self):
        return np.array([s.truth.quat_xyzw for s in self.sessions])


def errors(cond: Condition, name: str) -> dict:
    """Error columns in the paper's axes: distance, |Δ| per axis (mm), Euler per axis and geodesic (deg)."""
    r = cond.results[name]
    ok = np.all(np.isfinite(r.t), axis=1)
    tab = metrics.pose_error_table(r.t[ok], Rotation.from_quat(r.q[ok]), cond.truth_t[ok], Rotation.from_quat(cond.truth_q[ok]))
    d = tab["position_signed"] * 1000
    # internal (forward, left, up) → paper/Unity (right, up, forward): |x| = |left|, |y| = |up|, |z| = |forward|
    axis = np.abs(d[:, [1, 2, 0]])
    return {"distance": tab["distance"] * 1000, "x": axis[:, 0], "y": axis[:, 1], "z": axis[:, 2],
            "rx": tab["euler_axis_deg"][:, 0], "ry": tab["euler_axis_deg"][:, 1], "rz": tab["euler_axis_deg"][:, 2],
            "geodesic": tab["geodesic_deg"], "signed_W_m": tab["position_signed"], "rotvec_deg": tab["rotvec_deg"],
            "n": int(ok.sum()), "failures": r.failures}


def rms(v) -> float:
    return float(metrics.rmse(np.asarray(v)))


def fisher(cond: Condition) -> dict:
    """Mean lower bounds over the sessions (``hapticalign.bench.bounds``)."""
    return bounds.summarise([bounds.session_bounds(s) for s in cond.sessions])
