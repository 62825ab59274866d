"""The one zenoh.Config builder every hapticalign process uses (daemon, simulated headset, bench, tests).

The ecosystem's way: a zenoh config file (``zenoh.Config.from_file``, zenoh's own JSON5 format)
when given, then ``--connect`` / ``--listen`` overrides. Without a file the session is a peer that
listens on loopback only (``tcp/127.0.0.1:0``), never on every interface, and multicast scouting
is off so that concurrent processes and tests on one machine only meet when told to connect.
With a file, the file decides everything except the endpoints given as overrides.
"""
from __future__ import annotations

import json
import logging
import re
import socket
from pathlib import Path
from typing import Iterable

from hapticalign.errors import ConfigError

LOOPBACK_LISTEN = "tcp/127.0.0.1:0"
# zenoh's errors end with where in its Rust source they were raised: for a developer, not a user.
_RUST_SOURCE = re.compile(r"\s*\bat\s+\S+\.rs:\d+\.?")


def zenoh_words(exc: BaseException) -> str:
    """zenoh's error text without Rust source locations (those go to the debug log)."""
    text = str(exc)
    logging.getLogger("hapticalign.zenoh").debug("zenoh said: %s", text)
    return _RUST_SOURCE.sub("", text).strip() or type(exc).__name__
MODES = ("peer", "client", "router")


def build_config(config_file: str | Path | None = None, connect: Iterable[str] = (), listen: Iterable[str] = (), mode: str = "peer",
                 shared_memory: bool = True):
    """A zenoh.Config: the file (if any) + endpoint overrides; loopback-only, no multicast scouting by default.

    ``mode`` and ``shared_memory`` apply only without a file (the file's own settings win).
    ``shared_memory=False`` turns zenoh's SHM transport off: payloads from processes on this host
    then arrive as copies over the socket instead of through a mapping of the sender's SHM pool
    (16 MiB by default, used for every message over 3 KiB), which would otherwise count in this
    process's RSS for as long as the sender lives. Errors are ConfigError.
    """
    import zenoh

    connect, listen = [str(e) for e in connect], [str(e) for e in listen]
    if config_file:
        path = Path(config_file)
        if not path.is_file():
            raise ConfigError(f"zenoh.config_file: {path} not found")
        try:
            conf = zenoh.Config.from_file(str(path))
        except Exception as exc:  # zenoh raises its own ZError / ValueError text
            raise ConfigError(f"zenoh.config_file: {path}: {zenoh_words(exc)}") from None
        _resolve_dictionary(conf, path)
    else:
        if mode not in MODES:
            raise ConfigError(f"zenoh.mode: {mode!r} is not one of {', '.join(MODES)}")
        conf = zenoh.Config()
        _insert(conf, "mode", mode, "zenoh.mode")
        _insert(conf, "scouting/multicast/enabled", False, "zenoh scouting")
        if not shared_memory:
            _insert(conf, "transport/shared_memory/enabled", False, "zenoh shared memory")
        if not listen and mode != "client":
            listen = [LOOPBACK_LISTEN]
    if connect:
        _insert(conf, "connect/endpoints", connect, "zenoh.connect")
    if listen:
        _insert(conf, "listen/endpoints", listen, "zenoh.listen")
    return conf


def _resolve_dictionary(conf, path: Path) -> None:
    """A relative ``transport.auth.usrpwd.dictionary_file`` is taken beside the config file (zenoh
    would take it from the working directory), so a station's key pair works wherever it lies:
    /etc/hapticalign/keys/<station>/ or the service's credentials folder."""
    key = "transport/auth/usrpwd/dictionary_file"
    value = _get(conf, key)
    if isinstance(value, str) and value and not Path(value).is_absolute():
        full = (path.parent / value).resolve()
        if not full.is_file():
            raise ConfigError(f"zenoh.config_file: {path}: dictionary_file {value!r}: {full} not found")
        _insert(conf, key, str(full), "zenoh dictionary_file")


def _get(conf, key: str):
    try:
        return json.loads(conf.get_json(key))
    except Exception:
        return None


def connect_endpoints(conf) -> list[str]:
    """The endpoints a session with ``conf`` connects to (a list of strings; empty when none)."""
    value = _get(conf, "connect/endpoints")
    if isinstance(value, dict):   # zenoh also takes {"router": [...], "peer": [...]} per mode
        value = [e for eps in value.values() for e in (eps or [])]
    return [str(e) for e in value] if isinstance(value, list) else []


def security(conf) -> dict:
    """How a session with ``conf`` admits peers: ``authenticated`` (user-password with a dictionary,
    or mutual TLS), ``access_control`` (zenoh's ACL enabled) and ``how``."""
    usrpwd = bool(_get(conf, "transport/auth/usrpwd/dictionary_file"))
    mtls = _get(conf, "transport/link/tls/enable_mtls") is True
    acl = bool((_get(conf, "access_control") or {}).get("enabled"))
    how = [n for n, on in (("usrpwd", usrpwd), ("mtls", mtls)) if on]
    return {"authenticated": bool(how), "access_control": acl, "how": "+".join(how) or "none"}


UNAUTHENTICATED_WARNING = ("zenoh runs WITHOUT authentication: any local process can send commands and feed "
                           "streams (give the station's keys: --zenoh-config /etc/hapticalign/keys/<station>/zenoh.json5, "
                           "see `hapticalign keys`)")


def _insert(conf, key: str, value, name: str) -> None:
    try:
        conf.insert_json5(key, json.dumps(value))
    except Exception as exc:
        raise ConfigError(f"{name}: {value!r} rejected by zenoh: {zenoh_words(exc)}") from None


# Where listen ports for tests and benches are drawn: below the kernel's ephemeral range. A port
# that bind(0) reports free comes from that range, and any outgoing connection (every zenoh client
# of a test suite) may take it before the listener binds it; a port below the range is only ever
# taken by a listener.
_LISTEN_PORTS = (20000, 32767)
_handed_out: set[int] = set()


def _ephemeral_low() -> int:
    try:
        with open("/proc/sys/net/ipv4/ip_local_port_range") as f:
            return int(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A free TCP port on loopback for one zenoh peer of a test or a bench to listen on: drawn at
    random below the ephemeral range (no outgoing connection takes it meanwhile), bound once to
    check it is free, and never handed out twice by this process."""
    import random

    lo, hi = _LISTEN_PORTS[0], min(_LISTEN_PORTS[1], _ephemeral_low() - 1)
    rng = random.SystemRandom()
    for _ in range(200):
        port = rng.randint(lo, hi)
        if port in _handed_out:
            continue
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind((host, port))
            except OSError:
                continue
        _handed_out.add(port)
        return port
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:   # all tried were taken: the kernel's pick
        s.bind((host, 0))
        return s.getsockname()[1]


def loopback_endpoint(port: int | None = None) -> str:
    """``tcp/127.0.0.1:<port>`` (a free one when not given)."""
    return f"tcp/127.0.0.1:{free_tcp_port() if port is None else port}"
