"""``hapticalign gateway ws``: the WebSocket gateway as its own process, beside the daemon.

It reads the station's TOML (the daemon's file: ``station``, ``xr.world_convention``,
``xr.max_payload_bytes`` and its own ``[gateway]`` section) and joins the daemon's zenoh network
as an XR app does (docs/clients.md), with the station's client credentials found as the operator's
commands find them (``--zenoh-config FILE``, else ``/etc/hapticalign/keys/<station>/client.json5``
when readable: hapticalign.daemon.operator.station_link). Without credentials (a developer's daemon without
authentication) it connects to ``zenoh.connect``, or else to where the daemon listens
(``zenoh.listen``); never the daemon's own zenoh config file, whose listen endpoints are the
daemon's. It prints one JSON line ``{"event": "ready", "url": ...}`` to stdout only once it has
reached the daemon (its liveliness token ``<prefix>/alive``), and says on stderr every few seconds
why it is still waiting (hapticalign.daemon.operator.reach); once serving, it tells every connected app
when the daemon goes and comes back (``{"op": "daemon", ...}``, gateway/server.py).
"""
from __future__ import annotations

import asyncio
import json
import logging
import signal
import sys
import time

ZENOH_WAIT_S = 30.0      # how long the gateway waits for the daemon's zenoh at start
SAY_WAITING_EVERY_S = 5.0   # while the daemon is not up: one line on stderr saying why, this often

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
    """(zenoh config, the credentials it uses: hapticalign.daemon.operator.reach.Credentials) for the gateway,
    through the project's one builder."""
    from types import SimpleNamespace

    from hapticalign.daemon.operator.station_link import credentials
    from hapticalign.zenoh_config import build_config

    cred = credentials(SimpleNamespace(zenoh_config=zenoh_config_file, station=cfg.station))
    if cred.path is not None:
        return build_config(cred.path, connect, shared_memory=False), cred
    connect = list(connect) or cfg.zenoh.connect or [e for e in cfg.zenoh.listen if not e.endswith(":0")]
    # never the daemon's own listen endpoints as ours: a second listener on them would fail
    return build_config(None, connect, (), cfg.zenoh.mode, shared_memory=False), cred


def wait_for_daemon(session, station: str, endpoints: list, cred, log) -> None:
    """Return once the daemon of ``station`` holds its liveliness token; meanwhile say why not."""
    from hapticalign.daemon.operator import reach

    # the reason is looked at every second and said at once when it changes (the daemon came up,
    # but does not answer a session without its keys), and again every SAY_WAITING_EVERY_S
    said, said_at, looked_at = None, 0.0, time.monotonic()
    while not reach.station_alive(session, station, 1.0):
        now = time.monotonic()
        if now - looked_at >= 1.0:
            looked_at = now
            why = reach.waiting_for(station, endpoints, cred)
            if why != said or now - said_at >= SAY_WAITING_EVERY_S:
                log.warning("gateway: not ready: %s", why)
                said, said_at = why, now
        time.sleep(0.2)


def run(args) -> int:
    import zenoh

    from hapticalign.daemon.wire.config import load_config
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
    from hapticalign.daemon.operator import reach
    from hapticalign.zenoh_config import connect_endpoints

    conf, cred = zenoh_config(cfg, args.zenoh_config, args.connect or ())
    endpoints = connect_endpoints(conf)
    log = logging.getLogger("hapticalign.gateway")
    deadline = time.monotonic() + ZENOH_WAIT_S
    while True:
        try:
            session = zenoh.open(conf)
            break
        except Exception as exc:
            # a client session needs the daemon up: wait for it as a unit started beside it must
            why = reach.cannot_open(cfg.station, endpoints, cred, exc)
            if time.monotonic() > deadline:
                raise ConfigError(f"zenoh: gave up after {ZENOH_WAIT_S:g} s: {why}") from None
            log.warning("gateway: not ready: %s; retrying", why)
            time.sleep(1.0)
    log.info("gateway: zenoh with %s", cred.describe())
    try:
        wait_for_daemon(session, cfg.station, endpoints, cred, log)
    except KeyboardInterrupt:
        session.close()
        return 130
    log.info("gateway: the daemon of station %s is up", cfg.station)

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
        served = ", ".join(f"{k} {v}" for k, v in sorted(gw.stats.items())) or "nothing served"
        logging.getLogger("hapticalign.gateway").info("gateway: stopped; %s", served)

    try:
        asyncio.run(main())
    except OSError as exc:
        raise ConfigError(f"gateway.listen: cannot listen on {cfg.gateway.listen}: {exc.strerror or exc}") from None
    finally:
        session.close()
    return 0
