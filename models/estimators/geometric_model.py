"""The geometric fit's model arithmetic: one session's numbers arranged for the fit, its residuals
and Jacobian, and the χ² of many inlier subsets at once (models/estimators/geometric.py has the
model and the steps that use these).

x = (φ, t, o): φ a left rotation increment of R_W_D (rad), t = t_W_D (m), o the fingertip offset
in {P} (m). Press i predicts the fingertip R (pᵢ + Rᵢ o) + t; its residual is predicted − measured.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from itertools import combinations
from typing import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import Press
from hapticalign.models.estimators.noise import FingertipNoiseModel

N_PARAMS = 9  # δθ (3, rad), t (3, m), o (3, m)


def _skew(v: np.ndarray) -> np.ndarray:
    """(…, 3) → (…, 3, 3) cross-product matrices."""
    out = np.zeros(v.shape + (3,))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def _left_jacobian(phi: np.ndarray) -> np.ndarray:
    """SO(3) left Jacobian: d/dφ of exp([φ]×)R·x is −[exp([φ]×)R·x]× · J_l(φ)."""
    theta = float(np.sqrt(phi @ phi))
    k = _skew(phi)
    if theta < 1e-8:
        return np.eye(3) + 0.5 * k
    return np.eye(3) + (1 - np.cos(theta)) / theta**2 * k + (theta - np.sin(theta)) / theta**3 * (k @ k)


@dataclass
class _State:
    R: np.ndarray  # R_W_D as a 3×3 matrix (the fit's inner loops multiply matrices, not Rotations)
    t: np.ndarray  # t_W_D (m)
    o: np.ndarray  # fingertip offset in {P} (m)

    @property
    def rotation(self) -> Rotation:
        return Rotation.from_matrix(self.R)


class _Session:
    """The numbers of one session, arranged for the fit."""

    def __init__(self, presses: Sequence[Press], noise: FingertipNoiseModel, o_prior: np.ndarray, o_std: np.ndarray):
        self.n = len(presses)
        self.f = np.array([p.fingertip_position for p in presses], dtype=float)
        self.h = np.array([p.hmd_position for p in presses], dtype=float)
        self.p = np.array([p.pen_position for p in presses], dtype=float)
        self.rp = np.stack([p.pen_orientation.as_matrix() for p in presses])
        along, across = noise.view_ray_parts(self.h, self.f)
        # (3n, 3n) block-diagonal parts of the independent error, along / across each view ray (m²)
        self.along_cov = np.zeros((3 * self.n, 3 * self.n))
        self.across_cov = np.zeros((3 * self.n, 3 * self.n))
        for i in range(self.n):
            self.along_cov[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = along[i]
            self.across_cov[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = across[i]
        # the model's σ along / across the ray at unit factors (m), for the fitted anisotropy
        self.along_std_m = float(np.sqrt(noise.along_ray_std_m**2 + noise.jitter_std_m**2))
        self.across_std_m = float(np.sqrt(noise.across_ray_std_m**2 + noise.jitter_std_m**2))
        self.white_cov = self.along_cov + self.across_cov
        self.bias_cov = noise.bias_covariance(self.f)
        self.scales = (1.0, 1.0, 1.0)
        self.cov = self.white_cov + self.bias_cov
        self.o_prior = o_prior
        self.o_std = o_std
        self._whiteners: dict[tuple, np.ndarray] = {}

    @staticmethod
    def rows(idx) -> np.ndarray:
        idx = np.asarray(idx, dtype=int)
        return (3 * idx[:, None] + np.arange(3)).ravel()

    def set_scales(self, along: float, across: float, bias: float) -> None:
        """Scale the three parts of the covariance: the independent error along the view ray, the
        independent error across it (each with its share of the grip jitter), the shared part
        (bias, field)."""
        self.scales = (float(along), float(across), float(bias))
        self.cov = along * self.along_cov + across * self.across_cov + bias * self.bias_cov
        self._whiteners.clear()

    def parts(self, idx) -> np.ndarray:
        """(3, 3m, 3m): the three unscaled covariance parts over the presses ``idx`` (m²)."""
        rows = self.rows(idx)
        return np.stack([c[np.ix_(rows, rows)] for c in (self.along_cov, self.across_cov, self.bias_cov)])

    @property
    def white_scale(self) -> float:
        """The larger factor on the independent part (the residuals' excess over the model)."""
        return max(self.scales[0], self.scales[1])

    def whitener(self, idx) -> np.ndarray:
        """W with Wᵀ W = C⁻¹ over the presses ``idx`` (inverse Cholesky factor, cached)."""
        key = tuple(int(i) for i in idx)
        w = self._whiteners.get(key)
        if w is None:
            rows = self.rows(key)
            w = np.linalg.inv(np.linalg.cholesky(self.cov[np.ix_(rows, rows)]))
            self._whiteners[key] = w
        return w

    def points_D(self, o: np.ndarray, idx=None) -> np.ndarray:
        """Fingertip positions in {D} implied by offset o (m)."""
        idx = slice(None) if idx is None else idx
        return self.p[idx] + self.rp[idx] @ o

    def residual_and_jacobian(self, state: _State, idx, white):
        """Whitened residuals (predicted − measured, then prior rows) and their Jacobian in x = (φ, t, o).

        φ is a left rotation increment at the state (R ← exp([φ]×) R, taken at φ = 0).
        """
        raw, j = self.raw_linearisation(state, idx)
        prior_r, prior_j = self.prior_rows(state)
        return np.concatenate([white @ raw, prior_r]), np.vstack([white @ j, prior_j])

    def raw_linearisation(self, state: _State, idx=None) -> tuple[np.ndarray, np.ndarray]:
        """Unwhitened residuals (3m,) and Jacobian (3m, 9) of the presses ``idx`` (all when None)."""
        sel = slice(None) if idx is None else idx
        return _linearise(state.R, state.t, state.o, self.p[sel], self.rp[sel], self.f[sel])

    def prior_rows(self, state: _State) -> tuple[np.ndarray, np.ndarray]:
        """The offset prior as 3 whitened residual rows and their Jacobian."""
        prior_j = np.zeros((3, N_PARAMS))
        prior_j[:, 6:9] = np.diag(1.0 / self.o_std)
        return (state.o - self.o_prior) / self.o_std, prior_j

    def subset_scorer(self, raw: np.ndarray, j: np.ndarray, prior_r: np.ndarray, prior_j: np.ndarray):
        """A function of subsets (K, m) of presses: the χ² of each after one Gauss-Newton step from
        one linearisation, ``raw`` / ``j`` the unwhitened residuals and Jacobian of all presses
        (``raw_linearisation``), ``prior_r`` / ``prior_j`` the prior rows.

        Leaving presses L out is the same as giving each of them a free shift (the mean-shift
        outlier model): minimising (r − Jx − E_L δ)ᵀ C⁻¹ (r − Jx − E_L δ) over δ leaves the Schur
        complement of C⁻¹, which is (C_SS)⁻¹ of the presses S kept, however correlated the errors.
        So one fit of all presses serves every subset: with A, b the whitened Jacobian and
        residual of all presses (prior rows below), e = (I − A A⁺) b the fit's whitened residual,
        g = Wᵀ e and N = Wᵀ (I − A A⁺) W over the press rows (WᵀW = C⁻¹), the subset's χ² is
        |e|² − g_Lᵀ (N_LL)⁻¹ g_L: one 3|L| × 3|L| solve per subset, not a Cholesky of each
        subset's covariance and a QR of its Jacobian.
        """
        n = self.n
        w = self.whitener(range(n))
        a = np.vstack([w @ j, prior_j])
        b = np.concatenate([w @ raw, prior_r])
        q, _ = np.linalg.qr(a)
        e = b - q @ (q.T @ b)
        chi0 = float(e @ e)
        qw = q[: 3 * n].T @ w                                   # (9, 3n)
        nmat = w.T @ w - qw.T @ qw                              # Wᵀ (I − QQᵀ) W over the press rows
        g = w.T @ e[: 3 * n]

        def scores(subsets) -> np.ndarray:
            subsets = np.asarray(subsets, dtype=int)
            k, m = subsets.shape
            if m == n:
                return np.full(k, chi0)
            keep = np.zeros((k, n), dtype=bool)
            keep[np.arange(k)[:, None], subsets] = True
            left = np.nonzero(~keep)[1].reshape(k, n - m)
            rows = (3 * left[:, :, None] + np.arange(3)).reshape(k, 3 * (n - m))
            g_l = g[rows]
            solved = np.linalg.solve(nmat[rows[:, :, None], rows[:, None, :]], g_l[..., None])[..., 0]
            return chi0 - np.einsum("ki,ki->k", g_l, solved)

        return scores


@lru_cache(maxsize=256)
def _subsets(n: int, size: int) -> tuple:
    """Every ``size``-subset of range(n), in ``itertools.combinations`` order (reused: sessions repeat n)."""
    return tuple(combinations(range(n), size))


def _linearise(R: np.ndarray, t: np.ndarray, o: np.ndarray, p: np.ndarray, rp: np.ndarray, f: np.ndarray):
    """The model's unwhitened residuals (3m,) and Jacobian (3m, 9) in x = (φ, t, o) at (R, t, o), for
    presses with pen positions ``p`` (m, 3), pen rotations ``rp`` (m, 3, 3) and fingertips ``f``."""
    ra = (p + rp @ o) @ R.T
    m = len(p)
    j = np.empty((m, 3, N_PARAMS))
    j[:, :, 0:3] = -_skew(ra)
    j[:, :, 3:6] = np.eye(3)
    j[:, :, 6:9] = R @ rp
    return (ra + t - f).ravel(), j.reshape(3 * m, N_PARAMS)


def _dof(m: int) -> int:
    return 3 * m + 3 - N_PARAMS
