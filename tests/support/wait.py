"""The suite's one bounded wait."""
from __future__ import annotations

import time


def until(pred, timeout: float, what: str | None = None, *, every: float = 0.05, proc=None):
    """Poll ``pred`` every ``every`` s for up to ``timeout`` s and return its first truthy value.

    On timeout: ``None``, or, with ``what``, an AssertionError naming what never came. ``proc``: a
    process (``subprocess.Popen``) whose exit ends the wait at once with an AssertionError."""
    end = time.monotonic() + timeout
    while True:
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"exited with {proc.returncode} while waiting for {what or pred}")
        v = pred()
        if v:
            return v
        if time.monotonic() >= end:
            if what is not None:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            return None
        time.sleep(every)
