"""``hapticalign keys``: generate a station's zenoh credentials (hapticalign.daemon.operator.keys).

Writes ``zenoh.json5`` and ``zenoh-users`` (0600, for the service through systemd's
``LoadCredential=``), ``client.json5`` (0640, group ``--group``, for XR apps and the operator
CLI) and ``bridge.key`` (0600: the keyed link's station key, for the service and a bridge on
another machine) into ``--dir`` (default /etc/hapticalign/keys/<station>). Existing credentials
are kept unless ``--force`` (which locks out every client until it has the new client.json5, and
every remote bridge until it has the new bridge.key).
"""
from __future__ import annotations

import argparse
from pathlib import Path

from hapticalign.daemon.operator.keys import DEFAULT_GROUP, DEFAULT_PORT, FILES, KEYS_ROOT, generate


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--station", default="default", help="station name (keys hapticalign/<station>/...)")
    parser.add_argument("--dir", help=f"where to write (default {KEYS_ROOT}/<station>)")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT, help="the daemon's loopback TCP port (default %(default)s)")
    parser.add_argument("--group", default=DEFAULT_GROUP,
                        help="the group that may read client.json5: the lab's XR apps and operators (default %(default)s)")
    parser.add_argument("--force", action="store_true", help="replace existing credentials")


def run(args) -> int:
    keydir = Path(args.dir) if args.dir else KEYS_ROOT / args.station
    existed = {n for n in FILES if (keydir / n).exists()}
    paths = generate(keydir, args.station, port=args.port, group=args.group, force=args.force)
    for name, p in paths.items():
        print(f"{'kept' if name in existed and not args.force else 'wrote'} {p}")
    return 0
