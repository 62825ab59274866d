"""``bench soak``'s processes and probes: the zenoh router, the daemon under test, the monitor
client (base poses, status queries, the flood sender), and the RSS readings of /proc."""
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from hapticalign.processes import stop_process
from hapticalign.zenoh_config import build_config, free_tcp_port

FLOOD_N = 10_000


ROUTER_CODE = """
import json, signal, sys, threading, zenoh
from hapticalign.threads import SignalEvent
c = zenoh.Config()
c.insert_json5("mode", '"router"')
c.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:" + sys.argv[1]]))
c.insert_json5("scouting/multicast/enabled", "false")
s = zenoh.open(c)
print("ready", flush=True)
stop = SignalEvent()
signal.signal(signal.SIGTERM, lambda *a: stop.set())
stop.wait()
s.close()
"""


def free_port() -> int:
    return free_tcp_port()


def _wait_port(port: int, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return True
        time.sleep(0.05)
    return False


def rss_kb(pid: int) -> int | None:
    """VmRSS of ``pid`` (kB), None when it is gone."""
    split = rss_split(pid)
    return None if split is None else split.get("rss")


_RSS_FIELDS = {"VmRSS": "rss", "RssAnon": "anon", "RssFile": "file", "RssShmem": "shmem"}


def rss_split(pid: int) -> dict | None:
    """VmRSS of ``pid`` and its parts (kB): ``anon`` (the process's own heap, Python and native),
    ``file`` (mapped libraries) and ``shmem`` (shared memory it maps: zenoh's SHM pools of other
    processes on this host count here). None when the process is gone."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    out = {}
    for line in text.splitlines():
        name = line.split(":", 1)[0]
        if name in _RSS_FIELDS:
            out[_RSS_FIELDS[name]] = int(line.split()[1])
    return out or None


def _growth_pct(a: int | None, b: int | None) -> float | None:
    return None if not a or b is None else round(100.0 * (b - a) / a, 1)


class Router:
    """A zenoh router in its own process on tcp/127.0.0.1:<port>; ``kill()`` is a SIGKILL."""
    def __init__(self, port: int):
        self.port = port
        self.proc: subprocess.Popen | None = None
        self.restarts = 0

    def start(self) -> None:
        self.proc = subprocess.Popen([sys.executable, "-c", ROUTER_CODE, str(self.port)], stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL, text=True)
        if self.proc.stdout.readline().strip() != "ready" or not _wait_port(self.port, 10):
            raise RuntimeError("zenoh router did not start")

    def kill(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()

    def stop(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.kill()


# The environment systemd/hapticalign@.service gives the daemon, so the soak measures what ships:
# two malloc arenas instead of up to 8 per core. The daemon's threads (zenoh's runtime, the
# recorder, the device reader, the worker) each got an arena of their own, and after a flood
# every one kept its free pages: measured in the soak, malloc's in-use bytes stayed at 29-30 MB
# while its retained free bytes went 4.7 -> 16.2 MB with the default and 2.7 -> 9.1 MB with 2.
DAEMON_ENV = {"MALLOC_ARENA_MAX": "2"}


class DaemonProc:
    """``hapticalign daemon`` in its own process (environment as under systemd: DAEMON_ENV), log appended to ``log``."""
    def __init__(self, workdir: Path, *, link: str, router_port: int, station: str, toml: str = "", env=None):
        self.workdir = workdir
        self.link = link
        self.router_port = router_port
        self.station = station
        self.records = workdir / "records"
        self.config = workdir / f"{station}.toml"
        self.config.write_text(toml)
        self.log_path = workdir / f"{station}.log"
        self.env = {k: v for k, v in (env or os.environ).items() if not k.startswith("HAPTICALIGN_")}
        self.proc: subprocess.Popen | None = None
        self.starts = 0

    def start(self, extra_env: dict | None = None, preexec_fn=None) -> None:
        log = open(self.log_path, "a")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "hapticalign", "daemon", "--config", str(self.config), "--device", self.link,
             "--connect", f"tcp/127.0.0.1:{self.router_port}", "--station", self.station,
             "--record-dir", str(self.records), "--insecure"],
            stdout=log, stderr=subprocess.STDOUT, env={**self.env, **DAEMON_ENV, **(extra_env or {})}, preexec_fn=preexec_fn)
        log.close()
        self.starts += 1

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait()

    def terminate(self, timeout: float = 10.0) -> tuple[int | None, float]:
        """SIGTERM; (exit status or None if it had to be killed, seconds until it exited)."""
        return stop_process(self.proc, timeout)

    def log_text(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""


class Monitor:
    """A zenoh client of the router: base_pose messages, status queries, and the flood sender."""
    def __init__(self, router_port: int, prefix: str):
        import zenoh


        self.zenoh = zenoh
        self.prefix = prefix
        self.session = zenoh.open(build_config(connect=[f"tcp/127.0.0.1:{router_port}"], mode="client"))
        self.base_poses: list[dict] = []
        self._lock = threading.Lock()
        self._sub = self.session.declare_subscriber(f"{prefix}/base_pose", self._on_pose)

    def _on_pose(self, sample) -> None:
        try:
            msg = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with self._lock:
            self.base_poses.append(msg)

    def finals(self) -> list[dict]:
        with self._lock:
            # a calibration restored from the state directory after a restart is no new one, nor is
            # one withdrawn as stale (the headset in another world)
            return [m for m in self.base_poses if m.get("final") and not m.get("restored") and not m.get("stale")]

    def status(self, timeout: float = 1.0) -> dict | None:
        try:
            replies = list(self.session.get(f"{self.prefix}/status", timeout=timeout))
        except Exception:
            return None
        for r in replies:
            if r.ok is not None:
                try:
                    return json.loads(r.ok.payload.to_bytes())
                except ValueError:
                    return None
        return None

    def command(self, name: str) -> dict | None:
        try:
            for r in self.session.get(f"{self.prefix}/cmd/{name}", timeout=5.0):
                if r.ok is not None:
                    return json.loads(r.ok.payload.to_bytes())
        except Exception:
            return None
        return None

    def wait_status(self, pred, timeout: float, poll: float = 0.1) -> dict | None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            st = self.status()
            if st is not None and pred(st):
                return st
            time.sleep(poll)
        return None

    def flood(self, n: int = FLOOD_N, max_payload: int = 16384) -> int:
        """``n`` malformed payloads on xr/hmd and xr/fingertip; returns how many were sent."""
        bad = [b"{this is not json", json.dumps({"t_ns": 1, "position": [0, 0, 0]}).encode(),
               b'{"t_ns": 1, "position": [NaN, 0, 0], "orientation": [0, 0, 0, 1]}',
               b'{"t_ns": 1, "pad": "' + b"x" * (max_payload + 1) + b'"}']
        weights = [4, 3, 2, 1]  # oversize ones are few: each is 16 kB through the router
        kinds = [k for k, w in enumerate(weights) for _ in range(w)]
        keys = [f"{self.prefix}/xr/hmd", f"{self.prefix}/xr/fingertip"]
        for i in range(n):
            self.session.put(keys[i % 2], bad[kinds[i % len(kinds)]], encoding="application/json",
                             congestion_control=self.zenoh.CongestionControl.BLOCK)
        return n

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception:
            pass
        self.session.close()


def process_rss(r: dict) -> None:
    """Derived figures of one daemon process's RSS record (in place).

    ``growth_pct``: VmRSS from warm-up (after its first finished calibration) to its end;
    ``anon_growth_pct``: the same for RssAnon alone (its own heap, without mapped shared memory);
    ``after_flood2_growth_pct``: VmRSS from just after its 2nd flood to its end. A leak keeps
    growing after the 2nd flood; an allocator high-water mark or a bounded mapping does not.
    """
    start, end, floods = r.get("start") or {}, r.get("end") or {}, r.get("floods") or []
    r["growth_pct"] = _growth_pct(r.get("start_kb"), r.get("end_kb"))
    r["anon_growth_pct"] = _growth_pct(start.get("anon"), end.get("anon"))
    r["after_flood2_growth_pct"] = _growth_pct(floods[1]["rss"], r.get("end_kb")) if len(floods) >= 2 else None
    r["after_flood2_anon_growth_pct"] = _growth_pct(floods[1]["anon"], end.get("anon")) if len(floods) >= 2 else None


def rss_summary(procs: list[dict]) -> dict:
    """The worst of each growth figure over the processes, and the process with the most floods."""
    def worst(key):
        vals = [p[key] for p in procs if p.get(key) is not None]
        return max(vals) if vals else None

    most = max(procs, key=lambda p: (len(p.get("floods") or []), p.get("calibrations", 0)), default=None)
    return {
        "worst_growth_pct": worst("growth_pct"),
        "worst_anon_growth_pct": worst("anon_growth_pct"),
        "worst_after_flood2_growth_pct": worst("after_flood2_growth_pct"),
        "worst_after_flood2_anon_growth_pct": worst("after_flood2_anon_growth_pct"),
        "no_flood_worst_growth_pct": max((p["growth_pct"] for p in procs if not p.get("floods") and p.get("growth_pct") is not None), default=None),
        "most_floods": None if most is None else {
            "pid": most["pid"], "calibrations": most.get("calibrations"), "start": most.get("start"), "end": most.get("end"),
            "after_each_flood": most.get("floods"), "growth_pct": most.get("growth_pct"),
            "after_flood2_growth_pct": most.get("after_flood2_growth_pct"), "anon_growth_pct": most.get("anon_growth_pct")},
    }
