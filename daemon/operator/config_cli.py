"""``hapticalign config check FILE``: validate a daemon configuration and print the effective one.

Effective = built-in defaults < FILE < ``HAPTICALIGN_*`` environment variables (the precedence of
``hapticalign daemon``, whose command-line flags would come last). An unknown key, a wrong type or
an impossible value is an error naming the key (exit 2); every error of the file and the
environment is reported in one run, one line each. The zenoh config file it names, if any,
is parsed by zenoh itself. Warnings (exit 0) point at settings that work but that a lab service
should not run with: listening beyond loopback without a zenoh config file (no TLS, no access
control), or no device URL.
"""
from __future__ import annotations

import argparse
import json
import sys

from hapticalign.daemon.wire.config import every_error, load_config, to_toml
from hapticalign.errors import ConfigError
from hapticalign.daemon.service.config_reload import flatten

LOOPBACK_HOSTS = ("127.0.0.1", "[::1]", "localhost")


DEFAULTS_HEADER = """\
# hapticalign daemon configuration: every setting, with its default value and unit.
#
# Installed as /etc/hapticalign/<station>.toml for the unit hapticalign@<station>.service (and read
# as /etc/hapticalign/hapticalign.toml by a plain `hapticalign daemon`). Precedence, later wins:
# these defaults < this file < HAPTICALIGN_<SECTION>_<KEY> environment variables < command-line
# flags. The unit passes --station %i and --record-dir /var/lib/hapticalign/%i as flags, so
# `station` and `recording.dir` here only matter outside systemd.
# Check a file with:  hapticalign config check /etc/hapticalign/<station>.toml
# Regenerate this file with:  hapticalign config defaults > systemd/hapticalign.toml
# Delete any line to keep its default; unknown keys are errors.
"""


def defaults_text() -> str:
    """The documented default configuration file (systemd/hapticalign.toml)."""
    from hapticalign.daemon.wire.config import DaemonConfig

    return DEFAULTS_HEADER + "\n" + to_toml(DaemonConfig())


def settings_table() -> str:
    """Every setting as a Markdown table (docs/service.md): key, default, live on SIGHUP or restart, meaning."""
    from hapticalign.daemon.wire.config import describe
    from hapticalign.daemon.service.config_reload import RELOADABLE

    rows = ["| key | default | on SIGHUP | meaning (unit) |", "|---|---|---|---|"]
    for key, default, doc in describe():
        rows.append(f"| `{key}` | `{json.dumps(default)}` | {'live' if key in RELOADABLE else 'restart'} | {doc.replace('|', '/')} |")
    return "\n".join(rows) + "\n"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="TOML configuration to check")
    parser.add_argument("--no-env", action="store_true", help="ignore HAPTICALIGN_* environment variables")
    parser.add_argument("--json", action="store_true", help="print the effective configuration as JSON (flat keys)")


def warnings_for(cfg) -> list[str]:
    """Settings that are valid but unwise for a service on a lab network."""
    out = []
    if not cfg.device.url:
        out.append("device.url is empty: the daemon will not start without --device")
    path = cfg.device.url.split("://", 1)[1] if cfg.device.url.startswith("unix://") else cfg.device.url
    if path.startswith(("/tmp/", "/var/tmp/")):
        out.append(f"device.url {cfg.device.url!r} is under /tmp: the unit has PrivateTmp=yes, so the service never "
                   "sees it (the bridge's socket is unix:///run/hapticalign/<station>/touch.sock)")
    if cfg.device.url.startswith("socket://"):
        host = cfg.device.url.split("://", 1)[1].partition("/")[0].rpartition(":")[0]
        if host not in LOOPBACK_HOSTS:
            # the bridge itself refuses keyless TCP off loopback; another emitter may not
            out.append(f"device.url {cfg.device.url!r} reads unauthenticated frames across the network: anyone who "
                       "reaches that port can pose as the Touch; use keyed://HOST:PORT?key=bridge.key with the "
                       "bridge's --key (docs/service.md, \"Touch on a Windows PC\")")
    if not cfg.zenoh.config_file:
        for ep in cfg.zenoh.listen:
            host = ep.split("/", 1)[-1].rsplit(":", 1)[0]
            if host not in LOOPBACK_HOSTS:
                out.append(f"zenoh.listen {ep!r} is not loopback and no zenoh.config_file sets TLS or access control "
                           "(see systemd/zenoh-lab-tls.json5)")
    return out


def errors_in(path: str, *, environ: dict | None = None) -> tuple[object, list[str]]:
    """(configuration, every error in it: the file's keys, the environment, the zenoh file it names)."""
    cfg, errors = every_error(path, environ=environ)
    if cfg.zenoh.config_file:
        from hapticalign.zenoh_config import build_config

        try:
            build_config(cfg.zenoh.config_file, cfg.zenoh.connect, cfg.zenoh.listen, cfg.zenoh.mode)
        except ConfigError as exc:
            errors.append(str(exc))
    return cfg, errors


def check_file(path: str, *, environ: dict | None = None):
    """(effective DaemonConfig, warnings); raises ConfigError naming the key (all of them, one a line)."""
    cfg, errors = errors_in(path, environ=environ)
    if errors:
        raise ConfigError("\n".join(errors))
    # the daemon's own loader, so that what passes here is exactly what the daemon will take
    cfg = load_config(path, environ=environ)
    return cfg, warnings_for(cfg)


def run(args) -> int:
    environ = {} if args.no_env else None
    _, errors = errors_in(args.file, environ=environ)
    if errors:
        for e in errors:
            print(f"hapticalign config check: error: {e}", file=sys.stderr)
        print(f"hapticalign config check: {args.file}: {len(errors)} error{'s' if len(errors) > 1 else ''}",
              file=sys.stderr)
        return 2
    cfg, warns = check_file(args.file, environ=environ)
    if args.json:
        sys.stdout.write(json.dumps(flatten(cfg), indent=2) + "\n")
    else:
        sys.stdout.write(f"# {args.file}: valid. Effective configuration (defaults < file < environment):\n")
        sys.stdout.write(to_toml(cfg))
    for w in warns:
        print(f"hapticalign config check: warning: {w}", file=sys.stderr)
    return 0
