"""Closed-form rigid registration (Arun / Kabsch / Umeyama, SVD with the reflection fix)."""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import Pose


def kabsch(points_a: np.ndarray, points_b: np.ndarray, weights: np.ndarray | None = None) -> Pose | None:
    """The rigid T_b_a minimising Σ wᵢ |bᵢ − (R aᵢ + t)|² (same units as the points).

    Returns None when the points do not fix a rotation (fewer than 3, or collinear within 1e-9).
    """
    a = np.asarray(points_a, dtype=float)
    b = np.asarray(points_b, dtype=float)
    w = np.ones(len(a)) if weights is None else np.asarray(weights, dtype=float)
    if len(a) < 3:
        return None
    w = w / w.sum()
    ca, cb = w @ a, w @ b
    h = (a - ca).T @ ((b - cb) * w[:, None])
    u, s, vt = np.linalg.svd(h)
    if s[1] <= 1e-9 * max(s[0], 1e-300):
        return None
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    rot = Rotation.from_matrix(r)
    return Pose(rot, cb - rot.apply(ca))


def kabsch_many(points_a: np.ndarray, points_b: np.ndarray, subsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unweighted Kabsch on many index subsets at once: (rotation matrices (K, 3, 3), translations (K, 3)).

    ``subsets`` (K, m) indexes the rows of the points; subsets whose points are collinear are left out.
    """
    a = np.asarray(points_a, dtype=float)[subsets]
    b = np.asarray(points_b, dtype=float)[subsets]
    ca, cb = a.mean(axis=1), b.mean(axis=1)
    h = np.swapaxes(a - ca[:, None], 1, 2) @ (b - cb[:, None])
    u, s, vt = np.linalg.svd(h)
    ok = s[:, 1] > 1e-9 * np.maximum(s[:, 0], 1e-300)
    v = np.swapaxes(vt, 1, 2)
    d = np.sign(np.linalg.det(v @ np.swapaxes(u, 1, 2)))
    d[d == 0] = 1.0
    fix = np.ones((len(d), 3))
    fix[:, 2] = d
    r = (v * fix[:, None, :]) @ np.swapaxes(u, 1, 2)
    t = cb - (r @ ca[..., None])[..., 0]
    return r[ok], t[ok]
