"""The hand-tracking lag measured from the streams themselves: when the fingertip moves, the stylus
it holds moved ``lag`` earlier.

The stylus speed (|d p / d t| in {D}) and the fingertip speed (in {W}) are the same motion seen by
two instruments: a rigid T_W_D changes no speed, so neither frame nor calibration is needed. The
lag is the shift that best lines the fingertip's speed up with the stylus speed ``lag`` before it
(largest correlation over ``0 … max_lag_ms``). It needs motion: a session whose hand never moves
has no lag to find (``None``). Times are host ns (the XR samples already mapped onto the host
clock), positions metres. A pair of fingertip samples further apart than 1.5 of their median
interval (an occlusion, a stall) is left out: its speed is not the hand's.

``from_recording`` reads a session MCAP's ``/stylus/state`` and ``/xr/fingertip`` and maps the
fingertip's source stamps onto the host clock by the fastest arrival, as the daemon's ClockOffset
does. On the six golden sessions (recorded with the simulator's 40 ms) it gives 36-47 ms.
"""
from __future__ import annotations

import numpy as np


def _speeds(times_ns: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Speeds (m/s) between consecutive samples; NaN across a gap (> 1.5 median intervals) or a repeat."""
    dt = np.diff(np.asarray(times_ns, dtype=np.int64)) / 1e9
    d = np.linalg.norm(np.diff(np.asarray(positions, dtype=float), axis=0), axis=1)
    ok = dt > 0
    if ok.any():
        ok &= dt <= 1.5 * np.median(dt[ok])
    return np.where(ok, d / np.where(ok, dt, 1.0), np.nan)


def measure_hand_lag_ms(stylus_times_ns, stylus_positions_D, fingertip_times_ns, fingertip_positions_W, *,
                        max_lag_ms: float = 250.0, step_ms: float = 1.0, min_speed_m_s: float = 0.02) -> float | None:
    """Hand-tracking lag (ms): the shift L maximising the correlation of the fingertip speed between
    consecutive fingertip samples (t_i, t_i+1) with the stylus speed between t_i - L and t_i+1 - L
    (the same finite difference on both, so the 30 Hz differencing smooths both alike). None when
    the fingertip never moves faster than ``min_speed_m_s`` (nothing to line up)."""
    ts = np.asarray(stylus_times_ns, dtype=np.int64)
    ps = np.asarray(stylus_positions_D, dtype=float)
    tf = np.asarray(fingertip_times_ns, dtype=np.int64)
    vf = _speeds(tf, fingertip_positions_W)
    if len(ts) < 2 or np.isfinite(vf).sum() < 3 or np.nanmax(vf) < min_speed_m_s:
        return None
    best, best_lag = -np.inf, None
    for lag in np.arange(0.0, max_lag_ms + step_ms / 2, step_ms):
        at = tf - int(round(lag * 1e6))
        inside = (at[:-1] >= ts[0]) & (at[1:] <= ts[-1]) & np.isfinite(vf)
        if inside.sum() < 3:
            continue
        shown = np.stack([np.interp(at, ts, ps[:, k]) for k in range(3)], axis=1)
        s, f = _speeds(at, shown)[inside], vf[inside]
        keep = np.isfinite(s)
        s, f = s[keep], f[keep]
        s, f = s - s.mean(), f - f.mean()
        denom = np.linalg.norm(s) * np.linalg.norm(f)
        if denom <= 0:
            continue
        c = float(s @ f / denom)
        if c > best:
            best, best_lag = c, float(lag)
    return best_lag


def from_recording(rec, **kw) -> float | None:
    """``measure_hand_lag_ms`` on a read session (``recording.reader.read_recording``)."""
    states = sorted((m.message for m in rec.messages("/stylus/state")), key=lambda m: m["host_time_ns"])
    tips = sorted((m.message for m in rec.messages("/xr/fingertip") if m.message.get("tracked") and "position" in m.message),
                  key=lambda m: m["source_time_ns"])
    if len(states) < 2 or len(tips) < 4:
        return None
    offset = min(m["host_time_ns"] - m["source_time_ns"] for m in tips)     # fastest arrival
    return measure_hand_lag_ms([m["host_time_ns"] for m in states], [m["position"] for m in states],
                               [m["source_time_ns"] + offset for m in tips], [m["position"] for m in tips], **kw)
