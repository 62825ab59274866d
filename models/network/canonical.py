"""The geometric pre-fit that the ``refine`` recipe's network corrects. numpy + scipy only.

A closed-form rigid fit (Kabsch/Umeyama with the det correction) of T_W_D0 mapping the stylus's
fingertip points p_i + R_i·o in {D} onto the tracked fingertips f_i in {W}, alternated a few
times with a least-squares update of the fingertip offset o in {P} held near the nominal grip by
a ridge prior. Everything the network then sees is expressed in that fitted frame {D0}, so an
input does not depend on where the device stands in the world nor on its yaw: the network only
learns the residual correction T_D0_D, which is what lets it generalize to unseen placements.
Batched over a leading axis; ``counts`` marks how many of the 9 rows are real presses.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.stylus import FINGERTIP_OFFSET_PRIOR_STD_M, NOMINAL_FINGERTIP_OFFSET_P

# Assumed fingertip tracking noise (1σ per axis, m) that weighs the offset update against its prior.
FIT_NOISE_STD_M = 0.01
FIT_ITERATIONS = 4


def _mask(counts: np.ndarray, n: int) -> np.ndarray:
    return (np.arange(n) < np.asarray(counts)[..., None]).astype(float)


def kabsch(x_D: np.ndarray, f_W: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted rigid fit R, t with f ≈ R x + t: x, f (B, N, 3), weights (B, N) → (B, 3, 3), (B, 3)."""
    ws = w.sum(-1, keepdims=True)
    cx = (w[..., None] * x_D).sum(-2) / ws
    cf = (w[..., None] * f_W).sum(-2) / ws
    h = np.swapaxes(w[..., None] * (x_D - cx[:, None]), 1, 2) @ (f_W - cf[:, None])
    u, _, vt = np.linalg.svd(h)
    v, ut = np.swapaxes(vt, 1, 2), np.swapaxes(u, 1, 2)
    d = np.sign(np.linalg.det(v @ ut))
    diag = np.ones(u.shape[:-1])
    diag[:, 2] = d
    r = (v * diag[:, None, :]) @ ut
    t = cf - (r @ cx[..., None])[..., 0]
    return r, t


def prefit(fingertip_W, pen_position_D, pen_quat_D, counts):
    """Fit T_W_D0 and the offset: returns (R_W_D0 (B,3,3), t_W_D0 (B,3), offset_P (B,3)).

    Inputs (B, N, 3|4) in metres / quaternion (x, y, z, w); rows at index ≥ counts are ignored.
    """
    f = np.asarray(fingertip_W, dtype=float)
    p = np.asarray(pen_position_D, dtype=float)
    b, n = f.shape[:2]
    w = _mask(counts, n)
    q = np.asarray(pen_quat_D, dtype=float).reshape(-1, 4).copy()
    q[w.reshape(-1) == 0] = (0.0, 0.0, 0.0, 1.0)
    r_pen = Rotation.from_quat(q).as_matrix().reshape(b, n, 3, 3)
    o = np.broadcast_to(NOMINAL_FINGERTIP_OFFSET_P, (b, 3)).copy()
    prior_w = (FIT_NOISE_STD_M / np.asarray(FINGERTIP_OFFSET_PRIOR_STD_M)) ** 2
    for _ in range(FIT_ITERATIONS):
        x = p + (r_pen @ o[:, None, :, None])[..., 0]
        r, t = kabsch(x, f, w)
        # o = argmin Σ_i |R (p_i + R_i o) + t − f_i|² + Σ_k prior_w_k (o_k − o_nom,k)², per set.
        resid_D = np.einsum("bji,bnj->bni", r, f - t[:, None, :]) - p  # R^T(f - t) - p = R_i o
        a = np.einsum("bn,bnij->bij", w, np.eye(3)[None, None]) + np.diag(prior_w)[None]
        rhs = np.einsum("bn,bnji,bnj->bi", w, r_pen, resid_D) + prior_w * NOMINAL_FINGERTIP_OFFSET_P
        o = np.linalg.solve(a, rhs[..., None])[..., 0]
    x = p + np.einsum("bnij,bj->bni", r_pen, o)
    r, t = kabsch(x, f, w)
    return r, t, o, r_pen


def to_fit_frame(points_W: np.ndarray, r_W_D0: np.ndarray, t_W_D0: np.ndarray) -> np.ndarray:
    """Points (B, N, 3) in {W} expressed in {D0}."""
    return np.einsum("bji,bnj->bni", r_W_D0, points_W - t_W_D0[:, None, :])


