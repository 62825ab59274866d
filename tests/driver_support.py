"""Shared by the driver tests: collect states from an open device."""
import time


def recv_n(dev, n: int, timeout: float = 3.0) -> list:
    """Up to ``n`` states from ``dev`` (polled every 50 ms), fewer if ``timeout`` (s) runs out first."""
    out, deadline = [], time.monotonic() + timeout
    while len(out) < n and time.monotonic() < deadline:
        s = dev.recv(0.05)
        if s is not None:
            out.append(s)
    return out
