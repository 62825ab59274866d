"""Events the DeviceReader hands its listeners besides StylusState (times: int64 ns)."""
from __future__ import annotations

from dataclasses import dataclass

from hapticalign.core import StylusState


@dataclass(frozen=True)
class ButtonEvent:
    """A debounced button edge. Times and ``state`` are those of the first sample of the new level,
    so the pose is the one at the press, not after the debounce delay. ``button`` is 1 (grey) or 2 (white)."""

    button: int
    pressed: bool
    device_time_ns: int
    host_time_ns: int
    state: StylusState


@dataclass(frozen=True)
class ButtonEdge:
    """A button's level changed on this sample, not yet debounced (only with ``report_edges``).

    A ``ButtonEvent`` with the same ``device_time_ns`` follows once the level has held for the
    debounce time; a blip shorter than that is never followed by one. For work that may start
    early and be thrown away (the daemon's speculative estimate), never for a decision."""

    button: int
    pressed: bool
    device_time_ns: int
    host_time_ns: int
    state: StylusState


@dataclass(frozen=True)
class ConnectionEvent:
    """The device came or went. ``reason`` says why (opened, unplugged, stalled, permission denied...)."""

    connected: bool
    url: str
    reason: str
    host_time_ns: int
