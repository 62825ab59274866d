"""``hapticalign gateway ws``: the WebSocket gateway as its own process, beside the daemon.

It reads the station's TOML (the daemon's file: ``station``, ``xr.world_convention``,
``xr.max_payload_bytes`` and its own ``[gateway]`` section) and joins the daemon's zenoh network
as an XR app does (docs/clients.md), with the station's client credentials found as the operator's
commands find them (``--zenoh-config FILE``, else ``/etc/hapticalign/keys/<station>/client.json5``
when readable: hapticalign.daemon.operator). Without credentials (a developer's daemon without
authentication) it connects to ``zenoh.connect``, or else to where the daemon listens
(``zenoh.listen``); never the daemon's own zenoh config file, whose listen endpoints are the
daemon's. On start it prints one JSON line ``{"event": "ready", "url": ...}`` to stdout.
"""
from __future__ import annotations

import asyncio
import json
import logging
import signal
import sys
import time

ZENOH_WAIT_S = 30.0      # how long the gateway waits for the daemon's zenoh at start

def add_arguments(parser) -> None:
    parser.add_argument("--config", metavar="FILE", help="the station's TOML (default $HAPTICALIGN_CONFIG or /etc/hapticalign/hapticalign.toml)")
    parser.add_argument("--station", metavar="S", help="station name (station)")
    parser.add_argument("--listen", metavar="HOST:PORT", help="WebSocket address (gateway.listen; default 127.0.0.1:8780; port 0: any free)")
    parser.add_argument("--token-file", metavar="FILE", help="file whose first line is the token clients must send (gateway.token_file)")
    parser.add_argument("--connect", metavar="E", action="append", help="zenoh endpoint of the daemon (repeatable)")
    parser.add_argument("--zenoh-config", metavar="FILE",
                        help="zenoh client config with the station's credentials (default /etc/hapticalign/keys/<station>/client.json5 if readable)")
    parser.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))


def zenoh_config(cfg, zenoh_config_file=None, connect=()):
    """(zenoh config, what it authenticates with) for the gateway, through the project's one builder."""
    from types import SimpleNamespace

    from hapticalign.daemon.operator import client_config_path
    from hapticalign.zenoh_config import build_config

    path = client_config_path(SimpleNamespace(zenoh_config=zenoh_config_file, station=cfg.station))
    if path is not None:
        return build_config(path, connect, shared_memory=False), f"credentials {path}"
    connect = list(connect) or cfg.zenoh.connect or [e for e in cfg.zenoh.listen if not e.endswith(":0")]
    # never the daemon's own listen endpoints as ours: a second listener on them would fail
    return build_config(None, connect, (), cfg.zenoh.mode, shared_memory=False), "no credentials"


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
    cfg = load_config(args.config, flags=flags)
    host, port = split_listen(cfg.gateway.listen)
    token = resolve_token(cfg.gateway)
    check_exposure(host, token)
    conf, how = zenoh_config(cfg, args.zenoh_config, args.connect or ())
    log = logging.getLogger("hapticalign.gateway")
    deadline = time.monotonic() + ZENOH_WAIT_S
    while True:
        try:
            session = zenoh.open(conf)
            break
        except Exception as exc:
            # a client session needs the daemon up: wait for it as a unit started beside it must
            if time.monotonic() > deadline:
                raise ConfigError(f"zenoh: cannot open a session with {how} within {ZENOH_WAIT_S:g} s: {exc}") from None
            log.info("gateway: zenoh not reachable yet (%s); retrying", str(exc).split("!")[0])
            time.sleep(1.0)
    log.info("gateway: zenoh with %s", how)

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
