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
    h = np.einsum("bn,bni,bnj->bij", w, x_D - cx[:, None], f_W - cf[:, None])
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.einsum("bji,bkj->bik", vt, u)))
    diag = np.ones(u.shape[:-1])
    diag[:, 2] = d
    r = np.einsum("bji,bj,bkj->bik", vt, diag, u)
    t = cf - np.einsum("bij,bj->bi", r, cx)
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
        x = p + np.einsum("bnij,bj->bni", r_pen, o)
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
