"""What the operator's commands share: a zenoh session with the station's credentials, and status text.

Credentials, first found: ``--zenoh-config FILE``; the station's ``client.json5``
(/etc/hapticalign/keys/<station>/, readable by the XR group; hapticalign.daemon.operator.keys); else a
plain client session on ``--connect`` (default tcp/127.0.0.1:7447), which only a daemon running
without authentication (a developer's, ``--insecure``) admits. When the daemon cannot be reached
the message tells the causes apart (hapticalign.daemon.operator.reach).
"""
from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import time
from pathlib import Path

from hapticalign.daemon.operator import reach
from hapticalign.daemon.operator.keys import DEFAULT_PORT, KEYS_ROOT
from hapticalign.errors import HapticAlignError
from hapticalign.zenoh_config import build_config, connect_endpoints


class NoDaemon(HapticAlignError):
    """No daemon answered for the station (not running, or these credentials are refused)."""


def exits_1_without_daemon(tool: str):
    """Decorate a command's ``run(args)``: a :class:`NoDaemon` prints ``<tool>: <why>`` to stderr and returns 1."""
    def wrap(run):
        @functools.wraps(run)
        def guarded(args) -> int:
            try:
                return run(args)
            except NoDaemon as exc:
                print(f"{tool}: {exc}", file=sys.stderr)
                return 1
        return guarded
    return wrap


def add_session_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--station", default="default", help="station name (default %(default)s)")
    parser.add_argument("--zenoh-config", metavar="FILE",
                        help=f"zenoh client config with credentials (default {KEYS_ROOT}/<station>/client.json5 if readable)")
    parser.add_argument("--connect", metavar="E", action="append",
                        help=f"daemon endpoint (repeatable; default from the config file, else tcp/127.0.0.1:{DEFAULT_PORT})")
    parser.add_argument("--timeout", type=float, default=3.0, help="seconds to wait for the daemon's answer")


def credentials(args) -> reach.Credentials:
    """The client credentials for ``args`` (``--zenoh-config``, else the station's readable
    client.json5, else none) and, when the station's file was not used, why."""
    default = KEYS_ROOT / args.station / "client.json5"
    if args.zenoh_config:
        return reach.Credentials(Path(args.zenoh_config), default)
    if os.access(default, os.R_OK):
        return reach.Credentials(default, default)
    why = ("it is there but not readable by you: join group hapticalign-xr" if default.exists() else
           "not there (`sudo hapticalign keys --station " + args.station + "` writes it)")
    return reach.Credentials(None, default, why)


def open_session(args, *, require_daemon: bool = True):
    """(zenoh session, what it authenticates with) for the operator's command line ``args``.

    NoDaemon, saying which of the causes it is (docs: hapticalign.daemon.operator.reach), when the session
    cannot be opened or, with ``require_daemon``, when no daemon of the station is on it."""
    import zenoh

    cred = credentials(args)
    if cred.path is not None:
        conf = build_config(cred.path, args.connect or ())
    else:
        conf = build_config(connect=args.connect or [f"tcp/127.0.0.1:{DEFAULT_PORT}"], mode="client")
    endpoints = connect_endpoints(conf)
    try:
        session = zenoh.open(conf)
    except Exception as exc:
        raise NoDaemon(reach.cannot_open(args.station, endpoints, cred, exc)) from None
    if require_daemon and not reach.station_alive(session, args.station, min(args.timeout, 2.0)):
        seen = reach.stations_seen(session)
        session.close()
        raise NoDaemon(reach.no_daemon_of_station(args.station, endpoints, seen))
    return session, cred.describe()


def query(session, key: str, timeout: float) -> dict:
    """The first good JSON reply on ``key``; NoDaemon when none came (the daemon, checked to be up
    when the session was opened, did not answer in time)."""
    errors = []
    for reply in session.get(key, timeout=timeout):
        if reply.ok is not None:
            return json.loads(reply.ok.payload.to_bytes())
        errors.append(reply.err.payload.to_bytes().decode(errors="replace"))
    station = key.split("/")[1] if key.count("/") >= 2 else "?"
    errors = [e for e in errors if e != "Timeout"]   # zenoh's own reply when the timeout passed
    if errors:
        raise NoDaemon(f"station {station}: the daemon answered {key} with an error: {'; '.join(errors)}")
    raise NoDaemon(reach.no_answer_in_time(station, key, timeout))


def _age(st: dict, t_ns) -> str:
    if t_ns is None:
        return "?"
    return f"{(st['t_ns'] - t_ns) / 1e9:.1f} s ago"


