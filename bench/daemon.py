"""``hapticalign bench daemon``: the daemon process under a realistic load, measured from outside.

Setup: ``hapticalign daemon`` as its own process; a looping Scenario drives the simulated Touch on
a real pty (1 kHz by default, ``hapticalign sim touch``) and the simulated headset on zenoh (HMD
60 Hz, fingertip 30 Hz, own clock, transport delay, ``hapticalign sim xr``), each a process of its
own as a device is, on one timeline; an independent zenoh subscriber listens in a process of its
own (``hapticalign.bench.pose_listener``), as an XR app would. ``--load N`` adds N busy loops for
the whole run (the measured window and the baseline), so "under load" is a setting. The
scripted user calibrates again and again (8 presses, the session finishes at the 8th; the next
press starts the next session). After a warm-up, for ``--seconds`` the bench counts:

- stylus states (whole run): the sequence gaps and CRC failures the daemon saw between its first
  and last frame, beside the ticks the simulated Touch itself skipped (starved of CPU: a hardware
  Touch would not) and those it could not write because the pty was full (the daemon not
  draining it); the daemon's loss is its gaps less the Touch's own skips;
- zenoh samples (whole run): published by the headset vs received by the daemon, and its sequence gaps;
- the daemon's CPU (% of one core, from /proc/<pid>/stat, with its device reader process), split by kernel thread name
  (``hapticalign.threads``; zenoh's own threads keep theirs) and into user / system time, and its
  largest RSS;
- press -> base pose: from the press (the button edge's device time on the host clock) to the
  base_pose sample arriving at the subscriber, to the daemon's own stamp just before its put
  (``t_ns``), and from the capture being ready (its last sample in) to arrival; p50 / p99 / max;
- MCAP bytes per minute: all session files over the time from the first press to the end (the
  sessions follow each other with a few seconds between them).

Nothing is asserted: the figures are printed (``--json``: one JSON object) for the docs.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

from hapticalign.bench import baselines
from hapticalign.bench.baselines import ratio, tree_cpu_s
from hapticalign.recording.reader import read_recording
from hapticalign.zenoh_config import build_config, loopback_endpoint


def add_arguments(parser) -> None:
    parser.add_argument("--seconds", type=float, default=90.0,
                        help="measured window (s, default 90: about 24 presses with a pose, 3 a session, for a p99)")
    parser.add_argument("--warmup", type=float, default=3.0, help="seconds of load before measuring")
    parser.add_argument("--seed", type=int, default=9, help="scenario seed")
    parser.add_argument("--method", default="geometric", help="estimator the daemon runs")
    parser.add_argument("--touch-rate", type=float, default=1000.0, help="simulated Touch rate (Hz)")
    parser.add_argument("--align", choices=("centred", "before"), default=None,
                        help="the daemon's capture.align (default: the daemon's own default)")
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="another daemon setting, TOML value (e.g. capture.window_ms=80); repeatable")
    parser.add_argument("--no-record", action="store_true", help="run the daemon with recording off (its share of the CPU)")
    parser.add_argument("--baseline-seconds", type=float, default=15.0,
                        help="seconds of the bare-reader CPU baseline after the daemon's window (0: none)")
    parser.add_argument("--load", type=int, default=0, metavar="N",
                        help="N busy-loop processes at normal priority for the whole run (default 0)")
    parser.add_argument("--keep", action="store_true", help="keep the records directory and logs")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _thread_cpu_s(pid: int) -> dict[int, tuple[str, float, float]]:
    """tid -> (kernel thread name, user s, system s) for every thread of ``pid`` now."""
    out = {}
    tick = os.sysconf("SC_CLK_TCK")
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as f:
                head, tail = f.read().rsplit(")", 1)
        except OSError:   # the thread ended meanwhile
            continue
        fields = tail.split()
        out[int(tid)] = (head.split("(", 1)[1], int(fields[11]) / tick, int(fields[12]) / tick)
    return out


def _thread_shares(t0: dict, t1: dict, cpu_s: float, dur: float) -> dict:
    """Per kernel thread name, % of one core over the window (threads started in it count from 0),
    the user / system split, and what threads that ended in the window took."""
    by_name: dict[str, float] = {}
    user = system = 0.0
    for tid, (name, u, sy) in t1.items():
        u0, s0 = t0.get(tid, (name, 0.0, 0.0))[1:]
        by_name[name] = by_name.get(name, 0.0) + (u - u0) + (sy - s0)
        user += u - u0
        system += sy - s0
    shares = {k: round(100.0 * v / dur, 1) for k, v in sorted(by_name.items(), key=lambda kv: -kv[1]) if v > 0}
    return {"threads": shares, "user": round(100.0 * user / dur, 1), "system": round(100.0 * system / dur, 1),
            "ended_threads": round(100.0 * max(0.0, cpu_s - user - system) / dur, 1)}


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


# the scripted user's time between presses (s): shorter than the scenario's default, for more presses a minute
MOVE_S = (0.5, 0.8)


def _end(proc: subprocess.Popen) -> None:
    """SIGTERM a helper process and wait for it (idempotent)."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()


