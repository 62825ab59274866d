"""Collection sessions → training samples (paper §2.3–2.4); ``hapticalign dataset build``.

One source interface: anything that yields ``(group, collection)`` pairs, where a collection has
the streams of one session sampled periodically while the user moves the stylus — ``time_ns``
(M,), ``hmd_W`` (M, 3), ``fingertip_W`` (M, 3) in {W} (m), ``pen_position_D`` (M, 3) m and
``pen_quat_D`` (M, 4) (x, y, z, w) in {D}, ``tracked`` (M,) bool — and the base pose ``truth``
(T_W_D, a core.Pose) with ``truth_qr`` (T_W_D as the QR code measured it, the paper's label).
The simulator gives them (``hapticalign.sim_devices.training_data``: the models part never
imports the simulator); a recorded session with the same streams trains the same way.

From each collection, ``samples_per_group`` samples of N ∈ {6..9} rows (uniform) are drawn with
fingertips pairwise more than 3.2 cm apart (``inputs.select_separated``). Stored as one ``.npz``:
raw rows (S, 9, ...) in metres, ``counts``, labels and truth, ``group``, ``test`` (the split) and
``meta`` (JSON: source, profile, seed, sizes). Encoding per recipe happens at training time.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator, Protocol

import numpy as np

from hapticalign.errors import ConfigError, InputError
from hapticalign.models.network import inputs


class CollectionSource(Protocol):
    """Yields ``(group, collection)``: one collection session per base configuration."""

    def collections(self) -> Iterator[tuple[int, object]]: ...


@dataclass
class PressStream:
    """A press session seen as a collection (the same fields), e.g. a recorded calibration session."""

    time_ns: np.ndarray
    hmd_W: np.ndarray
    fingertip_W: np.ndarray
    pen_position_D: np.ndarray
    pen_quat_D: np.ndarray
    tracked: np.ndarray
    truth: object
    truth_qr: object

    @classmethod
    def from_presses(cls, presses, truth, truth_qr=None) -> "PressStream":
        return cls(
            time_ns=np.array([p.device_time_ns for p in presses], dtype=np.int64),
            hmd_W=np.array([p.hmd_position for p in presses]),
            fingertip_W=np.array([p.fingertip_position for p in presses]),
            pen_position_D=np.array([p.pen_position for p in presses]),
            pen_quat_D=np.array([p.pen_orientation.as_quat() for p in presses]),
            tracked=np.ones(len(presses), dtype=bool),
            truth=truth, truth_qr=truth if truth_qr is None else truth_qr,
        )


def samples_from_collection(rng: np.random.Generator, col, n_samples: int, *, label: str = "qr") -> dict:
    """Draw ``n_samples`` samples from one collection (see the module docstring for the layout)."""
    tracked = np.asarray(col.tracked, dtype=bool)
    keep = np.flatnonzero(tracked)
    if len(keep) < inputs.MAX_PRESSES:
        raise InputError(f"collection has {len(keep)} tracked samples; at least {inputs.MAX_PRESSES} needed")
    tip = np.asarray(col.fingertip_W, dtype=float)[keep]
    counts = rng.integers(inputs.MIN_PRESSES, inputs.MAX_PRESSES + 1, size=n_samples)
    idx = inputs.select_separated(rng, tip, counts)
    safe = np.where(idx < 0, 0, idx)
    valid = (idx >= 0)[..., None]
    lab = col.truth_qr if label == "qr" else col.truth

    def take(a):
        return (np.asarray(a, dtype=float)[keep][safe] * valid).astype(np.float32)

    quat = np.asarray(col.pen_quat_D, dtype=float)[keep][safe]
    quat = np.where(valid, quat, 0.0).astype(np.float32)
    extra = {}
    if getattr(col, "fingertip_quat_W", None) is not None:  # only the deterministic chain needs it
        extra["fingertip_quat_W"] = np.where(valid, np.asarray(col.fingertip_quat_W, dtype=float)[keep][safe], 0.0).astype(np.float32)
    return {
        **extra,
        "hmd_W": take(col.hmd_W),
        "fingertip_W": take(col.fingertip_W),
        "pen_position_D": take(col.pen_position_D),
        "pen_quat_D": quat,
        "counts": counts.astype(np.int8),
        "truth_position_W": np.tile(col.truth.translation, (n_samples, 1)),
        "truth_quat_W": np.tile(col.truth.quat_xyzw, (n_samples, 1)),
        "label_position_W": np.tile(lab.translation, (n_samples, 1)),
        "label_quat_W": np.tile(lab.quat_xyzw, (n_samples, 1)),
    }


def add_gross_errors(rng: np.random.Generator, ds: dict, fraction: float, size_m=(0.01, 0.03), most: int = 3) -> int:
    """Displace 1…``most`` fingertip rows of a ``fraction`` of the samples by ``size_m`` (random
    direction), like the paper's §3.5 noise; in place on ``ds``; returns how many samples got one."""
    n = len(ds["counts"])
    hit = np.flatnonzero(rng.random(n) < fraction)
    for b in hit:
        k = int(rng.integers(1, most + 1))
        rows = rng.choice(int(ds["counts"][b]), size=k, replace=False)
        d = rng.normal(size=(k, 3))
        d *= (rng.uniform(*size_m, size=k) / np.linalg.norm(d, axis=1))[:, None]
        ds["fingertip_W"][b, rows] += d.astype(ds["fingertip_W"].dtype)
    return len(hit)


