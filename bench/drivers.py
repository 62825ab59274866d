"""``hapticalign bench drivers``: the driver layer's targets, measured (issue 3).

1. 1 kHz over a real pty for ``--seconds`` (default 60): the simulated Touch runs in its own
   process (``hapticalign sim touch --pty --clock monotonic --write-log``), so this
   process's CPU time is the decode cost: lost frames (sequence gaps on a clean link, with the
   emitter's own skips shown apart), decode CPU as % of one core, and frame written → state
   available p50/p99/max (the emitter logs the monotonic time each write began; the clock is
   shared). Tick-due → state is shown too: it adds the emitter's own lateness.
2. ``--random-mb`` (default 10) of random bytes through the stream decoder: exceptions and
   frames accepted (false frames).
3. Random bytes interleaved with intact frames (the test vectors and random frames) in random
   chunk sizes: intact frames decoded out of those sent.
4. Unplug then replug (``--replugs`` times, in-process): time from the port coming back to the
   first decoded state.
5. Decoding alone (no I/O, no thread) in µs per frame, to tell decode cost from wake-up cost.
6. The OpenHaptics bridge's links (``--link-seconds`` each, default 20; 0 skips): the bridge built
   against the HD stub, over its Unix socket, TCP on loopback and the keyed TCP link, in the same
   run: frames lost, write -> state p50/p99/max (``bench.bridge_links``).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

from hapticalign.core import Pose, StylusState
from hapticalign.drivers import protocol as p
from hapticalign.drivers.reader import DeviceReader
from hapticalign.drivers import vectors
from hapticalign.bench.bridge_links import LINKS, bench_bridge_links
from hapticalign.bench.write_log import StateLog, pct, write_to_state_ms
from hapticalign.sim_devices.physical import Scenario
from hapticalign.sim_devices.touch import FrameSource, SimTouch



def add_arguments(parser) -> None:
    parser.add_argument("--seconds", type=float, default=60.0, help="length of the 1 kHz pty run (s)")
    parser.add_argument("--rate", type=float, default=1000.0, help="frame rate of the pty run (Hz)")
    parser.add_argument("--random-mb", type=float, default=10.0, help="MB of random bytes for the false-frame test")
    parser.add_argument("--interleaved", type=int, default=20000, help="intact frames in the interleaved test")
    parser.add_argument("--replugs", type=int, default=5, help="unplug/replug cycles")
    parser.add_argument("--baseline-seconds", type=float, default=15.0,
                        help="first read the same pty with a bare select/read loop this long (0: skip), to show "
                             "the machine's own scheduling latency beside the reader's")
    parser.add_argument("--read-period-ms", type=float, nargs="+", default=[0.0], metavar="P",
                        help="the reader's read_period_ms for the pty run (0: a wake-up per frame); several values "
                             "run one after another, for an A/B on the same machine")
    parser.add_argument("--link-seconds", type=float, default=20.0,
                        help="length of each bridge link run: Unix socket, TCP, keyed TCP (s; 0: skip)")
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--json", action="store_true", help="print one JSON object with every figure")


def _bare_loop(path: str, seconds: float) -> list:
    """The floor: select + os.read + decode sequence numbers only, no thread, no states, no ring.
    Shows what the machine's scheduling alone does to latency, to read the reader's figures against."""
    import select

    import serial

    ser = serial.serial_for_url(path, timeout=0.1)
    fd = ser.fileno()
    ser.reset_input_buffer()
    dec = p.StreamDecoder()
    rec = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        ready, _, _ = select.select([fd], [], [], 0.1)
        if ready:
            try:
                data = os.read(fd, 4096)
            except BlockingIOError:
                continue
            now = time.monotonic_ns()
            rec += [(f.sequence, now) for f in dec.feed(data)]
    ser.close()
    return rec


def bench_pty(seconds: float, rate: float, seed: int, baseline_s: float = 0.0, read_period_ms: float = 0.0) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        link = os.path.join(tmp, "touch")
        log_path = os.path.join(tmp, "writes.npy")
        cmd = [sys.executable, "-m", "hapticalign", "sim", "touch", "--pty", "--link", link, "--rate", str(rate),
               "--seed", str(seed), "--clock", "monotonic", "--seconds", str(seconds + 30),
               "--write-log", log_path, "--stats-json"]
        sim = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            path = sim.stdout.readline().strip()
            if not path:
                raise RuntimeError(f"sim touch did not start: {sim.stderr.read()}")
            bare = _bare_loop(link, baseline_s) if baseline_s > 0 else []
            n_max = int(seconds * rate * 1.2) + 1000
            states = StateLog(n_max)

            reader = DeviceReader(link, stall_s=5.0, open_options={"read_period_ms": read_period_ms})
            reader.add_listener(states)
            reader.start()
            if not reader.wait_connected(5.0):
                raise RuntimeError(f"could not open {link}: {reader.stats()['last_error']}")
            time.sleep(0.5)  # let the first buffer flush settle
            s0 = reader.stats()
            states.recording.set()
            wall0, cpu0 = time.monotonic(), time.process_time()
            time.sleep(seconds)
            wall1, cpu1 = time.monotonic(), time.process_time()
            states.recording.clear()
            s1 = reader.stats()
            reader.stop()
        finally:
            sim.terminate()
            _, err = sim.communicate(timeout=30)
        sim_stats = next((json.loads(ln) for ln in err.splitlines() if ln.startswith("{")), {})
        writes = np.load(log_path) if os.path.exists(log_path) else np.zeros((0, 3), dtype=np.int64)
    seqs, hosts, dues = states.kept()
    n = len(seqs)
    wr_ms = write_to_state_ms(seqs, hosts, writes)
    bare_ms = write_to_state_ms(np.array([a for a, _ in bare], dtype=np.int64),
                                 np.array([b for _, b in bare], dtype=np.int64), writes)
    due_ms = (hosts - dues) / 1e6
    seq_span = int(seqs[-1] - seqs[0] + 1) if n else 0
    return {
        "seconds": round(wall1 - wall0, 3),
        "frames": s1["frames"] - s0["frames"],
        "sequence_span": seq_span,
        "lost_frames": s1["lost_frames"] - s0["lost_frames"],
        "gaps": s1["gaps"] - s0["gaps"],
        "crc_failures": s1["crc_failures"] - s0["crc_failures"],
        "resyncs": s1["resyncs"] - s0["resyncs"],
        "emitter_ticks_skipped": sim_stats.get("frames_suppressed"),
        "emitter_frames_dropped": sim_stats.get("frames_dropped"),
        "read_period_ms": read_period_ms,
        "decode_cpu_percent_of_one_core": round(100.0 * (cpu1 - cpu0) / (wall1 - wall0), 2),
        "write_to_state_ms_p50": pct(wr_ms, 50),
        "write_to_state_ms_p99": pct(wr_ms, 99),
        "write_to_state_ms_max": pct(wr_ms, 100),
        "bare_loop_seconds": baseline_s,
        "bare_loop_ms_p50": pct(bare_ms, 50),
        "bare_loop_ms_p99": pct(bare_ms, 99),
        "bare_loop_ms_max": pct(bare_ms, 100),
        "due_to_state_ms_p50": round(float(np.percentile(due_ms, 50)), 3) if n else None,
        "due_to_state_ms_p99": round(float(np.percentile(due_ms, 99)), 3) if n else None,
        "load_average_1min": round(os.getloadavg()[0], 2),
    }


def bench_random(mb: float, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    dec = p.StreamDecoder()
    exceptions = 0
    accepted = 0
    total = int(mb * 1e6)
    t0 = time.perf_counter()
    done = 0
    while done < total:
        chunk = rng.bytes(min(65536, total - done))
        done += len(chunk)
        try:
            accepted += len(dec.feed(chunk))
        except Exception:  # the target is "no exception": count, do not stop
            exceptions += 1
    dt = time.perf_counter() - t0
    return {"bytes": total, "exceptions": exceptions, "false_frames": accepted, "crc_failures": dec.crc_failures,
            "MB_per_s": round(total / 1e6 / dt, 1)}


def bench_decode_only(n: int, seed: int) -> dict:
    """Decoding alone (bytes -> StylusState, no I/O, no thread), on frames from the scenario."""
    src = FrameSource(Scenario(seed), 1000.0)
    src.start(0)
    chunks = []
    while len(chunks) < n:
        chunks += src.due(len(chunks) * src.period_ns + 999 * src.period_ns)
    dec = p.StreamDecoder()
    t0 = time.process_time()
    for c in chunks:
        for f in dec.feed(c):
            f.to_state(0)
    us = (time.process_time() - t0) / len(chunks) * 1e6
    return {"frames": len(chunks), "us_per_frame": round(us, 2), "percent_of_one_core_at_1kHz": round(us / 10.0, 2)}


def _random_frame(rng, seq: int) -> p.Frame:
    pose = Pose(__import__("scipy").spatial.transform.Rotation.random(random_state=rng), rng.uniform(-0.2, 0.2, 3))
    joints = rng.uniform(-2, 2, 6) if rng.random() < 0.5 else None
    return p.frame_from_pose(seq, int(rng.integers(0, 2**62)), pose, int(rng.integers(0, 4)), 2, joints)


def bench_interleaved(n: int, seed: int) -> dict:
    rng = np.random.default_rng(seed + 1)
    # the same vectors as docs/protocol-vectors.json (a test keeps the file equal to vectors.build()), which
    # an installed wheel does not carry
    vec = vectors.build()["vectors"]
    intact = [bytes.fromhex(v["hex"]) for v in vec if v["kind"] == "frame" and "fields" in v]
    stream = bytearray()
    sent = []
    for i in range(n):
        stream += rng.bytes(int(rng.integers(0, 200)))
        if i % 10 == 0:
            data = intact[i // 10 % len(intact)]
            sent.append(p.decode_frame(data).sequence)
        else:
            fr = _random_frame(rng, 100000 + i)
            data = p.encode_frame(fr)
            sent.append(fr.sequence)
        stream += data
    dec = p.StreamDecoder()
    got = []
    i = 0
    while i < len(stream):
        k = int(rng.integers(1, 300))
        got += [f.sequence for f in dec.feed(bytes(stream[i:i + k]))]
        i += k
    # the random bytes may, very rarely, hide a frame's sync inside a false header that then
    # swallows it; every such loss would show here
    missing = len(sent) - sum(1 for a, b in zip(sent, got) if a == b) if len(got) == len(sent) else None
    return {"intact_frames": len(sent), "decoded": len(got), "in_order_and_equal": got == sent,
            "missing": missing if missing is not None else len(sent) - len(got), "bytes": len(stream)}


def bench_replug(cycles: int, seed: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        link = os.path.join(tmp, "touch")
        sim = SimTouch(Scenario(seed), 1000.0, link=link).start()
        first_after = {}
        lock = threading.Lock()

        def on_event(ev) -> None:
            if isinstance(ev, StylusState):
                with lock:
                    if "t" in first_after and "got" not in first_after and ev.host_time_ns > first_after["t"]:
                        first_after["got"] = ev.host_time_ns

        reader = DeviceReader(link)
        reader.add_listener(on_event)
        reader.start()
        reader.wait_connected(5.0)
        times, resumed = [], 0
        try:
            for _ in range(cycles):
                time.sleep(0.3)
                sim.unplug()
                time.sleep(0.5)
                with lock:
                    first_after.clear()
                    first_after["t"] = time.monotonic_ns()
                sim.replug()
                deadline = time.monotonic() + 5.0
                while "got" not in first_after and time.monotonic() < deadline:
                    time.sleep(0.001)
                resumed += "got" in first_after
                times.append((first_after.get("got", first_after["t"] + 5_000_000_000) - first_after["t"]) / 1e6)
        finally:
            reader.stop()
            sim.stop()
    return {"cycles": cycles, "resumed": resumed, "resume_ms_max": round(max(times), 1), "resume_ms_median": round(float(np.median(times)), 1),
            "reconnects": reader.stats()["reconnects"]}


def run(args) -> int:
    out = {}
    out["decode_only"] = r = bench_decode_only(5000, args.seed)
    if not args.json:
        print(f"decode only (bytes -> StylusState, no I/O): {r['us_per_frame']} us per frame = "
              f"{r['percent_of_one_core_at_1kHz']} % of one core at 1 kHz, over {r['frames']} frames")
    out["random"] = r = bench_random(args.random_mb, args.seed)
    if not args.json:
        print(f"random bytes: {r['bytes'] / 1e6:.1f} MB, {r['exceptions']} exceptions, {r['false_frames']} false frames "
              f"accepted ({r['crc_failures']} candidate headers failed CRC), {r['MB_per_s']} MB/s  [target: 0 exceptions, <= 1 false frame]")
    out["interleaved"] = r = bench_interleaved(args.interleaved, args.seed)
    if not args.json:
        print(f"interleaved: {r['decoded']} of {r['intact_frames']} intact frames decoded, in order and equal: "
              f"{r['in_order_and_equal']}  [target: every intact frame]")
    out["replug"] = r = bench_replug(args.replugs, args.seed)
    if not args.json:
        print(f"unplug/replug: decoding resumed {r['resume_ms_median']} ms (median), {r['resume_ms_max']} ms (max) after "
              f"the port came back, {r['cycles']} cycles  [target: <= 1000 ms]")
    out["pty"] = runs = []
    for k, period in enumerate(args.read_period_ms):
        r = bench_pty(args.seconds, args.rate, args.seed, args.baseline_seconds if k == 0 else 0.0, period)
        runs.append(r)
        if args.json:
            continue
        wake = "a wake-up per frame" if not period else f"reads every {period:g} ms"
        print(f"pty {args.rate:.0f} Hz for {r['seconds']} s, {wake}: {r['frames']} frames over a sequence span of "
              f"{r['sequence_span']}, {r['lost_frames']} lost in {r['gaps']} gaps (emitter: {r['emitter_ticks_skipped']} "
              f"ticks skipped falling behind, {r['emitter_frames_dropped']} dropped beyond its 250 ms backlog), "
              f"decode CPU {r['decode_cpu_percent_of_one_core']} % of one core, write->state p50 "
              f"{r['write_to_state_ms_p50']} ms, p99 {r['write_to_state_ms_p99']} ms, max {r['write_to_state_ms_max']} ms "
              f"(tick due->state p99 {r['due_to_state_ms_p99']} ms), load average {r['load_average_1min']} on "
              f"{os.cpu_count()} CPUs  [targets: 0 lost, <= 5 %, p99 <= 2 ms]")
        if r["bare_loop_seconds"]:
            print(f"  baseline, bare select/read loop on the same pty for {r['bare_loop_seconds']} s: write->receipt p50 "
                  f"{r['bare_loop_ms_p50']} ms, p99 {r['bare_loop_ms_p99']} ms, max {r['bare_loop_ms_max']} ms")
    if args.link_seconds > 0:
        out["bridge_links"] = links = bench_bridge_links(args.link_seconds)
        if not args.json:
            if "skipped" in links:
                print(f"bridge links: not run: {links['skipped']}")
            for name in LINKS if "skipped" not in links else ():
                r = links[name]
                print(f"bridge {name:5} {r['url']}: {r['frames']} frames in {r['seconds']} s ({r['rate_hz']} Hz), "
                      f"{r['lost_frames']} lost in {r['gaps']} gaps (bridge ring drops {r['bridge_ring_drops']}), "
                      f"write->state p50 {r['write_to_state_ms_p50']} ms, p99 {r['write_to_state_ms_p99']} ms, max "
                      f"{r['write_to_state_ms_max']} ms; sample->state p99 {r['sample_to_state_ms_p99']} ms  "
                      f"[targets: 1 kHz, 0 lost]")
            if "skipped" not in links:
                print(f"  load average {links['load_average_1min']} on {os.cpu_count()} CPUs")
    if args.json:
        print(json.dumps(out))
    return 0
