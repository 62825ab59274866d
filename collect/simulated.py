"""Simulated collections written as collect-mode recordings, through the same recorder and topics
as ``collect.live`` (for tests, and for training from "recordings" without hardware)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hapticalign.daemon.wire.config import DaemonConfig
from hapticalign.recording.metadata import session_metadata
from hapticalign.recording.topics import TOPICS
from hapticalign.recording.writer import SessionRecorder
from hapticalign.sim_devices.training_data import SimulatorSource

MODE = "collect"


def write_collection(path: str | Path, col, *, metadata: dict | None = None, t0_ns: int = 1_000_000_000) -> Path:
    """Write a ``physical.Collection`` as a collect-mode recording, through the same recorder and topics.

    Every stream is stamped at the collection's sample times (+ ``t0_ns``) on one clock, as if
    each device's clock were the host's; the QR-measured T_W_D goes on ``/xr/ground_truth``
    (the label), the true one on ``/sim/truth``.
    """
    cfg = DaemonConfig()
    meta = session_metadata(cfg, mode=MODE, simulated=True, **(metadata or {}))
    times = np.asarray(col.time_ns, dtype=np.int64) + int(t0_ns)
    with SessionRecorder(Path(path), meta, flush_interval_s=1.0) as rec:
        for name, pose in (("/xr/ground_truth", col.truth_qr), ("/sim/truth", col.truth)):
            q = pose.quat_xyzw
            rec.write(name, {"source_time_ns": int(times[0]), "host_time_ns": int(times[0]),
                             "position": pose.translation.tolist(), "orientation": q.tolist(), "tracked": True},
                      int(times[0]), schema=TOPICS[name])
        for i, t in enumerate(times):
            t = int(t)
            rec.write("/stylus/state", {"device_time_ns": t, "host_time_ns": t, "position": col.pen_position_D[i].tolist(),
                                        "orientation": col.pen_quat_D[i].tolist(), "buttons": 0, "flags": 0, "sequence": i},
                      t, schema=TOPICS["/stylus/state"])
            rec.write("/xr/hmd", {"source_time_ns": t, "host_time_ns": t, "position": col.hmd_W[i].tolist(),
                                  "orientation": col.hmd_quat_W[i].tolist(), "tracked": True, "seq": i},
                      t, schema=TOPICS["/xr/hmd"])
            if col.tracked[i]:
                tip = {"source_time_ns": t, "host_time_ns": t, "position": col.fingertip_W[i].tolist(),
                       "orientation": col.fingertip_quat_W[i].tolist(), "tracked": True, "confidence": 1.0, "seq": i}
            else:
                tip = {"source_time_ns": t, "host_time_ns": t, "position": [0.0, 0.0, 0.0], "tracked": False,
                       "confidence": 0.0, "seq": i}
            rec.write("/xr/fingertip", tip, t, schema=TOPICS["/xr/fingertip"])
    return Path(path)


def simulate_recordings(out_dir: str | Path, n: int, *, seed: int = 0, duration_s: float = 60.0, profile: str = "desk") -> list[Path]:
    """N simulated collections (the dataset builder's simulator source, same seed) as recordings in ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for g, col in SimulatorSource(profile=profile, groups=n, seed=seed, duration_s=duration_s).collections():
        paths.append(write_collection(out / f"collect-sim-{seed}-{g:03d}.mcap", col,
                                      metadata={"group": g, "profile": profile, "seed": seed}))
    return paths
