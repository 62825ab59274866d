"""Baselines measured in the same ``bench daemon`` run, so its figures survive a drifting machine.

This VM's speed drifts by tens of percent over tens of minutes: an absolute CPU share or latency
quoted from one hour cannot be compared with another hour's. Beside each absolute figure the bench
therefore measures, on the same machine minutes later, what the work costs at the least:

- **CPU**: ``python -m hapticalign.bench.bare_reader LINK SECONDS``, a bare reader of the same
  pty at the same rate: pyserial reads, the protocol's own StreamDecoder decodes, nothing else. Its
  CPU share is the floor any Python reader of that stream pays.
- **Latency**: the estimator run back to back, in this process, on the presses the daemon itself
  captured (the recorded ``/capture`` messages), for each session prefix it estimated (6, 7, 8
  presses). Its p50/p99 is the floor of press -> pose, with no waiting for samples, threads or I/O.

The ratios (daemon / baseline) are what targets and before/after claims are stated in.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from hapticalign.core import press_from_json
from hapticalign.recording.reader import read_recording
from hapticalign.models.estimators import get_estimator


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (/proc/<pid>/stat)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def children(pid: int) -> list[int]:
    """The live child processes of ``pid`` (/proc/<pid>/task/*/children)."""
    out: list[int] = []
    try:
        for tid in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{tid}/children") as f:
                out += [int(c) for c in f.read().split()]
    except OSError:
        pass
    return out


def tree_cpu_s(pid: int) -> tuple[float, float]:
    """(CPU seconds of ``pid`` and its live children, of the children alone): a daemon's reader
    process counts as the daemon's."""
    kids = 0.0
    for c in children(pid):
        try:
            kids += cpu_s(c)
        except OSError:
            pass   # ended between the listing and the read
    return cpu_s(pid) + kids, kids


def bare_reader_cpu(link: str, seconds: float, env=None) -> dict:
    """CPU (% of one core) of a bare reader process on ``link`` over ``seconds``, and its frames/s."""
    proc = subprocess.Popen([sys.executable, "-m", "hapticalign.bench.bare_reader", link, str(seconds + 2.0)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        if proc.stdout.readline().strip() != "ready":
            raise RuntimeError("bare reader did not start: " + proc.stderr.read()[-2000:])
        time.sleep(1.0)    # past its start-up and the first buffered burst
        c0, t0 = cpu_s(proc.pid), time.monotonic()
        time.sleep(seconds)
        c1, t1 = cpu_s(proc.pid), time.monotonic()
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    stats = json.loads(out.strip().splitlines()[-1])
    return {"cpu_percent_of_one_core": round(100.0 * (c1 - c0) / (t1 - t0), 2), "seconds": round(t1 - t0, 1),
            "frames_per_s": round(stats["frames"] / max(stats["seconds"], 1e-9), 1), "crc_failures": stats["crc_failures"]}


def recorded_press_sets(files, n_min: int = 6) -> list[list]:
    """Per recorded session, the accepted presses as the estimator got them, each prefix of >= n_min."""
    sets = []
    for path in files:
        try:
            rec = read_recording(path)
        except Exception:   # a file the daemon's stop cut: the others suffice
            continue
        caps = sorted((m.message for m in rec.messages("/capture")), key=lambda c: c["index"])
        presses = [press_from_json(c["press"], i) for i, c in enumerate(caps) if c.get("accepted") and c.get("press")]
        sets += [presses[:n] for n in range(n_min, len(presses) + 1)]
    return sets


def estimator_back_to_back(method: str, press_sets: list[list], repeats: int = 3) -> dict:
    """Wall time (ms) of ``method`` on each press set, back to back in this process."""
    est = get_estimator(method)
    times = []
    for _ in range(repeats):
        for presses in press_sets:
            t0 = time.perf_counter()
            est.estimate(presses)
            times.append((time.perf_counter() - t0) * 1e3)
    if not times:
        return {"n": 0, "p50": None, "p99": None}
    return {"n": len(times), "p50": round(float(np.percentile(times, 50)), 2), "p99": round(float(np.percentile(times, 99)), 2)}


def ratio(value, baseline):
    return None if value is None or not baseline else round(float(value) / float(baseline), 2)
