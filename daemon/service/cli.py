"""``hapticalign daemon``: run one station's daemon until SIGTERM / SIGINT.

Flags override the configuration file and the environment (see hapticalign.daemon.wire.config).
At start, session files a killed daemon left cut short are repaired (hapticalign.recording.salvage);
the main thread then runs the systemd supervisor loop (readiness, watchdog, STATUS; a no-op
outside systemd) and SIGHUP reloads the safe settings (hapticalign.daemon.service.config_reload). On SIGTERM the
open session recording is finished (summary and index) before the process exits.
"""
from __future__ import annotations

import argparse
import logging
import signal
import sys

from hapticalign.daemon.wire.config import load_config, to_toml
from hapticalign.threads import SignalEvent


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE", help="TOML configuration (default $HAPTICALIGN_CONFIG or /etc/hapticalign/hapticalign.toml if present)")
    parser.add_argument("--device", metavar="URL", help="stylus device URL (device.url)")
    parser.add_argument("--station", metavar="S", help="station name: keys hapticalign/<S>/... (station)")
    parser.add_argument("--connect", metavar="E", action="append", help="zenoh endpoint to connect to (repeatable; zenoh.connect)")
    parser.add_argument("--listen", metavar="E", action="append", help="zenoh endpoint to listen on (repeatable; zenoh.listen)")
    parser.add_argument("--zenoh-config", metavar="FILE", help="zenoh's own JSON5 config file (zenoh.config_file)")
    parser.add_argument("--insecure", action="store_true",
                        help="start without zenoh credentials: any local process may command the station (zenoh.insecure; development only)")
    parser.add_argument("--record-dir", metavar="D", help="records directory (recording.dir)")
    parser.add_argument("--no-record", action="store_true", help="do not record sessions (recording.enabled = false)")
    parser.add_argument("--method", metavar="M", help="estimator: geometric, deterministic, network, ... (session.method)")
    parser.add_argument("--convention", metavar="C", choices=("openxr", "unity", "internal"), help="world convention on zenoh (xr.world_convention)")
    parser.add_argument("--print-config", action="store_true", help="print the effective configuration as TOML and exit")
    parser.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))


def flags_from_args(args) -> dict:
    flags: dict = {}

    def put(section, key, value):
        if value is not None:
            (flags.setdefault(section, {}) if section else flags)[key] = value

    put(None, "station", args.station)
    put("device", "url", args.device)
    put("zenoh", "connect", args.connect)
    put("zenoh", "listen", args.listen)
    put("zenoh", "config_file", args.zenoh_config)
    if args.insecure:
        put("zenoh", "insecure", True)
    put("recording", "dir", args.record_dir)
    if args.no_record:
        put("recording", "enabled", False)
    put("session", "method", args.method)
    put("xr", "world_convention", args.convention)
    return flags


def run(args) -> int:
    flags = flags_from_args(args)
    cfg = load_config(args.config, flags=flags)
    if args.print_config:
        sys.stdout.write(to_toml(cfg))
        return 0
    logging.basicConfig(level=getattr(logging, args.log_level), stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    from hapticalign.daemon.service.record_dir import check_writable
    from hapticalign.daemon.service.config_reload import reloader
    from hapticalign.daemon.service.zenoh_lock import refuse_unauthenticated
    from hapticalign.recording.salvage import SalvagingRecorder, repair_dir
    from hapticalign.daemon.service.daemon import Daemon
    from hapticalign.daemon.service.supervisor import Supervisor

    log = logging.getLogger("hapticalign.daemon")
    stop, hup = SignalEvent(), SignalEvent()

    def on_signal(signum, frame):
        (hup if signum == signal.SIGHUP else stop).set()

    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, on_signal)
    if cfg.recording.enabled:
        check_writable(cfg.recording.dir)   # refuse to start unrecorded (daemon/service/record_dir.py)
    refuse_unauthenticated(cfg)             # a bare daemon is locked (daemon/service/zenoh_lock.py)
    if cfg.recording.enabled:
        # Files a killed daemon left cut short: trimmed to whole records and finished, before anything new.
        for r in repair_dir(cfg.recording.dir):
            if r.get("action") != "complete":
                log.warning("session file %s: %s (%s)", r.get("path"), r.get("action"), r.get("detail"))
    daemon = Daemon(cfg, recorder_factory=SalvagingRecorder)
    daemon.start()
    try:
        supervisor = Supervisor(daemon, reload=reloader(cfg, lambda: load_config(args.config, flags=flags)))
        supervisor.run(stop, hup)
    finally:
        daemon.stop()
    return 0
