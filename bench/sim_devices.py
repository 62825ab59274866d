"""``hapticalign bench sim``: what the simulated devices cost and whether they keep time, from outside.

Each device runs as the process it is in a scene, and this process measures it through /proc:

- the simulated Touch (``hapticalign sim touch --pty``, 1 kHz, the scripted calibration looping),
  drained by the bare reader of ``bench daemon``'s baseline (pyserial + the protocol decoder, in a
  process of its own): its CPU (% of one core, from ``/proc/PID/stat`` and from the scheduler's
  own ns count ``/proc/PID/task/*/schedstat``), the ticks it wrote, skipped (starved) and dropped
  (pty full), and the rate the reader measured;
- the simulated headset (``hapticalign sim xr``, HMD 60 Hz + fingertip 30 Hz, the ``field``
  profile): its CPU the same two ways, samples published and dropped late.

``--load N`` runs N busy loops at normal priority meanwhile. Targets (docs/benchmarks.md): the
Touch at most 5 % of a core with every tick written, the headset at most 3 %.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hapticalign.bench.baselines import cpu_s


def add_arguments(parser) -> None:
    parser.add_argument("--seconds", type=float, default=15.0, help="measured window per device (s, default 15)")
    parser.add_argument("--load", type=int, default=0, metavar="N", help="N busy loops meanwhile (default 0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def schedstat_s(pid: int) -> float:
    """CPU seconds of every thread of ``pid`` as the scheduler counts them (ns, not clock ticks)."""
    total = 0
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/schedstat") as f:
                total += int(f.read().split()[0])
        except OSError:
            pass   # the thread ended meanwhile
    return total / 1e9


def _window(pid: int, seconds: float) -> dict:
    c0, s0, t0 = cpu_s(pid), schedstat_s(pid), time.monotonic()
    time.sleep(seconds)
    c1, s1, t1 = cpu_s(pid), schedstat_s(pid), time.monotonic()
    return {"cpu_percent_proc_stat": round(100 * (c1 - c0) / (t1 - t0), 2),
            "cpu_percent_schedstat": round(100 * (s1 - s0) / (t1 - t0), 2), "seconds": round(t1 - t0, 1)}


def _stop(proc: subprocess.Popen) -> str:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        _, err = proc.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    return err or ""


def touch_cost(seconds: float, work: Path) -> dict:
    link = str(work / "touch")
    touch = subprocess.Popen([sys.executable, "-m", "hapticalign", "sim", "touch", "--pty", "--link", link,
                              "--clock", "monotonic", "--seconds", str(seconds + 8), "--stats-json"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    reader = None
    try:
        if not touch.stdout.readline().startswith("/dev/"):
            raise RuntimeError("sim touch did not start: " + _stop(touch)[-2000:])
        reader = subprocess.Popen([sys.executable, "-m", "hapticalign.bench.bare_reader", link, str(seconds + 4)],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        if reader.stdout.readline().strip() != "ready":
            raise RuntimeError("bare reader did not start: " + reader.stderr.read()[-2000:])
        time.sleep(1.5)    # past both start-ups
        out = _window(touch.pid, seconds)
        read = json.loads(reader.communicate(timeout=30)[0].strip().splitlines()[-1])
    finally:
        if reader is not None and reader.poll() is None:
            reader.kill()
        err = _stop(touch)
    stats = json.loads([ln for ln in err.splitlines() if ln.startswith("{")][-1])
    out.update(ticks=stats["ticks"], written=stats["frames_written"], skipped_starved=stats["ticks_skipped"],
               dropped_pty_full=stats["frames_dropped"], max_late_ms=stats["max_late_ms"], priority=stats["priority"],
               reader_frames_per_s=round(read["frames"] / read["seconds"], 1))
    return out


def headset_cost(seconds: float, work: Path) -> dict:
    stats_file = work / "xr.json"
    xr = subprocess.Popen([sys.executable, "-m", "hapticalign", "sim", "xr", "--noise", "field", "--loop",
                           "--station", "benchsim" + str(os.getpid()), "--stats-out", str(stats_file)],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(3.0)    # zenoh up, first block sampled
        out = _window(xr.pid, seconds)
    finally:
        _stop(xr)
    st = json.loads(stats_file.read_text())
    out.update(hmd=st["hmd"], fingertip=st["fingertip"], dropped_late=st["dropped_late"],
               late_ms_max=round(st["late_ms_max"], 1))
    return out


def run(args) -> int:
    work = Path(tempfile.mkdtemp(prefix="hapticalign-bench-sim-"))
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(max(0, args.load))]
    try:
        result = {"busy_loops": args.load, "load_average_before": round(os.getloadavg()[0], 2),
                  "touch_1khz": touch_cost(args.seconds, work), "headset_60_30hz": headset_cost(args.seconds, work),
                  "utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime())}
    finally:
        for b in busy:
            b.kill()
            b.wait()
    if args.json:
        print(json.dumps(result))
        return 0
    t, h = result["touch_1khz"], result["headset_60_30hz"]
    print(f"hapticalign bench sim ({result['utc']} UTC, {args.load} busy loops, load {result['load_average_before']})")
    print(f"  simulated Touch 1 kHz: {t['cpu_percent_schedstat']} % of one core (schedstat; /proc stat "
          f"{t['cpu_percent_proc_stat']} %), {t['written']} of {t['ticks']} ticks written, {t['skipped_starved']} skipped "
          f"starved, {t['dropped_pty_full']} dropped (pty full), max {t['max_late_ms']} ms late, {t['priority']}; "
          f"reader saw {t['reader_frames_per_s']} frames/s")
    print(f"  simulated headset 60 + 30 Hz: {h['cpu_percent_schedstat']} % of one core (schedstat; /proc stat "
          f"{h['cpu_percent_proc_stat']} %), {h['hmd']} HMD + {h['fingertip']} fingertip samples, "
          f"{h['dropped_late']} dropped late, latest {h['late_ms_max']} ms after capture")
    return 0
