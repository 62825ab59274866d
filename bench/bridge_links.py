"""``hapticalign bench drivers``, the bridge's links: the OpenHaptics bridge (built here against
the HD stub) serving the same resting stylus over its Unix socket, over TCP on loopback and over
the keyed TCP link, one after another in the same run, each read by the daemon's DeviceReader.

Per link: frames read, frames lost (sequence gaps seen by the reader; the bridge's own ring
drops, counted by the bridge, shown apart), write -> state p50/p99/max (the bridge's
``--write-log``: monotonic ns just after each frame's send, against the state's host time; one
clock) and sample -> state p99 (the servo tick's CLOCK_MONOTONIC stamp, so the ring hand-off and
the bridge's 0.2 ms idle sleep are in it). Needs a C compiler and make and the bridge's sources
(a checkout: they are not in the wheel); otherwise the part says why it did not run.
"""
from __future__ import annotations

import importlib.resources
import os
import re
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from hapticalign.bench.write_log import StateLog, pct, write_to_state_ms
from hapticalign.drivers.reader import DeviceReader
from hapticalign.zenoh_config import free_tcp_port

LINKS = ("unix", "tcp", "keyed")
# a stylus resting at (10, 20, -30) mm, identity orientation, both angle groups (96-byte frames)
_REST = "1 0 0 0 0 1 0 0 0 0 1 0 10 20 -30 1 0.1 0.2 0.3 -0.4 0.5 0.6 0 0"


def bridge_sources() -> Path | None:
    """drivers/bridge in this installation, or None (a wheel has no C sources)."""
    folder = Path(str(importlib.resources.files("hapticalign.drivers").joinpath("bridge")))
    return folder if (folder / "Makefile").is_file() else None


def build_stub_bridge(build: Path) -> tuple[Path | None, str]:
    """(the stub bridge's path, "") or (None, why it could not be built)."""
    src = bridge_sources()
    if src is None:
        return None, "the bridge's C sources are not installed (run from a checkout)"
    missing = [t for t in ("cc", "make") if shutil.which(t) is None]
    if missing:
        return None, f"not installed: {', '.join(missing)}"
    r = subprocess.run(["make", "-s", "-C", str(src), "stub-bridge", f"BUILD={build}"], capture_output=True, text=True,
                       timeout=300)
    if r.returncode != 0:
        return None, f"make stub-bridge failed: {(r.stdout + r.stderr).strip()[-500:]}"
    return build / "hapticalign_bridge_stub", ""


def _one_link(bridge: Path, tmp: Path, link: str, seconds: float) -> dict:
    traj = tmp / "rest.txt"
    traj.write_text(f"s {time.monotonic_ns()} {_REST}\n")
    log = tmp / f"{link}-writes.bin"
    args = ["--write-log", str(log)]
    if link == "unix":
        sock = tmp / "touch.sock"
        args += ["--listen", str(sock)]
        url = f"unix://{sock}"
    else:
        port = free_tcp_port()
        args += ["--tcp", f"127.0.0.1:{port}"]
        url = f"socket://127.0.0.1:{port}"
        if link == "keyed":
            key = tmp / "bridge.key"
            key.write_text(os.urandom(32).hex() + "\n")
            os.chmod(key, 0o600)
            args += ["--key", str(key)]
            url = f"keyed://127.0.0.1:{port}?key={key}"
    n_max = int(seconds * 1000 * 1.2) + 2000
    states = StateLog(n_max)

    proc = subprocess.Popen([str(bridge), *args], env={**os.environ, "HDSTUB_TRAJECTORY": str(traj)},
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        reader = DeviceReader(url, stall_s=5.0, ring_seconds=0, reconnect_backoff=(0.05, 0.2))
        reader.add_listener(states)
        reader.start()
        try:
            if not reader.wait_connected(10.0):
                raise RuntimeError(f"{link}: could not open {url}: {reader.stats()['last_error']}")
            time.sleep(0.5)   # past the connection's first burst
            s0 = reader.stats()
            states.recording.set()
            t0 = time.monotonic()
            time.sleep(seconds)
            elapsed = time.monotonic() - t0
            states.recording.clear()
            s1 = reader.stats()
        finally:
            reader.stop()
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=30)
    m = re.search(r"(\d+) frames made, (\d+) dropped \(ring full\)", err)
    writes = np.fromfile(log, dtype="<i8").reshape(-1, 3) if log.exists() else np.zeros((0, 3), dtype=np.int64)
    seqs, hosts, devs = states.kept()
    wr_ms = write_to_state_ms(seqs, hosts, writes)
    return {
        "url": url.split("?")[0],
        "seconds": round(elapsed, 3),
        "frames": s1["frames"] - s0["frames"],
        "rate_hz": round((s1["frames"] - s0["frames"]) / elapsed, 1),
        "lost_frames": s1["lost_frames"] - s0["lost_frames"],
        "gaps": s1["gaps"] - s0["gaps"],
        "forged_frames": s1["forged_frames"] - s0["forged_frames"],
        "bridge_ring_drops": int(m.group(2)) if m else None,
        "write_to_state_ms_p50": pct(wr_ms, 50),
        "write_to_state_ms_p99": pct(wr_ms, 99),
        "write_to_state_ms_max": pct(wr_ms, 100),
        "sample_to_state_ms_p99": pct((hosts - devs) / 1e6, 99),
    }


def bench_bridge_links(seconds: float) -> dict:
    """{link: figures} for LINKS, or {"skipped": why}."""
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        bridge, why = build_stub_bridge(tmp / "build")
        if bridge is None:
            return {"skipped": why}
        out = {link: _one_link(bridge, tmp, link, seconds) for link in LINKS}
    out["load_average_1min"] = round(os.getloadavg()[0], 2)
    return out
