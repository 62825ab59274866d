"""``hapticalign status [--station S] [--watch] [--json]``: the station's state for the person at it.

Asks the daemon's ``<prefix>/status`` queryable over zenoh with the station's credentials
(hapticalign.daemon.operator): state, presses and rejections, guidance, the last pose and its
age, device and stream health. ``--watch`` subscribes to ``<prefix>/status`` and prints one line
per press (accepted or rejected, with the reason) and per session start and end; with ``--json``
every status message, one per line. Exit 1 when no daemon answers.
"""
from __future__ import annotations

import argparse
import json
import threading

from hapticalign.daemon.operator import add_session_arguments, exits_1_without_daemon, open_session, press_events, query, summary


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_session_arguments(parser)
    parser.add_argument("--watch", action="store_true", help="keep printing: one line per press, until Ctrl-C")
    parser.add_argument("--json", action="store_true", help="the status message(s) as JSON")


@exits_1_without_daemon("hapticalign status")
def run(args) -> int:
    session, _how = open_session(args)
    prefix = f"hapticalign/{args.station}"
    try:
        st = query(session, f"{prefix}/status", args.timeout)
        if args.json:
            print(json.dumps(st), flush=True)
        else:
            print(summary(st), flush=True)
        if not args.watch:
            return 0
        prev = [st]
        lock = threading.Lock()

        def on_status(sample):
            try:
                msg = json.loads(sample.payload.to_bytes())
            except ValueError:
                return
            with lock:
                if args.json:
                    print(json.dumps(msg), flush=True)
                else:
                    for line in press_events(prev[0], msg):
                        print(line, flush=True)
                prev[0] = msg

        sub = session.declare_subscriber(f"{prefix}/status", on_status)
        try:
            threading.Event().wait()
        finally:
            sub.undeclare()
    except KeyboardInterrupt:
        return 0
    finally:
        session.close()
    return 0
