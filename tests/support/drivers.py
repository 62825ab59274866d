"""Shared by the driver tests: collect states from an open device, or a reader's events."""
import threading
import time

from support.wait import until


class Collect:
    """A reader listener that keeps every event (thread-safe)."""

    def __init__(self):
        self.events = []
        self.lock = threading.Lock()

    def __call__(self, ev):
        with self.lock:
            self.events.append(ev)

    def of(self, kind):
        with self.lock:
            return [e for e in self.events if isinstance(e, kind)]


def wait_for(pred, timeout=5.0):
    """Poll ``pred`` every 10 ms for up to ``timeout`` s (the devices' tests wait on frames, a few ms apart)."""
    return bool(until(pred, timeout, every=0.01))


def recv_n(dev, n: int, timeout: float = 3.0) -> list:
    """Up to ``n`` states from ``dev`` (polled every 50 ms), fewer if ``timeout`` (s) runs out first."""
    out, deadline = [], time.monotonic() + timeout
    while len(out) < n and time.monotonic() < deadline:
        s = dev.recv(0.05)
        if s is not None:
            out.append(s)
    return out
