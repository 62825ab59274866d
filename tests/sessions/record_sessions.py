"""Record the golden sessions: the unmodified daemon against the simulated scene, in real time.

    .venv/bin/python tests/sessions/record_sessions.py [NAME ...]      # (re)records the .mcap files
    .venv/bin/hapticalign replay --regenerate tests/sessions            # rebuilds the .expected.json

Like gpsd's checked-in logs, the recordings are made once and kept: re-recording changes the
world (real-time jitter), so do it only when the recording format itself changes, then
regenerate the expected outputs and review the diff. Each session is the daemon's own MCAP file,
written while ``hapticalign.sim_devices.scene.Scene`` (simulated Touch on a pty + simulated
headset on zenoh, one seeded Scenario) plays the user's presses, with the daemon's default
configuration. The Touch runs at 200 Hz instead of 1 kHz so each file stays well under 1 MB.
"""
from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
import uuid
from pathlib import Path

HERE = Path(__file__).resolve().parent
TOUCH_RATE_HZ = 200.0
MOVE_S = (0.5, 0.8)


def scenarios() -> dict:
    """Session name -> (Scenario kwargs, what it covers)."""
    from hapticalign.sim_devices.physical import NoiseProfile

    low = NoiseProfile.low()
    return {
        "clean": (dict(seed=11, n_presses=8, noise=low), "a clean calibration: 8 good presses"),
        "moving": (dict(seed=12, n_presses=8, noise=low, moving_press_indices=(2, 5)), "two presses made while moving the stylus"),
        "untracked": (dict(seed=13, n_presses=8, noise=low, untracked_press_indices=(3,)), "the hand is occluded at one press"),
        "gross": (dict(seed=14, n_presses=9, noise=NoiseProfile.default(), gross_press_indices=(1, 6)), "gross hand-tracking errors at two presses"),
        "too_few": (dict(seed=15, n_presses=5, noise=low), "only 5 presses: no estimate, finishing refused"),
        "clustered": (dict(seed=18, n_presses=9, noise=low, cluster_radius_m=0.07, min_separation_m=0.0), "presses clustered within 7 cm: too_close rejections, a poorly spread fit"),
    }


def record(name: str, kwargs: dict, out_dir: Path) -> Path:
    import zenoh

    from hapticalign.daemon.wire.config import load_config
    from hapticalign.daemon.service.daemon import Daemon
    from hapticalign.zenoh_config import build_config, loopback_endpoint
    from hapticalign.sim_devices.physical import Scenario
    from hapticalign.sim_devices.scene import Scene

    sc = Scenario(move_s=MOVE_S, **kwargs)
    with tempfile.TemporaryDirectory() as tmp:
        ep, link = loopback_endpoint(), str(Path(tmp) / "touch")
        cfg = load_config(environ={}, flags={"station": "golden" + uuid.uuid4().hex[:6], "device": {"url": link},
                                             "zenoh": {"listen": [ep]}, "recording": {"dir": str(Path(tmp) / "records")}})
        daemon = Daemon(cfg).start()
        xr = zenoh.open(build_config(connect=[ep]))
        scene = Scene(sc, xr, prefix=cfg.prefix, link=link, publish_truth=True, touch_rate_hz=TOUCH_RATE_HZ).start()
        try:
            end = time.monotonic() + 5
            while not (daemon.status()["device"]["connected"] and daemon.device.stylus_states > 10) and time.monotonic() < end:
                time.sleep(0.02)
            time.sleep(1.0)  # a second of pre-roll: clocks settle before the first press
            scene.release()
            end = time.monotonic() + sc.duration_s + 5
            while time.monotonic() < end and not scene.finished(1.0):
                time.sleep(0.05)
        finally:
            scene.stop()
            xr.close()
            daemon.stop()
        files = sorted((Path(tmp) / "records").glob("*.mcap"))
        if len(files) != 1:
            raise SystemExit(f"{name}: expected one session file, the daemon wrote {len(files)}")
        dest = out_dir / f"{name}.mcap"
        shutil.copyfile(files[0], dest)
    return dest


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("names", nargs="*", help="sessions to record (default: all)")
    p.add_argument("--out", default=str(HERE), help="directory (default: tests/sessions)")
    args = p.parse_args(argv)
    table = scenarios()
    names = args.names or list(table)
    unknown = [n for n in names if n not in table]
    if unknown:
        p.error(f"unknown session(s) {unknown}; known: {', '.join(table)}")
    for name in names:
        path = record(name, table[name][0], Path(args.out))
        print(f"{path}: {path.stat().st_size / 1024:.0f} KiB ({table[name][1]})", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
