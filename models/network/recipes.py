"""What each recipe feeds the network and how its output becomes T_W_D. numpy only.

``paper`` (§2.2, §2.4): the raw 10 × 13 rows (``inputs``); output 7 = position of {D} in {W}
× POSITION_SCALE (3) and the quaternion of R_W_D (x, y, z, w) (4), normalised on decoding.

``refine`` (ours): rows expressed in the geometric pre-fit's frame {D0} (``canonical``):
HMD position in {D0} × POSITION_SCALE, the fingertip's residual f_D0 − (p_i + R_i·o) ×
RESIDUAL_SCALE, stylus position × POSITION_SCALE and quaternion; still 10 × 13, zero-padded.
Output 9 = the correction T_D0_D: translation in {D0} × RESIDUAL_SCALE (3), then the first two
columns of R_D0_D minus those of the identity, × ROTATION_SCALE (6, the continuous 6D
representation of Zhou et al. 2019), so a zero output means "keep the pre-fit".

``hybrid`` (ours): ``refine``'s layout and output, but {D0} comes from ``canonical.gn_fit``, a
robust view-ray-weighted Gauss–Newton fit (the geometric estimator's model, vectorised), so the
network refines a fit that is already close to the geometric optimum.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.errors import ConfigError
from hapticalign.models.network import canonical, inputs

# 1 cm of residual → 0.5, the order of a quaternion's elements.
RESIDUAL_SCALE = 50.0
# 1° of correction → ≈ 0.17 per 6D element, the weight of ≈ 3.5 mm at the workspace's edge.
ROTATION_SCALE = 10.0

RECIPES = ("paper", "refine", "hybrid")


@dataclass
class Encoded:
    """Network input (B, 10, 13) float32 and what decoding needs (the pre-fit, for ``refine``)."""

    x: np.ndarray
    r_W_D0: np.ndarray | None = None
    t_W_D0: np.ndarray | None = None


def output_size(recipe: str) -> int:
    return {"paper": 7, "refine": 9, "hybrid": 9}[check_recipe(recipe)]


def check_recipe(recipe: str) -> str:
    if recipe not in RECIPES:
        raise ConfigError(f"unknown network recipe {recipe!r}; expected one of {', '.join(RECIPES)}")
    return recipe


def encode(recipe: str, hmd_W, fingertip_W, pen_position_D, pen_quat_D, counts) -> Encoded:
    """Inputs for a batch: arrays (B, N ≤ 9, 3|4) in metres / (x, y, z, w), ``counts`` (B,) real rows."""
    check_recipe(recipe)
    counts = np.asarray(counts)
    if recipe == "paper":
        return Encoded(inputs.pad(inputs.rows(hmd_W, fingertip_W, pen_position_D, pen_quat_D), counts))
    if recipe == "refine":
        r, t, o, r_pen = canonical.prefit(fingertip_W, pen_position_D, pen_quat_D, counts)
    else:
        r, t, o, r_pen = canonical.gn_fit(hmd_W, fingertip_W, pen_position_D, pen_quat_D, counts)
    f_D0 = canonical.to_fit_frame(np.asarray(fingertip_W, dtype=float), r, t)
    h_D0 = canonical.to_fit_frame(np.asarray(hmd_W, dtype=float), r, t)
    pen = np.asarray(pen_position_D, dtype=float)
    resid = f_D0 - (pen + np.einsum("bnij,bj->bni", r_pen, o))
    rows = np.concatenate(
        [
            h_D0 * inputs.POSITION_SCALE,
            resid * RESIDUAL_SCALE,
            pen * inputs.POSITION_SCALE,
            inputs.canonical_quat(pen_quat_D),
        ],
        axis=-1,
    )
    return Encoded(inputs.pad(rows, counts), r, t)


def target(recipe: str, enc: Encoded, truth_position_W, truth_quat_W) -> np.ndarray:
    """Training target (B, output_size) for true T_W_D given as positions (B, 3) m and quaternions (B, 4)."""
    pos = np.asarray(truth_position_W, dtype=float)
    quat = np.asarray(truth_quat_W, dtype=float)
    if recipe == "paper":
        return np.concatenate([pos * inputs.POSITION_SCALE, inputs.canonical_quat(quat)], -1).astype(np.float32)
    r_true = Rotation.from_quat(quat).as_matrix()
    r_corr = np.einsum("bji,bjk->bik", enc.r_W_D0, r_true)  # R_D0_D = R_W_D0ᵀ R_W_D
    t_corr = np.einsum("bji,bj->bi", enc.r_W_D0, pos - enc.t_W_D0)
    six = np.concatenate([r_corr[:, :, 0] - (1, 0, 0), r_corr[:, :, 1] - (0, 1, 0)], -1)
    return np.concatenate([t_corr * RESIDUAL_SCALE, six * ROTATION_SCALE], -1).astype(np.float32)


def rotation_from_6d(a1: np.ndarray, a2: np.ndarray) -> np.ndarray:
    """Gram–Schmidt of two 3-vectors (B, 3) into rotation matrices (B, 3, 3) (columns b1, b2, b1 × b2)."""
    b1 = a1 / np.linalg.norm(a1, axis=-1, keepdims=True)
    a2 = a2 - np.sum(b1 * a2, -1, keepdims=True) * b1
    b2 = a2 / np.linalg.norm(a2, axis=-1, keepdims=True)
    return np.stack([b1, b2, np.cross(b1, b2)], axis=-1)


def decode(recipe: str, enc: Encoded, y: np.ndarray) -> tuple[np.ndarray, Rotation]:
    """Network outputs (B, output_size) → positions of {D} in {W} (B, 3) m and R_W_D (Rotation of B)."""
    y = np.asarray(y, dtype=float)
    if recipe == "paper":
        return y[:, :3] / inputs.POSITION_SCALE, Rotation.from_quat(y[:, 3:7])  # from_quat normalises
    t_corr = y[:, :3] / RESIDUAL_SCALE
    six = y[:, 3:9] / ROTATION_SCALE
    r_corr = rotation_from_6d(six[:, :3] + (1, 0, 0), six[:, 3:] + (0, 1, 0))
    r = np.einsum("bij,bjk->bik", enc.r_W_D0, r_corr)
    t = np.einsum("bij,bj->bi", enc.r_W_D0, t_corr) + enc.t_W_D0
    return t, Rotation.from_matrix(r)
