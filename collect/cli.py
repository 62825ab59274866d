"""``hapticalign collect``: record a training collection from the live station, or write simulated ones."""
from __future__ import annotations

import logging
import signal
import sys
import time
from pathlib import Path

from hapticalign.errors import ConfigError
from hapticalign.threads import SignalEvent


# --- `hapticalign collect` -----------------------------------------------------------------------


def add_arguments(parser) -> None:
    parser.add_argument("--config", metavar="FILE", help="the daemon's TOML configuration (device, zenoh, xr sections)")
    parser.add_argument("--device", metavar="URL", help="stylus device URL (device.url)")
    parser.add_argument("--station", metavar="S", help="station name: keys hapticalign/<S>/...")
    parser.add_argument("--connect", metavar="E", action="append", help="zenoh endpoint to connect to (repeatable)")
    parser.add_argument("--listen", metavar="E", action="append", help="zenoh endpoint to listen on (repeatable)")
    parser.add_argument("--convention", choices=("openxr", "unity", "internal"), help="world convention on zenoh")
    parser.add_argument("--out", metavar="PATH", default=None,
                        help="the recording (.mcap) or, with --simulate, a directory (default: records/collect-<time>.mcap)")
    parser.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds (default: at SIGTERM/SIGINT)")
    parser.add_argument("--simulate", type=int, default=None, metavar="N", help="write N simulated collection recordings instead")
    parser.add_argument("--seed", type=int, default=0, help="--simulate: seed (as `dataset build --seed`)")
    parser.add_argument("--profile", choices=("desk", "paper"), default="desk", help="--simulate: placement profile")


def run(args) -> int:
    from hapticalign.collect.live import Collector
    from hapticalign.collect.simulated import simulate_recordings
    from hapticalign.daemon.wire.config import load_config

    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    if args.simulate is not None:
        if args.simulate < 1:
            raise ConfigError(f"--simulate: {args.simulate} recordings is impossible; give at least 1")
        paths = simulate_recordings(args.out or "records", args.simulate, seed=args.seed,
                                    duration_s=args.duration or 60.0, profile=args.profile)
        for p in paths:
            print(p)
        return 0
    flags: dict = {}
    for section, key, value in (("device", "url", args.device), ("zenoh", "connect", args.connect),
                                ("zenoh", "listen", args.listen), ("xr", "world_convention", args.convention)):
        if value is not None:
            flags.setdefault(section, {})[key] = value
    if args.station:
        flags["station"] = args.station
    cfg = load_config(args.config, flags=flags)
    path = Path(args.out or Path(cfg.recording.dir) / f"collect-{cfg.station}-{time.strftime('%Y%m%dT%H%M%S')}.mcap")
    stop = SignalEvent()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    signal.signal(signal.SIGINT, lambda *a: stop.set())
    col = Collector(cfg, path).start()
    deadline = None if args.duration is None else time.monotonic() + args.duration
    try:
        while not stop.wait(0.5):
            if deadline is not None and time.monotonic() >= deadline:
                break
    finally:
        col.stop()
    print(f"{path}: {col.counts}" + (f"; last error: {col.last_error}" if col.last_error else ""))
    return 0
