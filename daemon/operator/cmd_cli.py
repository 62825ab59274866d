"""``hapticalign cmd start|finish|cancel|reset [--station S]``: a session command over zenoh.

Sent as a query on ``<prefix>/cmd/<name>`` with the station's credentials
(hapticalign.daemon.operator.station_link); prints the daemon's reply (docs/zenoh-api.md). Exit 0 when the
daemon did it, 1 when it refused (the reply says why) or no daemon answered.
"""
from __future__ import annotations

import argparse
import json

from hapticalign.daemon.operator import reach
from hapticalign.daemon.operator.station_link import NoDaemon, add_session_arguments, exits_1_without_daemon, open_session

NAMES = ("start", "finish", "cancel", "reset")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=NAMES, help="the command")
    add_session_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print the reply as JSON")


@exits_1_without_daemon("hapticalign cmd")
def run(args) -> int:
    session, how = open_session(args)
    key = f"hapticalign/{args.station}/cmd/{args.name}"
    timeout = max(args.timeout, 6.0)
    try:
        for reply in session.get(key, timeout=timeout):
            if reply.ok is None:
                if reply.err.payload.to_bytes() == b"Timeout":   # zenoh's own: the daemon did not answer in time
                    break
                print(f"hapticalign cmd {args.name}: refused: {reply.err.payload.to_bytes().decode(errors='replace')}")
                return 1
            msg = json.loads(reply.ok.payload.to_bytes())
            if args.json:
                print(json.dumps(msg))
            else:
                state = f"state {msg.get('state')}" + (f", session {msg['session_id']}" if msg.get("session_id") else "")
                print(f"{args.name}: {'ok' if msg.get('ok') else 'refused: ' + str(msg.get('error'))} ({state})")
            return 0 if msg.get("ok") else 1
    finally:
        session.close()
    raise NoDaemon(reach.no_answer_in_time(args.station, key, timeout))