def _pct(values, q):
    return None if not values else round(float(np.percentile(values, q)), 2)


def run(args) -> int:
    import zenoh

    work = Path(tempfile.mkdtemp(prefix="hapticalign-bench-daemon-"))
    station = "bench" + uuid.uuid4().hex[:6]
    prefix = f"hapticalign/{station}"
    ep, link, records = loopback_endpoint(), work / "touch", work / "records"
    (work / "daemon.toml").write_text(_daemon_toml(args))
    log = open(work / "daemon.log", "w+")
    env = {k: v for k, v in os.environ.items() if not k.startswith("HAPTICALIGN_")}
    proc = subprocess.Popen([sys.executable, "-m", "hapticalign", "daemon", "--config", str(work / "daemon.toml"),
                             "--device", str(link), "--listen", ep, "--station", station, "--record-dir", str(records),
                             "--method", args.method, "--log-level", "WARNING", "--insecure", *(["--no-record"] if args.no_record else [])],
                            stdout=log, stderr=subprocess.STDOUT, env=env)

    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(max(0, args.load))]
    scenario_args = ["--seed", str(args.seed), "--presses", "8", "--noise", "default", "--move-s", ",".join(map(str, MOVE_S))]
    touch = _TouchProcess(link, args.touch_rate, scenario_args, work, env, log)
    client = zenoh.open(build_config(connect=[ep]))
    # The headset is a process of its own, as a real one is a device of its own. Same scenario, same
    # timeline (both released with one host time on their stdin).
    headset_stats = work / "headset.json"
    headset = subprocess.Popen([sys.executable, "-m", "hapticalign", "sim", "xr", *scenario_args,
                                "--loop", "--station", station, "--connect", ep, "--release-from-stdin",
                                "--stats-out", str(headset_stats)],
                               stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log, env=env, text=True)
    # The pose subscriber runs in its own process, as an XR app would: arrivals stamped here would
    # wait for this process's interpreter lock, which the simulated Touch holds at 1 kHz.
    poses_file = work / "poses.jsonl"
    listener = subprocess.Popen([sys.executable, "-m", "hapticalign.bench.pose_listener", "--connect", ep,
                                 "--key", f"{prefix}/base_pose", "--out", str(poses_file)],
                                stdout=subprocess.PIPE, stderr=log, env=env, text=True)

    def poses() -> list[tuple[int, dict]]:
        if not poses_file.exists():
            return []
        rows = [json.loads(line) for line in poses_file.read_text(encoding="utf-8").splitlines() if line.endswith("}")]
        return [(r["rx_t_ns"], r["msg"]) for r in rows]

    def status() -> dict | None:
        try:
            for r in client.get(f"{prefix}/status", timeout=2.0):
                if r.ok is not None:
                    return json.loads(r.ok.payload.to_bytes())
        except Exception:
            return None
        return None

    try:
        for helper, what in ((listener, "base_pose listener"), (headset, "simulated headset")):
            if helper.stdout.readline().strip() != "ready":
                raise RuntimeError(f"the {what} did not start:\n" + log_text(log))
        touch.start()
        end = time.monotonic() + 30
        while time.monotonic() < end:
            if proc.poll() is not None:
                raise RuntimeError("daemon exited:\n" + log_text(log))
            st = status()
            if st and st["device"]["connected"] and st["streams"]["hmd"]["received"] > 0:
                break
            time.sleep(0.2)
        else:
            raise RuntimeError("daemon did not come up:\n" + log_text(log))
        release_ns = time.monotonic_ns()
        for device in (headset, touch.proc):
            device.stdin.write(f"{release_ns}\n")
            device.stdin.flush()
        released = time.monotonic()
        time.sleep(args.warmup)

        (cpu0, kids0), threads0, wall0 = tree_cpu_s(proc.pid), _thread_cpu_s(proc.pid), time.monotonic()
        rss = []
        t_begin = time.monotonic_ns()
        while time.monotonic() - wall0 < args.seconds:
            rss.append(_rss_mb(proc.pid))
            time.sleep(min(1.0, max(0.0, args.seconds - (time.monotonic() - wall0))))
        (cpu1, kids1), threads1, wall1 = tree_cpu_s(proc.pid), _thread_cpu_s(proc.pid), time.monotonic()
        t_end = time.monotonic_ns()
        window = [(t, m) for t, m in poses() if t_begin <= t <= t_end]
        # Losses are counted over the whole run: stop both sources, let what is in flight arrive
        # (and the daemon's half-second stats cache refresh), then compare totals.
        _end(headset)
        t1s = touch.stop()
        stopped = time.monotonic()
        h1 = json.loads(headset_stats.read_text())
        time.sleep(1.0)
        s1 = status()
        # The CPU baseline: the daemon gone, a bare reader on the same pty at the same rate.
        bare = None
        if args.baseline_seconds > 0:
            _end(proc)
            touch = _TouchProcess(link, args.touch_rate, scenario_args, work, env, log, released=True)
            touch.start()
            bare = baselines.bare_reader_cpu(str(link), args.baseline_seconds, env=env)
            touch.stop()
    finally:
        _end(headset)
        touch.stop()
        _end(listener)
        client.close()
        _end(proc)
        for b in busy:
            _end(b)

    dur = wall1 - wall0
    d1 = s1["device"]["stats"]
    lat_press = [(t - m["timing"]["press_t_ns"]) / 1e6 for t, m in window if m.get("timing")]
    # press -> the daemon's own stamp just before its put (t_ns): the rest of lat_press is delivery
    lat_put = [(m["t_ns"] - m["timing"]["press_t_ns"]) / 1e6 for _, m in window if m.get("timing")]
    lat_ready = [(t - m["timing"]["ready_t_ns"]) / 1e6 for t, m in window if m.get("timing")]
    # press -> the estimator starting on it: the edge read, the samples awaited, the worker's turn
    lat_start = [(m["timing"]["estimate_started_t_ns"] - m["timing"]["press_t_ns"]) / 1e6 for _, m in window
                 if m.get("timing", {}).get("estimate_started_t_ns")]
    est_ms = [m["timing"]["estimate_ms"] for _, m in window if m.get("timing")]
    est_cpu_ms = [m["timing"]["estimate_cpu_ms"] for _, m in window if "estimate_cpu_ms" in m.get("timing", {})]
    speculative = sum(bool(m["timing"].get("speculative")) for _, m in window if m.get("timing"))
    files = list(records.glob("*.mcap"))
    mcap_bytes = sum(p.stat().st_size for p in files)
    est_floor = baselines.estimator_back_to_back(args.method, baselines.recorded_press_sets(files))
    cpu_pct = round(100.0 * (cpu1 - cpu0) / dur, 1)
    p99_press = _pct(lat_press, 99)
    captures = _capture_decisions(files)
    recorded_s = max(1e-9, stopped - released)
    streams1 = s1["streams"]
    out = {
        "seconds": round(dur, 1),
        "touch_rate_hz": args.touch_rate,
        "method": args.method,
        "stylus_whole_run": {
            "sim_written_whole": t1s["frames_written"],
            "sim_dropped_pty_full": t1s["frames_dropped"],
            "sim_ticks_skipped_starved": t1s["ticks_skipped"],
            "sim_max_late_ms": t1s["max_late_ms"],
            "daemon_decoded": d1["frames"],
            "daemon_sequence_gaps_frames": d1["lost_frames"],
            # a gap the Touch made itself is not the daemon's loss
            "daemon_lost_frames": max(0, d1["lost_frames"] - t1s["ticks_skipped"]),
            "daemon_crc_failures": d1["crc_failures"],
            "daemon_listener_states": s1["streams"]["stylus"]["received"],
        },
        # Samples published before the daemon's subscription matched never count as lost: the loss
        # figure is the sequence numbers missing between the first and the last sample received.
        "zenoh_whole_run": {
            kind: {
                "published": h1[kind],
                "received": streams1[kind]["received"],
                "lost_sequence_gaps": streams1[kind]["seq_gaps"],
            } for kind in ("hmd", "fingertip")
        },
        # how far behind its schedule the simulated headset put a sample: a late sample delays its
        # press's capture, whatever the daemon does
        "sim_headset_late_ms_max": round(h1.get("late_ms_max", 0.0), 2),
        "sim_headset_dropped_late": h1.get("dropped_late"),
        "busy_loops": args.load,
        "daemon_cpu_percent_of_one_core": cpu_pct,
        "daemon_cpu_by_thread": _thread_shares(threads0, threads1, (cpu1 - kids1) - (cpu0 - kids0), dur),
        "daemon_reader_process_cpu_percent": round(100.0 * (kids1 - kids0) / dur, 1),
        "daemon_rss_mb_max": round(max(rss), 1) if rss else None,
        "press_to_base_pose_ms": {"n": len(lat_press), "p50": _pct(lat_press, 50), "p99": _pct(lat_press, 99),
                                  "max": _pct(lat_press, 100)},
        "press_to_publish_in_daemon_ms": {"p50": _pct(lat_put, 50), "p99": _pct(lat_put, 99), "max": _pct(lat_put, 100)},
        "capture_ready_to_base_pose_ms": {"n": len(lat_ready), "p50": _pct(lat_ready, 50), "p99": _pct(lat_ready, 99),
                                          "max": _pct(lat_ready, 100)},
        "press_to_estimate_start_ms": {"p50": _pct(lat_start, 50), "p99": _pct(lat_start, 99), "max": _pct(lat_start, 100)},
        "estimator_ms": {"p50": _pct(est_ms, 50), "p99": _pct(est_ms, 99), "max": _pct(est_ms, 100)},
        # the estimator's own thread CPU: what is left of estimator_ms is waiting for the GIL or a core
        "estimator_cpu_ms": {"p50": _pct(est_cpu_ms, 50), "p99": _pct(est_cpu_ms, 99), "max": _pct(est_cpu_ms, 100)},
        "estimates_speculative": f"{speculative} of {len(est_ms)}",
        # Baselines of this run (bench/baselines.py) and the ratios targets are stated in.
        "baseline_bare_reader": bare,
        "baseline_estimator_back_to_back_ms": est_floor,
        "ratio_cpu_to_bare_reader": ratio(cpu_pct, bare and bare["cpu_percent_of_one_core"]),
        "ratio_press_to_pose_p99_to_estimator_p99": ratio(p99_press, est_floor["p99"]),
        "ratio_estimator_p50_in_daemon_to_back_to_back": ratio(_pct(est_ms, 50), est_floor["p50"]),
        "speculation_whole_run": s1.get("speculation"),
        "mcap_bytes_per_minute": int(mcap_bytes / (recorded_s / 60.0)),
        "mcap_files": len(files),
        "captures_whole_run": captures,
        "sessions_finished_in_window": sum(1 for _, m in window if m.get("final")),
        "daemon_internal_errors": s1.get("internal_errors"),
        "capture_align": args.align or "daemon default",
        "recording": not args.no_record,
        "recording_ok": s1["recording"]["ok"],
        "load_average": os.getloadavg()[0],
        "utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
    }
    if args.keep:
        out["work_dir"] = str(work)
    else:
        import shutil

        shutil.rmtree(work, ignore_errors=True)
    if args.json:
        print(json.dumps(out))
    else:
        print(f"hapticalign bench daemon: {out['seconds']} s, Touch at {args.touch_rate:.0f} Hz, method {args.method}")
        for k, v in out.items():
            if k not in ("seconds", "touch_rate_hz", "method"):
                print(f"  {k}: {v}")
    return 0


