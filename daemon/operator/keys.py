"""A station's zenoh credentials: zenoh's own user-password authentication plus its access control.

``generate(keydir, station)`` writes three files in zenoh's own formats (docs/service.md, "Security")
and the bridge key:

| file | mode | who reads it | what |
|---|---|---|---|
| ``zenoh.json5`` | 0600 root | the daemon (systemd ``LoadCredential=``) | its zenoh config: listens on loopback, usrpwd with the dictionary, ACL default deny |
| ``zenoh-users`` | 0600 root | the daemon (``LoadCredential=``) | the dictionary: ``user:password`` per line |
| ``client.json5`` | 0640 root:<xr group> | XR apps, the operator CLI | client mode, the daemon's endpoint, the ``xr`` user's password |
| ``bridge.key`` | 0600 root | the daemon (``LoadCredential=``, a keyed ``[device] url``) and a bridge on another machine (copied there) | 32 random bytes as 64 hex digits: the keyed link's station key (docs/protocol.md) |

Trusted: whoever can read ``client.json5`` (root and the XR group) may feed ``xr/hmd`` and
``xr/fingertip``, send ``cmd/*`` and read ``base_pose``, ``status``, ``stylus``, ``alive``; only the
daemon publishes those. A peer without the password cannot open a zenoh session with the daemon at
all. The dictionary path in ``zenoh.json5`` is relative: ``build_config`` resolves it against the
config file's folder, so the pair works in /etc (checks) and in the service's credentials folder.
"""
from __future__ import annotations

import grp
import json
import os
import secrets
from pathlib import Path

from hapticalign.drivers.link_auth import KEY_SIZE, format_key
from hapticalign.errors import ConfigError

DAEMON_USER = "hapticalign-daemon"
XR_USER = "xr"
DEFAULT_PORT = 7447
DEFAULT_GROUP = "hapticalign-xr"
KEYS_ROOT = Path("/etc/hapticalign/keys")   # <root>/<station>/: what `make install` and the operator CLI use
ZENOH_FILES = ("zenoh.json5", "zenoh-users", "client.json5")
BRIDGE_KEY = "bridge.key"
FILES = (*ZENOH_FILES, BRIDGE_KEY)


def acl(prefix: str) -> dict:
    """zenoh access control for the daemon's session: only the ``xr`` user, only these keys."""
    xr_in = [f"{prefix}/xr/hmd", f"{prefix}/xr/fingertip"]
    out = [f"{prefix}/base_pose", f"{prefix}/status", f"{prefix}/stylus", f"{prefix}/alive"]
    cmd = [f"{prefix}/cmd/*"]
    rules = [
        # The XR app's two input streams; the daemon declares its subscriptions so puts are routed to it.
        {"id": "xr-in", "permission": "allow", "flows": ["ingress"], "messages": ["put"], "key_exprs": xr_in},
        {"id": "xr-in-declare", "permission": "allow", "flows": ["egress"], "messages": ["declare_subscriber"],
         "key_exprs": xr_in},
        # Reading the outputs. No ingress put on them: a peer cannot forge a base pose or stylus stream.
        {"id": "read-out", "permission": "allow", "flows": ["ingress"],
         "messages": ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"], "key_exprs": out},
        {"id": "out", "permission": "allow", "flows": ["egress"],
         "messages": ["put", "reply", "declare_queryable", "liveliness_token"], "key_exprs": out},
        # Session commands: a query in, the daemon's reply out.
        {"id": "cmd-in", "permission": "allow", "flows": ["ingress"], "messages": ["query"], "key_exprs": cmd},
        {"id": "cmd-out", "permission": "allow", "flows": ["egress"], "messages": ["reply", "declare_queryable"],
         "key_exprs": cmd},
    ]
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": [{"id": "xr", "usernames": [XR_USER]}],
            "policies": [{"subjects": ["xr"], "rules": [r["id"] for r in rules]}]}


def daemon_config(station: str, port: int, daemon_password: str) -> dict:
    return {
        "mode": "peer",
        "listen": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "shared_memory": {"enabled": False},
            "auth": {"usrpwd": {"user": DAEMON_USER, "password": daemon_password, "dictionary_file": "zenoh-users"}},
        },
        "access_control": acl(f"hapticalign/{station}"),
    }


def client_config(port: int, xr_password: str) -> dict:
    # client mode: it listens on nothing, so no unauthenticated peer can reach it except through the daemon
    return {
        "mode": "client",
        "connect": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"shared_memory": {"enabled": False},
                      "auth": {"usrpwd": {"user": XR_USER, "password": xr_password}}},
    }


def _header(station: str, what: str) -> str:
    return (f"// hapticalign station {station!r}: {what}\n"
            f"// Written by `hapticalign keys --station {station}`; zenoh's own JSON5 config format.\n")


def _write(path: Path, text: str, mode: int, gid: int | None) -> None:
    tmp = path.with_name(path.name + ".new")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    try:
        os.fchmod(fd, mode)   # the umask does not widen or narrow it
        if gid is not None:
            os.fchown(fd, -1, gid)
        os.write(fd, text.encode())
    finally:
        os.close(fd)
    os.replace(tmp, path)


def resolve_group(name: str | None) -> int | None:
    """The gid of ``name``; None for None. ConfigError when there is no such group."""
    if name is None:
        return None
    try:
        return grp.getgrnam(name).gr_gid
    except KeyError:
        raise ConfigError(f"keys: group {name!r} does not exist (create it: groupadd --system {name}, "
                          "or systemd-sysusers systemd/hapticalign.sysusers)") from None


def generate(keydir: str | os.PathLike, station: str, *, port: int = DEFAULT_PORT, group: str | None = None,
             force: bool = False) -> dict[str, Path]:
    """Write the station's credentials into ``keydir`` (made 0750, group ``group``); the paths by name.

    Existing credentials are kept unless ``force`` (a re-install must not lock the XR apps out, nor
    a bridge on another machine). The zenoh files go together; the bridge key on its own, so a
    station keyed before bridge keys existed gets one without new zenoh passwords.
    """
    if not station or any(c in station for c in "/*$?# "):
        raise ConfigError(f"station: {station!r} is not a single zenoh key chunk")
    if not 0 < port < 65536:
        raise ConfigError(f"keys: port {port} is impossible")
    d = Path(keydir)
    paths = {name: d / name for name in FILES}
    write_zenoh = force or not all(paths[name].exists() for name in ZENOH_FILES)
    write_bridge = force or not paths[BRIDGE_KEY].exists()
    if not (write_zenoh or write_bridge):
        return paths
    gid = resolve_group(group)
    d.mkdir(parents=True, exist_ok=True)
    os.chmod(d, 0o750)
    if gid is not None:
        os.chown(d, -1, gid)
    if write_zenoh:
        daemon_pw, xr_pw = secrets.token_urlsafe(32), secrets.token_urlsafe(32)
        _write(paths["zenoh-users"], f"{XR_USER}:{xr_pw}\n", 0o600, None)
        _write(paths["zenoh.json5"], _header(station, "the daemon's zenoh config (secret: the service only)")
               + json.dumps(daemon_config(station, port, daemon_pw), indent=2) + "\n", 0o600, None)
        _write(paths["client.json5"], _header(station, "XR apps' and operators' zenoh config (the XR group)")
               + json.dumps(client_config(port, xr_pw), indent=2) + "\n", 0o640, gid)
    if write_bridge:
        _write(paths[BRIDGE_KEY], format_key(secrets.token_bytes(KEY_SIZE)), 0o600, None)
    return paths
