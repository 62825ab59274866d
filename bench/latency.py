"""``hapticalign bench latency``: how fast the shipped network answers, in onnxruntime only.

Figures (all measured here, none assumed): one session through ``NetworkEstimator.estimate``
(validation, input build, pre-fit for ``refine``, onnxruntime, decoding) and the bare
onnxruntime call on one (1, 10, 13) input, both in one session with one intra-op thread, p50 /
p90 / p99 in ms; then batched throughput in sessions/s for the bare call and end to end
(``estimate_batch``), by default with one intra-op thread per CPU (batch work, e.g. scoring a data
set, gets the whole machine; the daemon's single-session path stays on one thread). Sessions come
from the physical-setup simulator.
"""
from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from hapticalign.models.network import inputs
from hapticalign.models.network.runtime import DEFAULT_MODEL, NetworkEstimator
from hapticalign.sim_devices.physical import simulate_press_session


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", default=None, help=f"model .onnx [{DEFAULT_MODEL.name}, the shipped default]")
    p.add_argument("--repeats", type=int, default=2000, help="single-session calls timed [2000]")
    p.add_argument("--batch", type=int, default=4096, help="sessions per batched call [4096]")
    p.add_argument("--threads", type=int, default=os.cpu_count() or 1,
                   help="intra-op threads for the batched runs [one per CPU]")
    p.add_argument("--batch-repeats", type=int, default=20, help="batched calls timed; the median counts [20]")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")


def _percentiles(t: list[float]) -> dict:
    a = np.asarray(t) * 1000
    return {"p50_ms": float(np.percentile(a, 50)), "p90_ms": float(np.percentile(a, 90)), "p99_ms": float(np.percentile(a, 99))}


def _sessions(rng, n):
    out = []
    for _ in range(n):
        sim = simulate_press_session(rng, placement="desk")
        out.append(sim.presses[: inputs.MAX_PRESSES])
    return out


def run_benchmark(model=None, repeats=2000, batch=4096, threads=1, seed=0, batch_repeats=20) -> dict:
    rng = np.random.default_rng(seed)
    one = NetworkEstimator(model=model, threads=1)
    sessions = _sessions(rng, 64)
    for s in sessions[:20]:
        one.estimate(s)  # warm-up
    t_est, t_ort = [], []
    x1 = one.encode(*[a[None] for a in inputs.press_arrays(sessions[0])], np.array([len(sessions[0])])).x
    for i in range(repeats):
        s = sessions[i % len(sessions)]
        t0 = time.perf_counter()
        one.estimate(s)
        t_est.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        one.run(x1)
        t_ort.append(time.perf_counter() - t0)
    many = NetworkEstimator(model=model, threads=threads)
    arrs = [inputs.press_arrays(s) for s in sessions]
    counts = np.array([len(a[0]) for a in arrs])
    stack = [np.zeros((len(arrs), inputs.MAX_PRESSES, k)) for k in (3, 3, 3, 4)]
    for i, a in enumerate(arrs):
        for j in range(4):
            stack[j][i, : counts[i]] = a[j]
            if j == 3:
                stack[j][i, counts[i]:] = (0, 0, 0, 1)
    reps = int(np.ceil(batch / len(arrs)))
    big = [np.concatenate([s] * reps)[:batch] for s in stack]
    bc = np.concatenate([counts] * reps)[:batch]
    xb = many.encode(*big, bc).x
    many.run(xb)
    t_batch, t_e2e = [], []
    for _ in range(batch_repeats):
        t0 = time.perf_counter()
        many.run(xb)
        t_batch.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        many.estimate_batch(*big, bc)
        t_e2e.append(time.perf_counter() - t0)
    return {
        "model": str(one.model_path), "recipe": one.recipe, "cpu_count": os.cpu_count(),
        "single_session_estimate": _percentiles(t_est), "single_onnxruntime_run": _percentiles(t_ort),
        "batch": batch, "threads": threads, "batch_repeats": batch_repeats,
        "batched_onnxruntime_sessions_per_s": float(batch / np.median(t_batch)),
        "batched_end_to_end_sessions_per_s": float(batch / np.median(t_e2e)),
    }


def format_result(r: dict) -> str:
    s, o = r["single_session_estimate"], r["single_onnxruntime_run"]
    return "\n".join([
        f"network latency: {r['model']} (recipe {r['recipe']}), {r['cpu_count']} CPUs",
        f"  one session, 1 thread, estimate():     p50 {s['p50_ms']:.3f} ms  p90 {s['p90_ms']:.3f} ms  p99 {s['p99_ms']:.3f} ms",
        f"  one session, 1 thread, onnxruntime:    p50 {o['p50_ms']:.3f} ms  p90 {o['p90_ms']:.3f} ms  p99 {o['p99_ms']:.3f} ms",
        f"  batched ({r['batch']}, {r['threads']} thread(s)), onnxruntime: {r['batched_onnxruntime_sessions_per_s']:,.0f} sessions/s",
        f"  batched ({r['batch']}, {r['threads']} thread(s)), end to end:  {r['batched_end_to_end_sessions_per_s']:,.0f} sessions/s",
    ])


def run(args) -> int:
    r = run_benchmark(args.model, args.repeats, args.batch, args.threads, args.seed, args.batch_repeats)
    print(json.dumps(r) if args.json else format_result(r))
    return 0
