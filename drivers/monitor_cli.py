"""``hapticalign device monitor URL [--seconds S] [--json]``: read a device and print its statistics.

The first thing to run on new hardware: frames, rate, sequence gaps, CRC failures, resyncs, button
events, connected time. Human output every second; with ``--json`` one JSON object at the end.
Exit 0 when frames arrived, 1 when none did (wrong port, bridge not running).
"""
from __future__ import annotations

import json
import sys
import time

from hapticalign.drivers.events import ButtonEvent, ConnectionEvent
from hapticalign.drivers.reader import DeviceReader

FIELDS = ("frames", "rate_hz", "gaps", "lost_frames", "crc_failures", "resyncs", "invalid_frames", "button_events",
          "connected_s", "reconnects", "stalls", "last_error")


def add_arguments(parser) -> None:
    parser.add_argument("url", help="device URL: /dev/ttyACM0, a pty, socket://host:port, hid://VID:PID, sim://?seed=N")
    parser.add_argument("--seconds", type=float, default=None, help="stop after this many seconds (default: Ctrl-C)")
    parser.add_argument("--json", action="store_true", help="print one JSON object with the statistics at the end")
    parser.add_argument("--debounce-ms", type=float, default=10.0, help="button debounce (ms, device time)")


def _line(st: dict) -> str:
    return (f"frames {st['frames']}  rate {st['rate_hz']:.0f} Hz  gaps {st['gaps']} (lost {st['lost_frames']})  "
            f"crc {st['crc_failures']}  resyncs {st['resyncs']}  invalid {st['invalid_frames']}  "
            f"buttons {st['button_events']}  connected {st['connected_s']:.1f} s  reconnects {st['reconnects']}")


def run(args) -> int:
    quiet = args.json

    def on_event(ev) -> None:
        if quiet:
            return
        if isinstance(ev, ButtonEvent):
            print(f"button {ev.button} {'pressed' if ev.pressed else 'released'} at device t = "
                  f"{ev.device_time_ns / 1e9:.3f} s, position {[round(v * 1000, 1) for v in ev.state.position]} mm")
        elif isinstance(ev, ConnectionEvent):
            print(f"{'connected' if ev.connected else 'disconnected'}: {ev.url} ({ev.reason})")

    reader = DeviceReader(args.url, debounce_ms=args.debounce_ms)
    reader.add_listener(on_event)
    start = time.monotonic()
    reader.start()
    last_print = start
    try:
        while args.seconds is None or time.monotonic() - start < args.seconds:
            time.sleep(0.05)
            if not quiet and time.monotonic() - last_print >= 1.0:
                last_print = time.monotonic()
                st = reader.stats()
                print(_line(st) + (f"  [{st['last_error']}]" if not st["connected"] and st["last_error"] else ""))
    except KeyboardInterrupt:
        pass
    finally:
        elapsed = time.monotonic() - start
        st = reader.stats()
        reader.stop()
    out = {k: st[k] for k in FIELDS}
    out["url"] = args.url
    out["seconds"] = round(elapsed, 3)
    out["mean_rate_hz"] = st["frames"] / elapsed if elapsed > 0 else 0.0
    if quiet:
        print(json.dumps(out))
    else:
        print(_line(st))
        if st["last_error"]:
            print(f"last error: {st['last_error']}", file=sys.stderr)
    return 0 if st["frames"] > 0 else 1
