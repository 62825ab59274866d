"""The session metadata record (``hapticalign.session``) every recording starts with: what made it,
with which configuration, and how its clocks read. One builder for the daemon and collect mode."""
from __future__ import annotations

import socket
import time

from hapticalign import __version__
from hapticalign.conventions import FRAME_CONTRACT_VERSION

# MCAP log times are Unix-epoch ns (Foxglove shows dates); the payloads' stamps stay monotonic.
LOG_TIME_CLOCK = "Unix epoch ns = host CLOCK_MONOTONIC ns + log_time_offset_ns"


def wall_minus_monotonic_ns() -> int:
    """Unix-epoch ns minus CLOCK_MONOTONIC ns, now."""
    return time.time_ns() - time.monotonic_ns()


def session_metadata(cfg, *, mode: str = "calibration", log_time_offset_ns: int | None = None, **extra) -> dict:
    """The ``hapticalign.session`` record for a recording made under daemon configuration ``cfg``.

    ``mode``: ``calibration`` (a daemon session; replay takes it) or ``collect`` (a training
    collection; replay refuses it). World quantities are recorded in internal {W}; the world
    convention the station publishes in is noted beside the frame contract it follows.
    """
    offset = wall_minus_monotonic_ns() if log_time_offset_ns is None else int(log_time_offset_ns)
    meta = {
        "config": cfg.to_dict(),
        "software_version": __version__,
        "station": cfg.station,
        "host": socket.gethostname(),
        "world_convention_recorded": "internal",
        "world_convention_published": cfg.xr.world_convention,
        "frame_contract": FRAME_CONTRACT_VERSION,
        "log_time_clock": LOG_TIME_CLOCK,
        "log_time_offset_ns": offset,
        "wall_minus_monotonic_ns": offset,
    }
    if mode != "calibration":
        meta["mode"] = mode
    meta.update(extra)
    return meta