class _TouchProcess:
    """``hapticalign sim touch`` on the bench's pty in a process of its own, on the bench's timeline
    (released through its stdin) unless ``released`` (the baseline: the script runs at once)."""

    def __init__(self, link, rate_hz, scenario_args, work, env, log, released: bool = False) -> None:
        self.cmd = [sys.executable, "-m", "hapticalign", "sim", "touch", "--pty", "--link", str(link),
                    "--rate", str(rate_hz), "--clock", "monotonic", "--stats-json", *scenario_args,
                    *([] if released else ["--release-from-stdin"])]
        self.env, self.log, self.stats_file = env, log, work / f"touch-{uuid.uuid4().hex[:6]}.stderr"
        self.proc: subprocess.Popen | None = None

    def start(self) -> None:
        self.err = open(self.stats_file, "w+")
        self.proc = subprocess.Popen(self.cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.err,
                                     env=self.env, text=True)
        if not self.proc.stdout.readline().startswith("/dev/"):
            raise RuntimeError("the simulated Touch did not start:\n" + log_text(self.err))

    def stop(self) -> dict:
        """Stop it; its counters (``--stats-json``)."""
        if self.proc is None:
            return {}
        _end(self.proc)
        self.proc = None
        self.err.seek(0)
        lines = [ln for ln in self.err.read().splitlines() if ln.startswith("{")]
        self.err.close()
        return json.loads(lines[-1]) if lines else {}


