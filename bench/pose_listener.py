"""The independent base-pose subscriber of ``hapticalign bench daemon``, in a process of its own.

    python -m hapticalign.bench.pose_listener --connect tcp/127.0.0.1:7447 --key hapticalign/bench1/base_pose --out poses.jsonl

Each base_pose sample is written as one JSON line ``{"rx_t_ns": <host CLOCK_MONOTONIC at arrival>,
"msg": <the payload>}``; "ready" goes to stdout once the subscriber is declared. It runs until
SIGTERM or SIGINT. In its own process the arrival stamp is not held up by the bench's simulated
Touch and headset, which share the bench's interpreter lock, just as an XR app's is not.
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time

from hapticalign.zenoh_config import build_config
from hapticalign.threads import SignalEvent


def main(argv=None) -> int:
    import zenoh

    ap = argparse.ArgumentParser(prog="python -m hapticalign.bench.pose_listener")
    ap.add_argument("--connect", required=True, help="zenoh endpoint of the daemon")
    ap.add_argument("--key", required=True, help="the base_pose key")
    ap.add_argument("--out", required=True, help="JSON-lines file to write")
    args = ap.parse_args(argv)
    stop = SignalEvent()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    with open(args.out, "a", encoding="utf-8") as out, zenoh.open(build_config(connect=[args.connect])) as session:
        lock = threading.Lock()

        def on_pose(sample) -> None:
            t = time.monotonic_ns()
            line = json.dumps({"rx_t_ns": t, "msg": json.loads(sample.payload.to_bytes())})
            with lock:
                out.write(line + "\n")
                out.flush()

        sub = session.declare_subscriber(args.key, on_pose)
        print("ready", flush=True)
        stop.wait()
        sub.undeclare()
    return 0


if __name__ == "__main__":
    sys.exit(main())
