"""``hapticalign bench recorder``: what recording a session costs, measured on this machine.

Writes ``--seconds`` (default 60) of a daemon-shaped session to a temporary MCAP file as fast as
it goes, with log times on the real-time grid: stylus states at 1 kHz (poses from a Scenario's
script, joints included), HMD at 60 Hz and fingertip at 30 Hz samples, the stylus pose at 50 Hz
as foxglove.PoseInFrame + /tf, and a status message each second; the open chunk is closed every
``flush_interval_s / 2`` of log time, as the recorder's timer does. Reports MCAP bytes per minute,
the cost of one ``write`` (median, p99), of one timer flush (median, max; with and without fsync),
and the recorder's CPU as a share of one core at real-time rates. Then reads the file back with
the mcap reader and checks every message is there.
"""
from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np

from hapticalign.recording.writer import SessionRecorder
from hapticalign.recording.reader import read_recording
from hapticalign.sim_devices.physical.noise import NoiseProfile
from hapticalign.sim_devices.physical.scenario import Scenario


def add_arguments(parser) -> None:
    parser.add_argument("--seconds", type=float, default=60.0, help="session length in log time (s)")
    parser.add_argument("--flush-interval", type=float, default=1.0, help="recorder flush_interval_s")
    parser.add_argument("--unchunked", action="store_true", help="measure the un-chunked fallback instead")
    parser.add_argument("--no-fsync", action="store_true", help="flush without fsync")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _session_messages(seconds: float):
    """(log_time_ns, kind, message) on the real-time grid, in time order."""
    sc = Scenario(1, noise=NoiseProfile.default())
    rng = np.random.default_rng(1)
    # One script's poses, reused round-robin: the bench measures the recorder, not the simulator.
    grid = np.linspace(0.0, sc.duration_s, 2000)
    poses = [sc.stylus_pose(t) for t in grid]
    joints = [sc.joints(t) for t in grid]
    hmd = [sc.measure_hmd(t, rng) for t in grid[::10]]
    tips = [sc.measure_fingertip(t, rng)[0] or sc.fingertip_pose_true(t) for t in grid[::10]]
    t0 = 1_000_000_000
    n = int(seconds * 1000)
    for k in range(n):
        t = t0 + k * 1_000_000
        p = poses[k % len(poses)]
        yield t, "state", {
            "device_time_ns": k * 1_000_000, "host_time_ns": t, "position": p.translation.tolist(),
            "orientation": p.quat_xyzw.tolist(), "buttons": 0, "flags": 1, "sequence": k,
            "joints_rad": np.asarray(joints[k % len(joints)]).tolist(),
        }
        if k % 20 == 0:
            yield t, "pose", p
        if k % 17 == 0:  # ~60 Hz
            h = hmd[(k // 17) % len(hmd)]
            yield t, "hmd", {"source_time_ns": t + 7, "host_time_ns": t, "position": h.translation.tolist(),
                             "orientation": h.quat_xyzw.tolist(), "tracked": True, "seq": k // 17}
        if k % 33 == 0:  # ~30 Hz
            f = tips[(k // 33) % len(tips)]
            yield t, "fingertip", {"source_time_ns": t + 7, "host_time_ns": t, "position": f.translation.tolist(),
                                   "tracked": True, "confidence": 1.0, "seq": k // 33}
        if k % 1000 == 0:
            yield t, "status", {"t_ns": t, "state": "collecting", "presses": {"accepted": k // 3000}}


TOPICS = {"state": ("/stylus/state", "hapticalign.StylusState"), "hmd": ("/xr/hmd", "hapticalign.XrSample"),
          "fingertip": ("/xr/fingertip", "hapticalign.XrSample"), "status": ("/status", "hapticalign.Status")}


def measure(seconds: float, flush_interval_s: float, *, chunked: bool, fsync: bool) -> dict:
    msgs = list(_session_messages(seconds))
    with tempfile.TemporaryDirectory(prefix="hapticalign-bench-rec-") as tmp:
        path = Path(tmp) / "bench.mcap"
        # The bench drives flushes on log time itself; the recorder's own timer is parked.
        rec = SessionRecorder(path, {"bench": "recorder"}, flush_interval_s=1e6, chunked=chunked, fsync=fsync)
        flush_every_ns = int(flush_interval_s / 2 * 1e9)
        next_flush = msgs[0][0] + flush_every_ns
        write_s, flush_s = [], []
        cpu0 = time.process_time()
        for t, kind, m in msgs:
            if t >= next_flush:
                a = time.perf_counter()
                rec.flush()
                flush_s.append(time.perf_counter() - a)
                next_flush += flush_every_ns
            a = time.perf_counter()
            if kind == "pose":
                rec.write_pose("/pose/stylus", m, parent_frame="device", child_frame="stylus", time_ns=t)
            else:
                topic, schema = TOPICS[kind]
                rec.write(topic, m, t, schema=schema)
            write_s.append(time.perf_counter() - a)
        rec.close()
        cpu = time.process_time() - cpu0
        size = path.stat().st_size
        back = read_recording(path)
    expected = sum(2 if k == "pose" else 1 for _, k, _ in msgs)
    w, f = np.array(write_s) * 1e6, np.array(flush_s) * 1e3
    return {
        "seconds": seconds,
        "chunked": chunked,
        "fsync": fsync,
        "messages": expected,
        "read_back": back.message_count,
        "complete": back.complete,
        "mcap_bytes_per_minute": int(size / seconds * 60),
        "write_us_median": round(float(np.median(w)), 1),
        "write_us_p99": round(float(np.percentile(w, 99)), 1),
        "flush_ms_median": round(float(np.median(f)), 2) if len(f) else None,
        "flush_ms_max": round(float(f.max()), 2) if len(f) else None,
        "cpu_share_of_one_core_at_real_time": round(cpu / seconds, 4),
    }


def run(args) -> int:
    r = measure(args.seconds, args.flush_interval, chunked=not args.unchunked, fsync=not args.no_fsync)
    if args.json:
        print(json.dumps(r))
    else:
        mode = "chunked zstd" if r["chunked"] else "un-chunked"
        print(f"recorder bench: {r['seconds']:g} s session, {r['messages']} messages, {mode}, "
              f"fsync {'on' if r['fsync'] else 'off'}")
        print(f"  MCAP size            {r['mcap_bytes_per_minute'] / 1e6:.2f} MB per minute")
        print(f"  write()              median {r['write_us_median']} us, p99 {r['write_us_p99']} us")
        print(f"  timer flush          median {r['flush_ms_median']} ms, max {r['flush_ms_max']} ms")
        print(f"  recorder CPU         {r['cpu_share_of_one_core_at_real_time'] * 100:.1f} % of one core at real-time rates")
        print(f"  read back            {r['read_back']} of {r['messages']} messages, complete={r['complete']}")
    return 0 if r["read_back"] == r["messages"] and r["complete"] else 1