def _daemon_toml(args) -> str:
    """The bench's daemon configuration: 8 presses a session, sessions back to back (no check
    presses), plus --align and every --set."""
    # a calibration after a calibration: with check presses on, every press after the first
    # session would be a check press and the bench would time one session a run
    sections: dict[str, list[str]] = {"session": ["finish_count = 8", "check_presses = false"]}
    if args.align:
        sections.setdefault("capture", []).append(f'align = "{args.align}"')
    for item in args.set:
        key, sep, value = item.partition("=")
        section, dot, name = key.strip().partition(".")
        if not sep or not dot:
            raise SystemExit(f"hapticalign bench daemon: --set wants SECTION.KEY=VALUE, got {item!r}")
        sections.setdefault(section, []).append(f"{name} = {value.strip()}")
    return "".join(f"[{sec}]\n" + "".join(line + "\n" for line in lines) for sec, lines in sections.items())


def _capture_decisions(files) -> dict:
    """Accepted presses and rejections by reason over the recorded sessions (the /capture records)."""
    out: dict = {"accepted": 0, "rejected": {}}
    for path in files:
        try:
            rec = read_recording(path)
        except Exception as exc:  # a file cut by the daemon's stop: count what the others say
            out.setdefault("unreadable", []).append(f"{path.name}: {exc}")
            continue
        for m in rec.messages("/capture"):
            if m.message.get("accepted"):
                out["accepted"] += 1
            else:
                r = m.message.get("reason") or "?"
                out["rejected"][r] = out["rejected"].get(r, 0) + 1
    return out


def log_text(log) -> str:
    log.flush()
    log.seek(0)
    return log.read()[-3000:]
