"""A hostile local peer in a process of its own, at normal priority: ``python -m
hapticalign.bench.flood_peer ENDPOINT PREFIX [--small N] [--mb1 N] [--mb10 N]``.

Sends, as fast as zenoh takes them (CongestionControl.BLOCK: none dropped on the way), a mix of
malformed payloads on ``<prefix>/xr/hmd`` and ``xr/fingertip``: not JSON, wrong schema, NaN,
5,000-digit integers, stamps 3 s in the future, 1e15 and -1e18, 99 m positions, and the large
ones (1 MB and 10 MB) spread through the run. Prints one JSON line when done:
``{"sent": n, "by_kind": {...}, "wall_s": s}``. What a second XR app with a bug, or a hostile
process on the lab network, could send; the issue 15 flood is ``--small 9930 --mb1 50 --mb10 20``.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

from hapticalign.zenoh_config import build_config

HUGE = "9" * 5000


def small_payloads(now_ns: int) -> dict[str, bytes]:
    """The small malformed (or absurd-but-valid) kinds, each with the reason the daemon should give."""
    tip = lambda t, pos=(0.1, 1.0, -0.4): json.dumps({"t_ns": int(t), "tracked": True, "position": list(pos),  # noqa: E731
                                                     "confidence": 0.9}).encode()
    return {
        "not_json": b"{this is not json",
        "schema": json.dumps({"t_ns": 1, "position": [0, 0, 0]}).encode(),
        "non_finite": b'{"t_ns": 1, "position": [NaN, 0, 0], "orientation": [0, 0, 0, 1]}',
        "huge_int": ('{"t_ns": %s, "tracked": true, "position": [0, 0, 0]}' % HUGE).encode(),
        "future": tip(now_ns + 3_000_000_000),
        "t_1e15": tip(1e15),
        "t_neg": tip(-1e18),
        "far": tip(now_ns, (0.0, 99.0, 0.0)),
    }


def plan(small: int, mb1: int, mb10: int) -> list[str]:
    """The order of kinds: the large ones spread evenly among the small."""
    kinds = list(small_payloads(0))
    seq = [kinds[i % len(kinds)] for i in range(small)]
    big = ["mb1"] * mb1 + ["mb10"] * mb10
    big = [k for pair in zip(big[::2], big[1::2]) for k in pair] + (big[-1:] if len(big) % 2 else [])
    step = max(1, len(seq) // max(1, len(big)))
    for j, k in enumerate(big):
        seq.insert(min(len(seq), j * (step + 1)), k)
    return seq


def main(argv=None) -> int:
    import zenoh

    ap = argparse.ArgumentParser(prog="flood_peer")
    ap.add_argument("endpoint")
    ap.add_argument("prefix")
    ap.add_argument("--small", type=int, default=9930)
    ap.add_argument("--mb1", type=int, default=50)
    ap.add_argument("--mb10", type=int, default=20)
    ap.add_argument("--mode", default="peer")
    a = ap.parse_args(argv)
    session = zenoh.open(build_config(connect=[a.endpoint], mode=a.mode))
    keys = [f"{a.prefix}/xr/hmd", f"{a.prefix}/xr/fingertip"]
    big = {"mb1": b'{"t_ns": 1, "pad": "' + b"x" * (1 << 20) + b'"}',
           "mb10": b'{"t_ns": 1, "pad": "' + b"x" * (10 << 20) + b'"}'}
    print(json.dumps({"event": "ready"}), flush=True)
    sys.stdin.readline()          # go
    t0 = time.monotonic()
    counts: dict[str, int] = {}
    small = small_payloads(time.monotonic_ns())
    for i, kind in enumerate(plan(a.small, a.mb1, a.mb10)):
        if i % 500 == 0:
            small = small_payloads(time.monotonic_ns())   # "future" stays 3 s ahead of now
        session.put(keys[i % 2], big.get(kind) or small[kind], encoding="application/json",
                    congestion_control=zenoh.CongestionControl.BLOCK)
        counts[kind] = counts.get(kind, 0) + 1
    wall = time.monotonic() - t0
    session.close()
    print(json.dumps({"event": "done", "sent": sum(counts.values()), "by_kind": counts, "wall_s": round(wall, 3)}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
