"""SIGHUP: re-read the configuration and apply the settings that are safe to change while running.

The new file (with the same environment and flags, so the precedence stays what it was at start)
is validated whole first; a file with an error changes nothing. Safe settings are the ones the
running parts read afresh on every use: capture thresholds, session limits and guidance targets,
lags, confidence and payload caps, the stylus publish rate, the records directory (used from the
next session on). Everything else (station, device, zenoh, world convention, estimator, clock,
buffer sizes, recording switches) shapes objects built at start: a change there is logged as
"needs a restart" and not applied, so a reload never leaves the daemon half in one configuration
and half in another.
"""
from __future__ import annotations

import dataclasses
import logging
import typing

from hapticalign.daemon.wire.config import DaemonConfig

log = logging.getLogger("hapticalign.daemon")

RELOADABLE = frozenset({
    "capture.align", "capture.window_ms", "capture.stale_ms", "capture.max_wait_ms", "capture.max_speed_m_s",
    "capture.speed_window_ms", "capture.min_separation_m", "capture.speculate",
    "capture.speculate_wait_ms",
    "session.min_presses", "session.finish_count", "session.sigma_target_mm", "session.auto_start",
    "session.cancel_hold_s", "session.depth_spread_target_m", "session.roll_spread_target_deg",
    "xr.hand_lag_ms", "xr.hmd_lag_ms", "xr.min_confidence", "xr.max_payload_bytes",
    "publish.stylus_rate_hz",
    "recording.dir",
})


def flatten(cfg: DaemonConfig) -> dict:
    """``{"capture.window_ms": 100.0, "station": "default", ...}``."""
    out = {}
    for name, value in dataclasses.asdict(cfg).items():
        if isinstance(value, dict):
            out.update({f"{name}.{k}": v for k, v in value.items()})
        else:
            out[name] = value
    return out


@dataclasses.dataclass
class ReloadResult:
    applied: dict            # key -> (old, new)
    needs_restart: dict      # key -> (running, in the file)

    def summary(self) -> str:
        parts = []
        if self.applied:
            parts.append("applied " + ", ".join(f"{k}={v[1]!r}" for k, v in sorted(self.applied.items())))
        if self.needs_restart:
            parts.append("needs a restart (not applied): " + ", ".join(sorted(self.needs_restart)))
        return "; ".join(parts) or "no change"


def apply_reload(live: DaemonConfig, new: DaemonConfig) -> ReloadResult:
    """Copy the safe changed settings from ``new`` into ``live`` in place (the running parts hold
    references to ``live``'s sections); report the rest. ``new`` must already be validated."""
    old_flat, new_flat = flatten(live), flatten(new)
    applied, restart = {}, {}
    for key, value in new_flat.items():
        if old_flat[key] == value:
            continue
        if key in RELOADABLE:
            applied[key] = (old_flat[key], value)
        else:
            restart[key] = (old_flat[key], value)
    # Limits that depend on each other change together: finish_count >= min_presses holds in `new`.
    for key, (_, value) in applied.items():
        section, name = key.split(".", 1)
        setattr(getattr(live, section), name, value)
    for key in restart:
        log.warning("reload: %s changed in the configuration but needs a restart; the running value is kept", key)
    return ReloadResult(applied, restart)


def reloader(live: DaemonConfig, load) -> "typing.Callable[[], str]":
    """The SIGHUP action for a running daemon: ``load()`` the configuration again (same file,
    environment and flags; raises ConfigError on any problem, changing nothing), apply what is safe
    to ``live``, and return the one-line summary."""
    def reload() -> str:
        result = apply_reload(live, load())
        return result.summary()

    return reload