def summary(st: dict) -> str:
    """Several lines for a person at the station: state, presses, guidance, pose, device, streams."""
    p = st.get("presses") or {}
    lines = [f"station {st.get('station')}: {st.get('state')}"
             + (f", session {st['session_id']}" if st.get("session_id") else "")
             + (", calibrated" if st.get("calibrated") else "")]
    lines.append(f"  presses: {p.get('accepted', 0)} accepted, {p.get('rejected', 0)} rejected"
                 f" ({p.get('needed', '?')} more before an estimate, finish at {p.get('finish_count', '?')})")
    for r in (st.get("rejections") or [])[-3:]:
        lines.append(f"    rejected press {r.get('index', '?')}: {r['reason']}: {r['detail']}")
    g = st.get("guidance") or {}
    if g.get("next"):
        lines.append(f"  next: {g['next']}")
    for h in g.get("hints") or []:
        lines.append(f"    hint: {h.get('text', h) if isinstance(h, dict) else h}")
    est = st.get("estimate")
    if est:
        pos = ", ".join(f"{v:.4f}" for v in est.get("position", []))
        sd = ", ".join(f"{v * 1000:.1f}" for v in est.get("position_std_m", []))
        lines.append(f"  last pose: position [{pos}] m ({est.get('convention') or 'world frame not given'}), σ [{sd}] mm, "
                     f"{est.get('n_presses')} presses, {'final' if est.get('final') else 'provisional'}, {_age(st, est.get('t_ns'))}")
    else:
        lines.append("  last pose: none yet")
    cal = st.get("calibration") or {}
    if cal.get("world") not in (None, "none"):
        lines.append(f"  calibration: {cal['world']}" + (", restored from the state directory" if cal.get("restored") else "")
                     + (f", {cal['age_s']:.0f} s old" if cal.get("age_s") is not None else "")
                     + (f", world_id {cal['world_id']}" if cal.get("world_id") else "")
                     + (f", user {cal['user']}" if cal.get("user") else "")
                     + (f", refined by {cal['refined_by_checks']} check presses" if cal.get("refined_by_checks") else ""))
        if cal.get("guidance"):
            lines.append(f"    {cal['guidance']}")
    dr = st.get("drift")
    if dr:
        lines.append(f"  drift watch: {dr.get('checks', 0)} check presses, "
                     + (f"ALARM at check {dr.get('alarm_at_check')}: {dr.get('guidance')}" if dr.get("alarm")
                        else f"no alarm (level {dr.get('cusum', 0):.2f} of 1)"))
    d = st.get("device") or {}
    stats = d.get("stats") or {}
    if d.get("connected"):
        lines.append(f"  device: connected {d.get('url')}: {stats.get('rate_hz', '?')} Hz, {stats.get('gaps', 0)} gaps, "
                     f"{stats.get('crc_failures', 0)} CRC failures")
    else:
        lines.append(f"  device: NOT CONNECTED {d.get('url') or '(no URL)'}"
                     + (f" ({d['reason']})" if d.get("reason") else "") + "; waiting for it")
    streams = st.get("streams") or {}
    parts = []
    for name in ("hmd", "fingertip"):
        s = streams.get(name) or {}
        if s.get("age_ms") is None:
            parts.append(f"{name}: no samples yet")
        else:
            parts.append(f"{name} {s.get('rate_hz') or 0:.1f} Hz, last {s['age_ms']:.1f} ms ago")
    lines.append("  streams: " + "; ".join(parts))
    rec = st.get("recording") or {}
    if rec.get("enabled") and not rec.get("ok", True):
        lines.append(f"  RECORDING FAILED: {rec.get('error')}")
    if rec.get("enabled") and rec.get("low_space"):
        lines.append(f"  RECORDING SPACE LOW: {rec.get('warning')}")
    z = st.get("zenoh") or {}
    if z.get("authenticated") is False:
        lines.append("  zenoh: UNAUTHENTICATED (any local process may command this station)")
    elif z:
        lines.append(f"  zenoh: authenticated ({z.get('how')}), access control {'on' if z.get('access_control') else 'off'}")
    return "\n".join(lines)


def press_events(prev: dict | None, st: dict) -> list[str]:
    """One line per press (and per session start or end, device gone or back) between two status messages."""
    now = time.strftime("%H:%M:%S")
    out = []
    pp = (prev or {}).get("presses") or {}
    p = st.get("presses") or {}
    if prev is None or prev.get("session_id") != st.get("session_id"):
        if st.get("session_id"):
            out.append(f"{now} session {st['session_id']} {st.get('state')}")
        pp = {}
    elif prev.get("state") != st.get("state"):
        out.append(f"{now} session {st.get('session_id')} {st.get('state')}"
                   + (f" ({st['finish_reason']})" if st.get("finish_reason") else ""))
    dev, pdev = st.get("device") or {}, (prev or {}).get("device") or {}
    if prev is not None and bool(dev.get("connected")) != bool(pdev.get("connected")):
        out.append(f"{now} device " + ("connected" if dev.get("connected") else
                                       "GONE" + (f" ({dev['reason']})" if dev.get("reason") else "")))
    accepted, rejected = p.get("accepted", 0), p.get("rejected", 0)
    for n in range(pp.get("accepted", 0) + 1, accepted + 1):
        est = st.get("estimate") or {}
        sd = est.get("position_std_m")
        pose = (f"; pose σ {max(sd) * 1000:.1f} mm" if sd and est.get("n_presses") == accepted else "")
        out.append(f"{now} press accepted ({n} of {p.get('finish_count', '?')}){pose}")
    new_rej = (st.get("rejections") or [])[-(rejected - pp.get("rejected", 0)):] if rejected > pp.get("rejected", 0) else []
    for r in new_rej:
        out.append(f"{now} press REJECTED: {r['reason']}: {r['detail']}")
    if out and st.get("state") == "collecting":
        g = st.get("guidance") or {}
        if g.get("next"):
            out.append(f"{now}   next: {g['next']}")
    return out
