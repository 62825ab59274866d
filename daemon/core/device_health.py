"""The device's health as status shows it: a port that is open but brings no frames is not "connected".

A hung device (the bridge frozen, the pty or serial port still open) reads no error: the reader
only sees no frame, counts a stall after ``device`` ``stall_s`` and reopens the same port, which
opens fine. Status then read ``connected: true`` / "reconnected" indefinitely. Here the time since
the last frame decides: past ``STALLED_AFTER_S`` the device shows ``connected: false`` with
``state: "stalled"`` and the reason, in status and in the systemd STATUS line.
"""
from __future__ import annotations

# 250 frames missing at 1 kHz, far beyond any jitter of a healthy link (a read returns every ~1 ms)
# and short enough that status says so well within a second.
STALLED_AFTER_S = 0.25


def frame_age_s(reader) -> float | None:
    """Seconds since the reader's last frame; None when it cannot tell (closed, or no such reader)."""
    fn = getattr(reader, "frame_age_s", None)
    if fn is None:
        return None
    try:
        return fn()
    except Exception:
        return None


def is_stalled(reader) -> bool:
    age = frame_age_s(reader)
    return age is not None and age > STALLED_AFTER_S


def apply(device: dict, reader) -> dict:
    """``device`` (status' device object, ``connected`` already read) with ``state`` set:
    "streaming", "stalled" (port open, no frames; ``connected`` then false) or "disconnected"."""
    if not device.get("connected"):
        device["state"] = "disconnected"
        return device
    age = frame_age_s(reader)
    if age is not None and age > STALLED_AFTER_S:
        device.update(connected=False, state="stalled",
                      reason=f"stalled: port open, no frame for {age:.2f} s (device or bridge hung?)")
    else:
        device["state"] = "streaming"
    return device