# View-ray noise the Gauss–Newton fit weighs presses by (m, 1σ): the hand tracker sees depth worst.
# Same assumptions as the geometric estimator's FingertipNoiseModel defaults (along 6 mm, across
# 2.5 mm, grip jitter 1.5 mm).
GN_ALONG_STD_M = (0.006**2 + 0.0015**2) ** 0.5
GN_ACROSS_STD_M = (0.0025**2 + 0.0015**2) ** 0.5
GN_ITERATIONS = 8
# Huber threshold on a press's whitened residual norm: beyond it the press's weight falls as 1/r,
# so a 1–3 cm gross error cannot drag the fit.
GN_HUBER = 3.0
GN_TUKEY = 6.0


def _skew(v: np.ndarray) -> np.ndarray:
    z = np.zeros(v.shape[:-1])
    return np.stack([
        np.stack([z, -v[..., 2], v[..., 1]], -1),
        np.stack([v[..., 2], z, -v[..., 0]], -1),
        np.stack([-v[..., 1], v[..., 0], z], -1),
    ], -2)


def gn_fit(hmd_W, fingertip_W, pen_position_D, pen_quat_D, counts, iterations: int = GN_ITERATIONS):
    """Robust, view-ray-weighted fit of (R_W_D0, t_W_D0, offset) started from ``prefit``.

    Gauss–Newton on f_i ≈ R (p_i + R_i o) + t with each press whitened by its HMD→fingertip ray
    covariance, Huber-reweighted, and the offset held by the ridge prior; left rotation updates
    R ← exp([δθ]×) R. Same inputs and outputs as ``prefit``.
    """
    f = np.asarray(fingertip_W, dtype=float)
    h = np.asarray(hmd_W, dtype=float)
    p = np.asarray(pen_position_D, dtype=float)
    b, n = f.shape[:2]
    w_mask = _mask(counts, n)
    r, t, o, r_pen = prefit(f, p, pen_quat_D, counts)
    ray = f - h
    u = ray / np.maximum(np.linalg.norm(ray, axis=-1, keepdims=True), 1e-6)
    uu = u[..., :, None] * u[..., None, :]
    whiten = (np.eye(3) - uu) / GN_ACROSS_STD_M + uu / GN_ALONG_STD_M  # Σ^(-1/2), (B, N, 3, 3)
    prior = 1.0 / np.asarray(FINGERTIP_OFFSET_PRIOR_STD_M) ** 2
    eye = np.broadcast_to(np.eye(3), (b, n, 3, 3))
    for it in range(iterations):
        x = p + (r_pen @ o[:, None, :, None])[..., 0]
        rx = (r[:, None] @ x[..., None])[..., 0]
        res = f - (rx + t[:, None, :])
        jac = np.concatenate([-_skew(rx), eye, r[:, None] @ r_pen], axis=-1)  # (B, N, 3, 9)
        jw = whiten @ jac
        rw = (whiten @ res[..., None])[..., 0]
        norm = np.linalg.norm(rw, axis=-1)
        if it < iterations // 2:
            wt = w_mask * np.where(norm <= GN_HUBER, 1.0, GN_HUBER / np.maximum(norm, 1e-12))
        else:  # redescending (Tukey) once the Huber fit is close: a gross error gets no weight
            wt = w_mask * np.where(norm < GN_TUKEY, (1 - (norm / GN_TUKEY) ** 2) ** 2, 0.0) + 1e-9
        jw2 = jw.reshape(b, n * 3, 9)
        jwt = np.swapaxes(jw2 * np.repeat(wt, 3, axis=1)[..., None], 1, 2)  # (B, 9, 3N), weighted
        hess = jwt @ jw2
        grad = (jwt @ rw.reshape(b, n * 3, 1))[..., 0]
        hess[:, 6:, 6:] += np.diag(prior)
        grad[:, 6:] += prior * (NOMINAL_FINGERTIP_OFFSET_P - o)
        step = np.linalg.solve(hess, grad[..., None])[..., 0]
        r = np.einsum("bij,bjk->bik", Rotation.from_rotvec(step[:, :3]).as_matrix(), r)
        t = t + step[:, 3:6]
        o = o + step[:, 6:9]
    return r, t, o, r_pen
