"""The CPU baseline of ``bench daemon`` (``hapticalign.bench.baselines``): a bare reader of a pty.

``python -m hapticalign.bench.bare_reader LINK SECONDS``: pyserial reads, the protocol's own
StreamDecoder decodes, nothing else is imported; prints ``ready``, then one JSON line (frames, CRC
failures, seconds) at the end.
"""
from __future__ import annotations

import json
import sys
import time

import serial

from hapticalign.drivers.protocol import StreamDecoder


def main(link: str, seconds: float) -> int:
    port = serial.serial_for_url(link, timeout=0.05)
    dec = StreamDecoder()
    print("ready", flush=True)
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        dec.feed(port.read(max(1, port.in_waiting)))
    port.close()
    print(json.dumps({"frames": dec.frames, "crc_failures": dec.crc_failures, "seconds": time.monotonic() - t0}))
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: python -m hapticalign.bench.bare_reader LINK SECONDS")
    sys.exit(main(sys.argv[1], float(sys.argv[2])))