def build(
    source: CollectionSource,
    samples_per_group: int,
    *,
    seed: int = 0,
    gross_fraction: float = 0.0,
    split: str = "random",
    test_fraction: float = 0.2,
    label: str = "qr",
    meta: dict | None = None,
    progress: bool = False,
) -> dict:
    """Build a dataset dict from a source. ``split``: ``random`` (the paper's 4:1 over samples,
    which mixes every configuration into both sides) or ``group`` (whole configurations held out)."""
    if split not in ("random", "group"):
        raise ConfigError(f"split must be 'random' or 'group', got {split!r}")
    if label not in ("qr", "true"):
        raise ConfigError(f"label must be 'qr' or 'true', got {label!r}")
    rng = np.random.default_rng([seed, 7])
    parts: list[dict] = []
    groups: list[np.ndarray] = []
    it: Iterable = source.collections()
    if progress:
        from tqdm import tqdm

        it = tqdm(it, total=getattr(source, "groups", None), desc="collections")
    for g, col in it:
        s = samples_from_collection(rng, col, samples_per_group, label=label)
        parts.append(s)
        groups.append(np.full(samples_per_group, g, dtype=np.int32))
    if not parts:
        raise InputError("the source gave no collection sessions")
    ds = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    ds["group"] = np.concatenate(groups)
    gross = add_gross_errors(rng, ds, gross_fraction) if gross_fraction > 0 else 0
    n = len(ds["group"])
    if split == "random":
        test = np.zeros(n, dtype=bool)
        test[rng.permutation(n)[: int(round(test_fraction * n))]] = True
    else:
        ug = np.unique(ds["group"])
        held = rng.permutation(ug)[: max(1, int(round(test_fraction * len(ug))))]
        test = np.isin(ds["group"], held)
    ds["test"] = test
    ds["meta"] = {
        "fingerprint": fingerprint(ds),
        **(meta or {}), "seed": seed, "split": split, "test_fraction": test_fraction, "label": label,
        "samples": n, "groups": int(len(np.unique(ds["group"]))), "samples_per_group": samples_per_group,
        "gross_fraction": gross_fraction, "samples_with_added_gross_errors": gross,
    }
    return ds


def fingerprint(ds: dict) -> str:
    """sha256 of the arrays a training run reads (REQUIRED, in order): lets a consumer that rebuilds
    the dataset from its meta check that it got the very samples the model was trained on."""
    h = hashlib.sha256()
    for k in REQUIRED:
        h.update(np.ascontiguousarray(ds[k]).tobytes())
    return h.hexdigest()


def save_dataset(ds: dict, path: str | Path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    arrays = {k: v for k, v in ds.items() if k != "meta"}
    tmp = p.with_name(p.name + ".tmp.npz")
    np.savez(tmp, meta=np.array(json.dumps(ds["meta"])), **arrays)
    tmp.replace(p)
    return p


REQUIRED = ("hmd_W", "fingertip_W", "pen_position_D", "pen_quat_D", "counts", "truth_position_W", "truth_quat_W",
            "label_position_W", "label_quat_W", "group", "test")
OPTIONAL = ("fingertip_quat_W",)


def load_dataset(path: str | Path) -> dict:
    p = Path(path)
    if not p.exists():
        raise InputError(f"no dataset at {p}; build one with `hapticalign dataset build`")
    with np.load(p, allow_pickle=False) as z:
        missing = [k for k in REQUIRED if k not in z.files]
        if missing:
            raise InputError(f"{p}: not a hapticalign dataset (missing {', '.join(missing)})")
        ds = {k: z[k] for k in REQUIRED + OPTIONAL if k in z.files}
        ds["meta"] = json.loads(str(z["meta"])) if "meta" in z.files else {}
    ds["counts"] = ds["counts"].astype(np.int64)
    return ds
