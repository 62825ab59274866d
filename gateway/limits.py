"""Per-connection limits of the WebSocket gateway: a token bucket for incoming frames."""
from __future__ import annotations

import time


class TokenBucket:
    """``rate_hz`` frames per second on average, bursts of up to ``burst``; ``take()`` says whether one may pass.

    Time is host CLOCK_MONOTONIC in seconds (``clock``, replaceable for a test of the arithmetic).
    """

    def __init__(self, rate_hz: float, burst: float, clock=time.monotonic):
        if rate_hz <= 0 or burst < 1:
            raise ValueError(f"rate_hz {rate_hz} must be > 0 and burst {burst} >= 1")
        self.rate_hz = float(rate_hz)
        self.burst = float(burst)
        self._clock = clock
        self._tokens = float(burst)
        self._t = clock()
        self.passed = 0
        self.refused = 0

    def take(self) -> bool:
        now = self._clock()
        self._tokens = min(self.burst, self._tokens + (now - self._t) * self.rate_hz)
        self._t = now
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            self.passed += 1
            return True
        self.refused += 1
        return False
