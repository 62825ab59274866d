"""``hapticalign gateway ws``: the WebSocket gateway as its own process, beside the daemon.

It reads the station's TOML (the daemon's file: ``station``, ``[zenoh]``, ``xr.world_convention``,
``xr.max_payload_bytes`` and its own ``[gateway]`` section) and joins the daemon's zenoh network:
it connects to ``zenoh.connect``, or else to the endpoints the daemon listens on (``zenoh.listen``).
On start it prints one JSON line ``{"event": "ready", "url": ...}`` to stdout.
"""
from __future__ import annotations

import asyncio
import json
import logging
import signal
import sys


def add_arguments(parser) -> None:
    parser.add_argument("--config", metavar="FILE", help="the station's TOML (default $HAPTICALIGN_CONFIG or /etc/hapticalign/hapticalign.toml)")
    parser.add_argument("--station", metavar="S", help="station name (station)")
    parser.add_argument("--listen", metavar="HOST:PORT", help="WebSocket address (gateway.listen; default 127.0.0.1:8780; port 0: any free)")
    parser.add_argument("--token-file", metavar="FILE", help="file whose first line is the token clients must send (gateway.token_file)")
    parser.add_argument("--connect", metavar="E", action="append", help="zenoh endpoint of the daemon (repeatable; zenoh.connect)")
    parser.add_argument("--zenoh-config", metavar="FILE", help="zenoh's own JSON5 config file (zenoh.config_file)")
    parser.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))


def zenoh_config(cfg):
    """The gateway's zenoh config from the station's settings, through the project's one builder."""
    from hapticalign.daemon.zenoh_config import build_config

    connect = cfg.zenoh.connect or [e for e in cfg.zenoh.listen if not e.endswith(":0")]
    # never the daemon's own listen endpoints: a second listener on them would fail
    return build_config(cfg.zenoh.config_file or None, connect, (), cfg.zenoh.mode, shared_memory=False)


def run(args) -> int:
    import zenoh

    from hapticalign.daemon.config import load_config
    from hapticalign.errors import ConfigError
    from hapticalign.gateway.server import Gateway, check_exposure, resolve_token, split_listen

    logging.basicConfig(level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    flags: dict = {}
    if args.station:
        flags["station"] = args.station
    if args.listen:
        flags.setdefault("gateway", {})["listen"] = args.listen
    if args.token_file:
        flags.setdefault("gateway", {})["token_file"] = args.token_file
    if args.connect:
        flags.setdefault("zenoh", {})["connect"] = args.connect
    if args.zenoh_config:
        flags.setdefault("zenoh", {})["config_file"] = args.zenoh_config
    cfg = load_config(args.config, flags=flags)
    host, port = split_listen(cfg.gateway.listen)
    token = resolve_token(cfg.gateway)
    check_exposure(host, token)
    try:
        session = zenoh.open(zenoh_config(cfg))
    except Exception as exc:
        raise ConfigError(f"zenoh: cannot open a session with this configuration: {exc}") from None

    def ready(gw) -> None:
        h = f"[{host}]" if ":" in host else host
        print(json.dumps({"event": "ready", "url": f"ws://{h}:{gw.bound_port}/", "port": gw.bound_port,
                          "prefix": gw.prefix, "token_required": bool(token)}), flush=True)

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        gw = Gateway(cfg, session, host=host, port=port, token=token)
        await gw.serve(stop, on_ready=ready)
        logging.getLogger("hapticalign.gateway").info("gateway: stopped; %s", dict(gw.stats))

    try:
        asyncio.run(main())
    except OSError as exc:
        raise ConfigError(f"gateway.listen: cannot listen on {cfg.gateway.listen}: {exc.strerror or exc}") from None
    finally:
        session.close()
    return 0
