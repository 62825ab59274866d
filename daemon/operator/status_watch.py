"""``hapticalign status --watch``: follow a station's daemon through its comings and goings.

It waits for a daemon that is not up yet, saying so and why (hapticalign.daemon.operator.reach) every few
seconds; once the daemon is there it prints the summary, then one line per press and session
change (operator.press_events). The daemon's liveliness token ``<prefix>/alive`` tells at once
when it goes (zenoh drops it when the daemon stops or its connection breaks, SIGKILL included);
then the watch says so and waits for it again, in a fresh session. Ctrl-C ends it.
"""
from __future__ import annotations

import json
import sys
import threading
import time

from hapticalign.daemon.operator.station_link import NoDaemon, open_session, press_events, query, summary

SAY_WAITING_EVERY_S = 5.0   # while no daemon is there: one line on stderr saying why, this often
RETRY_S = 0.5               # how often to look for it meanwhile


def _stamp() -> str:
    return time.strftime("%H:%M:%S")


def _open_when_up(args):
    """A session once the station's daemon is on it; says (stderr) why not while waiting."""
    said_at = None
    while True:
        try:
            return open_session(args)
        except NoDaemon as exc:
            if said_at is None or time.monotonic() - said_at >= SAY_WAITING_EVERY_S:
                print(f"{_stamp()} waiting for the daemon: {exc}", file=sys.stderr, flush=True)
                said_at = time.monotonic()
            time.sleep(RETRY_S)


def _event(args, what: str, text: str) -> None:
    if args.json:
        print(json.dumps({"event": what, "station": args.station, "time": _stamp()}), flush=True)
    else:
        print(f"{_stamp()} {text}", flush=True)


def _follow(args, session) -> None:
    """Print what changes until the daemon's liveliness token goes."""
    prefix = f"hapticalign/{args.station}"
    gone = threading.Event()
    lock = threading.Lock()
    st = query(session, f"{prefix}/status", args.timeout)
    print(json.dumps(st) if args.json else summary(st), flush=True)
    prev = [st]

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

    def on_alive(sample):
        import zenoh

        if sample.kind == zenoh.SampleKind.DELETE:
            gone.set()

    decls = [session.declare_subscriber(f"{prefix}/status", on_status),
             session.liveliness().declare_subscriber(f"{prefix}/alive", on_alive, history=True)]
    try:
        gone.wait()
    finally:
        for d in decls:
            try:
                d.undeclare()
            except Exception:
                pass


def watch(args) -> int:
    """Run the watch until Ctrl-C (exit 0)."""
    try:
        while True:
            session, _how = _open_when_up(args)
            try:
                _follow(args, session)
            except NoDaemon as exc:   # it went between the liveliness check and the first status
                print(f"{_stamp()} {exc}", file=sys.stderr, flush=True)
            finally:
                session.close()
            _event(args, "daemon_gone", f"the daemon of station {args.station} is GONE (its liveliness token went); "
                                        "waiting for it to come back")
    except KeyboardInterrupt:
        return 0
