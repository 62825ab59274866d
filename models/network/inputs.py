"""Presses → the network's 10 × 13 input (paper §2.2, §2.4). numpy only: no torch here.

One row per press: HMD position (3) and fingertip position (3) in {W}, stylus position (3) in
{D}, all in metres multiplied by ``POSITION_SCALE``, then the stylus quaternion (x, y, z, w) of
R_D_P (4). N presses (6 ≤ N ≤ 9) fill the first N rows in the order given; rows N..9 are zero, so
every input has at least one padded row (Figure 4). The quaternion is put in the w ≥ 0
hemisphere: q and −q are the same rotation and the device may report either.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from hapticalign.core import Press
from hapticalign.errors import InputError

ROWS = 10
FEATURES = 13
MIN_PRESSES = 6
MAX_PRESSES = 9
# 2 / 0.431 m: the Touch's widest workspace range (431 mm) mapped onto (−1, 1), the range of a
# quaternion's elements (§2.4). The paper rounds it to 4.640.
POSITION_SCALE = 2.0 / 0.431
# Only fingertip positions more than this apart go into one input (§2.4: the pen's plus the
# finger's diameter).
MIN_FINGERTIP_SEPARATION_M = 0.032

# Column slices of a row.
HMD = slice(0, 3)
FINGERTIP = slice(3, 6)
PEN_POSITION = slice(6, 9)
PEN_QUAT = slice(9, 13)


def canonical_quat(quat_xyzw: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) flipped into the w ≥ 0 hemisphere (same rotations)."""
    q = np.asarray(quat_xyzw, dtype=float)
    return np.where(q[..., 3:4] < 0.0, -q, q)


def rows(hmd_W, fingertip_W, pen_position_D, pen_quat_D, *, scale: float = POSITION_SCALE) -> np.ndarray:
    """Unpadded rows (..., N, 13) from arrays (..., N, 3|4) in metres / (x, y, z, w)."""
    return np.concatenate(
        [
            np.asarray(hmd_W, dtype=float) * scale,
            np.asarray(fingertip_W, dtype=float) * scale,
            np.asarray(pen_position_D, dtype=float) * scale,
            canonical_quat(pen_quat_D),
        ],
        axis=-1,
    )


def pad(rows_: np.ndarray, counts: np.ndarray | int | None = None) -> np.ndarray:
    """Zero-pad rows (..., N, 13) to (..., 10, 13) float32, zeroing rows at index ≥ counts."""
    r = np.asarray(rows_, dtype=np.float32)
    n = r.shape[-2]
    if n > MAX_PRESSES:
        raise InputError(f"at most {MAX_PRESSES} presses fit the network's input, got {n}")
    out = np.zeros(r.shape[:-2] + (ROWS, FEATURES), dtype=np.float32)
    out[..., :n, :] = r
    if counts is not None:
        counts = np.asarray(counts)
        keep = np.arange(ROWS) < counts[..., None]
        out *= keep[..., None]
    return out


def press_arrays(presses: Sequence[Press]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(hmd_W, fingertip_W, pen_position_D, pen_quat_D) stacked from presses, in the order given."""
    hmd = np.array([p.hmd_position for p in presses], dtype=float).reshape(-1, 3)
    tip = np.array([p.fingertip_position for p in presses], dtype=float).reshape(-1, 3)
    pen = np.array([p.pen_position for p in presses], dtype=float).reshape(-1, 3)
    quat = np.array([p.pen_orientation.as_quat() for p in presses], dtype=float).reshape(-1, 4)
    return hmd, tip, pen, quat


def check_count(n: int) -> None:
    if n < MIN_PRESSES:
        raise InputError(f"too few presses for the network: {n} given, at least {MIN_PRESSES} needed")
    if n > MAX_PRESSES:
        raise InputError(f"too many presses for the network: {n} given, at most {MAX_PRESSES} fit its 10-row input")


def build_input(presses: Sequence[Press]) -> np.ndarray:
    """The paper's (10, 13) float32 input for 6–9 presses (order kept, zero rows after)."""
    check_count(len(presses))
    return pad(rows(*press_arrays(presses)))


def fingertips_separated(fingertip_W: np.ndarray, min_separation_m: float = MIN_FINGERTIP_SEPARATION_M) -> bool:
    """True when every pair of fingertip positions (N, 3) is more than ``min_separation_m`` apart."""
    f = np.asarray(fingertip_W, dtype=float)
    d = np.linalg.norm(f[:, None, :] - f[None, :, :], axis=-1)
    iu = np.triu_indices(len(f), k=1)
    return bool(np.all(d[iu] > min_separation_m))


def select_separated(
    rng: np.random.Generator,
    fingertip_W: np.ndarray,
    counts: np.ndarray,
    *,
    min_separation_m: float = MIN_FINGERTIP_SEPARATION_M,
    candidates: int = 48,
) -> np.ndarray:
    """Draw one index set per entry of ``counts`` from a stream of fingertip positions (M, 3).

    Each set holds ``counts[b]`` indices whose fingertips are pairwise more than
    ``min_separation_m`` apart (the §2.4 rule), in random order; returns (B, 9) int64 with −1 after
    the last index. Greedy over ``candidates`` random picks per set, all sets at once; a set that
    cannot be completed is redrawn.
    """
    f = np.asarray(fingertip_W, dtype=float)
    counts = np.asarray(counts, dtype=np.int64)
    b_total = len(counts)
    out = np.full((b_total, MAX_PRESSES), -1, dtype=np.int64)
    todo = np.arange(b_total)
    limit2 = min_separation_m**2
    for _ in range(50):
        if len(todo) == 0:
            return out
        cand = rng.integers(0, len(f), size=(len(todo), candidates))
        pos = f[cand]  # (B, K, 3)
        chosen = np.full((len(todo), MAX_PRESSES), -1, dtype=np.int64)
        chosen_pos = np.full((len(todo), MAX_PRESSES, 3), np.inf)
        filled = np.zeros(len(todo), dtype=np.int64)
        need = counts[todo]
        rows_ = np.arange(len(todo))
        for k in range(candidates):
            p = pos[:, k, :]
            d2 = np.sum((chosen_pos - p[:, None, :]) ** 2, axis=-1)  # (B, 9), inf for empty slots
            ok = np.all(d2 > limit2, axis=1) & (filled < need)
            slot = filled[ok]
            chosen[rows_[ok], slot] = cand[ok, k]
            chosen_pos[rows_[ok], slot] = p[ok]
            filled[ok] += 1
        done = filled == need
        out[todo[done]] = chosen[done]
        todo = todo[~done]
    raise InputError(
        f"cannot draw {int(counts.max())} fingertip positions more than {min_separation_m * 100:.1f} cm apart "
        "from this collection: it covers too small a region"
    )
