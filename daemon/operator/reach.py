"""Why a station's daemon cannot be reached, told apart for the person who asked.

The operator's tools (``hapticalign status`` / ``cmd``) and the gateway open a zenoh client
session with the station's credentials, if any. When that fails, zenoh says the same thing
("Unable to connect to any of [...]!", with a Rust source path) whether nothing listens there, the
daemon wants credentials none were given for, or it refused the ones given; and once connected, a
wrong station name and a slow daemon both look like "no reply". This module tells them apart from
the outside: a plain TCP connect to each endpoint (something listens, or not), whether credentials
were given and from which file, the station's liveliness token ``hapticalign/<station>/alive``
(the daemon is up, or not), and which stations' tokens are there instead. Each message names the
file tried and what to pass instead.
"""
from __future__ import annotations

import logging
import re
import socket
from dataclasses import dataclass
from pathlib import Path

from hapticalign.zenoh_config import zenoh_words

log = logging.getLogger("hapticalign.operator")

@dataclass(frozen=True)
class Credentials:
    """Which zenoh client credentials a tool uses: ``path`` (None: none), the station's default file
    ``tried`` and, when it was not used, why (``why_not``: not there, not readable by this user)."""

    path: Path | None
    tried: Path
    why_not: str = ""

    def describe(self) -> str:
        return f"credentials {self.path}" if self.path is not None else "no credentials"


def tcp_listening(endpoint: str, timeout: float = 0.5) -> bool | None:
    """Whether something accepts TCP connections at a zenoh ``tcp/HOST:PORT`` endpoint; None when
    the endpoint is not plain TCP (tls/, quic/, unixsock-stream/: not probed)."""
    m = re.fullmatch(r"tcp/\[?([^\]]+?)\]?:(\d+)(#.*)?", endpoint.strip())
    if not m:
        return None
    try:
        with socket.create_connection((m.group(1), int(m.group(2))), timeout=timeout):
            return True
    except OSError:
        return False


def cannot_open(station: str, endpoints: list[str], cred: Credentials, exc: BaseException) -> str:
    """The message for a zenoh client session that could not be opened."""
    eps = ", ".join(endpoints) or "(no endpoint configured)"
    probes = [tcp_listening(e) for e in endpoints]
    if probes and all(p is False for p in probes):
        return (f"station {station}: cannot reach the daemon: nothing listens on {eps}. No daemon is running there "
                f"(`systemctl status hapticalign@{station}`, or start one); for a daemon elsewhere pass --connect E")
    if cred.path is None:
        return (f"station {station}: cannot reach the daemon on {eps}: it refused a session without credentials (the "
                f"daemon there wants the station's keys). Tried {cred.tried}: {cred.why_not or 'not used'}. Pass "
                f"--zenoh-config FILE (the station's client.json5)")
    if any(probes):
        return (f"station {station}: the daemon on {eps} refused the credentials in {cred.path}: keys of another "
                f"station, or keys replaced since (`hapticalign keys --force`). Use the station's current client.json5 "
                f"({cred.tried}) or pass --zenoh-config FILE")
    return f"station {station}: cannot reach the daemon on {eps} with {cred.describe()}: {zenoh_words(exc)}"


def station_alive(session, station: str, timeout: float) -> bool:
    """Whether the daemon of ``station`` holds its liveliness token (it is up on this zenoh)."""
    try:
        return any(r.ok is not None for r in session.liveliness().get(f"hapticalign/{station}/alive", timeout=timeout))
    except Exception as exc:
        log.debug("liveliness query failed: %s", exc)
        return False


def stations_seen(session, timeout: float = 0.5) -> list[str]:
    """The stations whose daemon's token this session can see (an access-controlled daemon shows none)."""
    out = set()
    try:
        for r in session.liveliness().get("hapticalign/*/alive", timeout=timeout):
            if r.ok is not None:
                parts = str(r.ok.key_expr).split("/")
                if len(parts) == 3:
                    out.add(parts[1])
    except Exception as exc:
        log.debug("liveliness query failed: %s", exc)
    return sorted(out)


def no_daemon_of_station(station: str, endpoints: list[str], seen: list[str]) -> str:
    """The message when zenoh was reached but no daemon of ``station`` is on it."""
    where = ", ".join(endpoints) or "zenoh"
    others = [s for s in seen if s != station]
    hint = (f" Daemons there: station {', '.join(others)}: pass --station {others[0]}" if others else
            f" Not started yet, or stopped (`systemctl status hapticalign@{station}`)")
    return f"station {station}: reached {where}, but no daemon of station {station} is on it.{hint}"


def no_answer_in_time(station: str, key: str, timeout: float) -> str:
    """The message when the station's daemon is up but its answer did not come in time."""
    return (f"station {station}: the daemon is up but did not answer {key} within {timeout:g} s (busy or stuck): try "
            f"--timeout {max(10, int(timeout * 3))}, and see its log (`journalctl -u hapticalign@{station}`)")


def waiting_for(station: str, endpoints: list[str], cred: Credentials) -> str:
    """What a process waiting for the daemon of ``station`` (the gateway at start) says meanwhile."""
    eps = ", ".join(endpoints) or "zenoh"
    probes = [tcp_listening(e) for e in endpoints]
    if probes and all(p is False for p in probes):
        return f"waiting for the daemon of station {station}: nothing listens on {eps} yet (is it running?)"
    if cred.path is None:
        return (f"waiting for the daemon of station {station}: none answers on {eps} a session without credentials. "
                f"If the daemon there has the station's keys, pass --zenoh-config FILE (tried {cred.tried}: "
                f"{cred.why_not or 'not used'})")
    return f"waiting for the daemon of station {station} on {eps} (with {cred.describe()}): not up yet"
