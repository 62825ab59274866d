"""A daemon without zenoh credentials does not start unless told to (``--insecure``).

Without a zenoh config that authenticates peers (user-password with a dictionary, or mutual TLS;
``zenoh_config.security``), every local process of any uid can open a session with the daemon,
send ``cmd/start|cancel|reset`` and feed ``xr/hmd`` / ``xr/fingertip`` into a calibration. A loud
warning is not a lock, so such a daemon refuses to start, the way Redis's protected mode refuses
outside clients until it is configured; ``--insecure`` (``zenoh.insecure``) is the developer's
explicit "this machine is mine" (the demo passes it for its private loopback daemon).

Chosen over a per-start token that clients would attach: zenoh's own authentication already exists
and every XR app (Unity, C, the browser through the gateway) speaks it with no code of ours, while a
token of ours would have to ride on every XR sample, be read by apps from a file only the daemon's
user may read, and tell apart several daemons of one station on one machine (the tests run many).
"""
from __future__ import annotations

from hapticalign.errors import ConfigError
from hapticalign.zenoh_config import build_config, security


def refusal(station: str) -> str:
    """What a daemon without credentials says instead of starting: why, and the two ways on."""
    return (f"zenoh: no credentials configured, so any local process could command station {station} and feed its "
            f"XR streams; refusing to start. Give the station's keys: --zenoh-config "
            f"/etc/hapticalign/keys/{station}/zenoh.json5 (`sudo hapticalign keys --station {station}` writes them; "
            f"`make install` does it for you), or pass --insecure to run unauthenticated on a machine only you use "
            f"(development; `hapticalign demo` does this for its own private daemon)")


def refuse_unauthenticated(cfg) -> None:
    """ConfigError (exit 2, before anything starts) when ``cfg`` admits unauthenticated peers and
    ``zenoh.insecure`` is off. The zenoh config is built exactly as the daemon will build it."""
    if cfg.zenoh.insecure:
        return
    conf = build_config(cfg.zenoh.config_file or None, cfg.zenoh.connect, cfg.zenoh.listen, cfg.zenoh.mode,
                        shared_memory=False)
    if not security(conf)["authenticated"]:
        raise ConfigError(refusal(cfg.station))
