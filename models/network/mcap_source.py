"""Collection sessions from collect-mode recordings (MCAP): a ``dataset.CollectionSource``.

Each recording (``hapticalign collect``, or ``collect.simulated.write_collection`` for simulated ones) is one
group. Its streams are put on one clock — the host monotonic clock the recording was logged on:
stylus device time and XR source time are mapped with the smallest host-minus-source offset seen
on each stream (the daemon's min-delay rule) — and sampled at each fingertip sample: the stylus
state and HMD sample nearest in time to it (``hand_lag_ms`` shifts the pairing, default 0: the
paper's periodic sampling pairs what each device reports at the same instant). Rows with no stylus
or HMD sample within ``max_gap_ms`` are dropped. The label is the ground truth the XR app
published (``/xr/ground_truth``, the QR-measured T_W_D; the median position and mean rotation when
it was sent several times); ``truth`` is ``/sim/truth`` when the recording has it, else the label.

Units and frames as in ``dataset``: {W} metres for HMD and fingertip, {D} metres and quaternions
(x, y, z, w) for the stylus; untracked fingertip rows are NaN with ``tracked`` False.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import CollectionSamples, Pose
from hapticalign.errors import InputError, RecordingError
from hapticalign.recording.reader import read_recording


@dataclass
class RecordedCollection(CollectionSamples):
    """One collection session read from a recording (``time_ns`` on the host clock) and its file."""

    path: str = ""


def _mean_pose(msgs: list[dict]) -> Pose:
    pos = np.median(np.array([m["position"] for m in msgs], dtype=float), axis=0)
    rot = Rotation.from_quat(np.array([m["orientation"] for m in msgs], dtype=float)).mean()
    return Pose(rot, pos)


def _nearest(times: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of the nearest entry of sorted ``times`` for each of ``t`` and its distance (ns)."""
    j = np.clip(np.searchsorted(times, t), 1, len(times) - 1) if len(times) > 1 else np.zeros(len(t), dtype=int)
    if len(times) > 1:
        left = t - times[j - 1] <= times[j] - t
        j = np.where(left, j - 1, j)
    return j, np.abs(times[j] - t)


def read_collection(path: str | Path, *, hand_lag_ms: float = 0.0, max_gap_ms: float = 50.0) -> RecordedCollection:
    """Read one collect-mode recording (RecordingError naming what is missing when it is not one)."""
    rec = read_recording(path, allow_truncated=True, require_session=True)
    mode = rec.session.get("mode")
    if mode != "collect":
        raise RecordingError(f"{rec.path}: not a collect-mode recording (mode {mode!r}); record one with `hapticalign collect`")
    stylus = [m.message for m in rec.messages("/stylus/state")]
    hmd = [m.message for m in rec.messages("/xr/hmd")]
    tip = [m.message for m in rec.messages("/xr/fingertip")]
    label = [m.message for m in rec.messages("/xr/ground_truth")]
    truth = [m.message for m in rec.messages("/sim/truth")]
    for what, msgs in (("/stylus/state", stylus), ("/xr/hmd", hmd), ("/xr/fingertip", tip),
                       ("/xr/ground_truth (the QR-measured base pose)", label)):
        if not msgs:
            raise RecordingError(f"{rec.path}: no {what} messages; a training collection needs it")

    def host_times(msgs, src_key):
        src = np.array([int(m[src_key]) for m in msgs], dtype=np.int64)
        arrival = np.array([int(m["host_time_ns"]) for m in msgs], dtype=np.int64)
        return src + int((arrival - src).min())

    ts = host_times(stylus, "device_time_ns")
    th = host_times(hmd, "source_time_ns")
    tf = host_times(tip, "source_time_ns")
    order_s, order_h, order_f = np.argsort(ts, kind="stable"), np.argsort(th, kind="stable"), np.argsort(tf, kind="stable")
    ts, th, tf = ts[order_s], th[order_h], tf[order_f]
    stylus = [stylus[i] for i in order_s]
    hmd = [hmd[i] for i in order_h]
    tip = [tip[i] for i in order_f]

    at = tf - int(hand_lag_ms * 1e6)
    js, ds = _nearest(ts, at)
    jh, dh = _nearest(th, at)
    keep = (ds <= max_gap_ms * 1e6) & (dh <= max_gap_ms * 1e6)
    if not keep.any():
        raise InputError(f"{rec.path}: no fingertip sample has a stylus and HMD sample within {max_gap_ms} ms")
    rows = np.flatnonzero(keep)
    tracked = np.array([bool(tip[i].get("tracked", True)) for i in rows])
    f_pos = np.array([tip[i]["position"] for i in rows], dtype=float)
    f_quat = np.array([tip[i].get("orientation") or [np.nan] * 4 for i in rows], dtype=float)
    f_pos[~tracked] = np.nan
    f_quat[~tracked] = np.nan
    qr = _mean_pose(label)
    return RecordedCollection(
        time_ns=tf[rows],
        hmd_W=np.array([hmd[j]["position"] for j in jh[rows]], dtype=float),
        hmd_quat_W=np.array([hmd[j]["orientation"] for j in jh[rows]], dtype=float),
        fingertip_W=f_pos, fingertip_quat_W=f_quat,
        pen_position_D=np.array([stylus[j]["position"] for j in js[rows]], dtype=float),
        pen_quat_D=np.array([stylus[j]["orientation"] for j in js[rows]], dtype=float),
        tracked=tracked, truth=_mean_pose(truth) if truth else qr, truth_qr=qr, path=rec.path)


@dataclass
class McapSource:
    """``dataset.CollectionSource`` over collect-mode recordings: one group per file, in name order."""

    paths: Sequence[str | Path]
    hand_lag_ms: float = 0.0

    @classmethod
    def from_path(cls, path: str | Path, **kwargs) -> "McapSource":
        """A directory (every ``*.mcap`` in it) or one file."""
        p = Path(path)
        files = sorted(p.glob("*.mcap")) if p.is_dir() else [p]
        if not files or not all(f.exists() for f in files):
            raise InputError(f"{p}: no .mcap recordings there; record with `hapticalign collect`")
        return cls(files, **kwargs)

    @property
    def groups(self) -> int:
        return len(self.paths)

    def collections(self) -> Iterator[tuple[int, RecordedCollection]]:
        for g, p in enumerate(self.paths):
            yield g, read_collection(p, hand_lag_ms=self.hand_lag_ms)


# --- the hook in `hapticalign dataset build` (models/network/dataset_cli.py calls these three) ----


def add_arguments(p) -> None:
    p.add_argument("--recordings", metavar="PATH", default=None,
                   help="build from collect-mode MCAP recordings (a directory or one file) instead of the simulator")
    p.add_argument("--hand-lag-ms", type=float, default=0.0,
                   help="with --recordings: pair each fingertip sample with the stylus/HMD this much earlier (ms) [0]")


def source_from_args(args) -> "McapSource | None":
    path = getattr(args, "recordings", None)
    return None if path is None else McapSource.from_path(path, hand_lag_ms=getattr(args, "hand_lag_ms", 0.0))


def provenance(args) -> dict:
    path = getattr(args, "recordings", None)
    if path is None:
        return {}
    src = McapSource.from_path(path)
    return {"source": "recordings", "recordings": [Path(p).name for p in src.paths],
            "hand_lag_ms": getattr(args, "hand_lag_ms", 0.0), "profile": None, "duration_s": None,
            "noise_profile": None, "geometry": None}
