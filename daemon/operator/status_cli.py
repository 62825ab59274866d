"""``hapticalign status [--station S] [--watch] [--json]``: the station's state for the person at it.

Asks the daemon's ``<prefix>/status`` queryable over zenoh with the station's credentials
(hapticalign.daemon.operator.station_link): state, presses and rejections, guidance, the last pose and its
age, device and stream health. Exit 1 when no daemon answers, saying why (hapticalign.daemon.operator.reach).
``--watch`` (hapticalign.daemon.operator.status_watch) waits for a daemon not up yet, then prints one line
per press (accepted or rejected, with the reason) and per session start and end, says at once when
the daemon goes and waits for it again; with ``--json`` every status message, one per line.
"""
from __future__ import annotations

import argparse
import json

from hapticalign.daemon.operator.station_link import add_session_arguments, exits_1_without_daemon, open_session, query, summary


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_session_arguments(parser)
    parser.add_argument("--watch", action="store_true",
                        help="keep printing: one line per press; waits for the daemon and says when it goes; until Ctrl-C")
    parser.add_argument("--json", action="store_true", help="the status message(s) as JSON")


def run(args) -> int:
    if args.watch:
        from hapticalign.daemon.operator.status_watch import watch

        return watch(args)
    return _once(args)


@exits_1_without_daemon("hapticalign status")
def _once(args) -> int:
    session, _how = open_session(args)
    try:
        st = query(session, f"hapticalign/{args.station}/status", args.timeout)
    finally:
        session.close()
    print(json.dumps(st) if args.json else summary(st), flush=True)
    return 0
