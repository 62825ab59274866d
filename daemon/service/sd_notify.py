"""systemd's service notification protocol (sd_notify(3)), spoken directly over the socket module.

One datagram per notification, newline-separated ``KEY=VALUE`` assignments, sent to the AF_UNIX
socket named in ``$NOTIFY_SOCKET`` (a leading ``@`` means the Linux abstract namespace). The
watchdog interval comes from ``$WATCHDOG_USEC`` (microseconds) and applies to this process only
when ``$WATCHDOG_PID`` is unset or equals our pid. Without ``$NOTIFY_SOCKET`` (a shell start, a
test) every call is a no-op that returns False, so the daemon runs the same way everywhere.

Nothing here raises on a send failure: a service manager that went away must not stop the
daemon. Failures are counted and logged once.
"""
from __future__ import annotations

import logging
import os
import socket
import time

log = logging.getLogger("hapticalign.daemon")

# STATUS= is shown by `systemctl status`; keep it one short line.
MAX_STATUS_CHARS = 400


def parse_address(value: str | None) -> str | bytes | None:
    """The sendto() address for a ``$NOTIFY_SOCKET`` value: a path, abstract bytes (leading NUL), or None.

    Only AF_UNIX addresses are supported (the unit restricts address families to AF_UNIX/INET);
    a ``vsock:`` address is reported as unsupported by returning None and logging why.
    """
    if not value:
        return None
    if value.startswith("@"):
        return b"\0" + value[1:].encode()
    if value.startswith("/"):
        return value
    log.warning("NOTIFY_SOCKET=%r is not an AF_UNIX path or @abstract name; systemd notifications are off", value)
    return None


def watchdog_interval_s(environ=None, pid: int | None = None) -> float | None:
    """The watchdog timeout systemd set for this process (s), or None when there is none."""
    env = os.environ if environ is None else environ
    usec = env.get("WATCHDOG_USEC")
    if not usec:
        return None
    owner = env.get("WATCHDOG_PID")
    if owner:
        try:
            if int(owner) != (os.getpid() if pid is None else pid):
                return None
        except ValueError:
            return None
    try:
        value = int(usec)
    except ValueError:
        log.warning("WATCHDOG_USEC=%r is not an integer; watchdog pings are off", usec)
        return None
    return value / 1e6 if value > 0 else None


class Notifier:
    """Sends notifications to systemd. ``enabled`` is False outside a Type=notify unit.

    ``sent`` counts datagrams sent per first key (READY, WATCHDOG, STATUS, ...); ``failures``
    counts sends that failed.
    """

    def __init__(self, environ=None, pid: int | None = None):
        env = os.environ if environ is None else environ
        self.address = parse_address(env.get("NOTIFY_SOCKET"))
        self.watchdog_s = watchdog_interval_s(env, pid)
        self._sock: socket.socket | None = None
        self.sent: dict[str, int] = {}
        self.failures = 0
        self.last_error: str | None = None
        self._last_status: str | None = None
        self._last_ping = 0.0

    @property
    def enabled(self) -> bool:
        return self.address is not None

    def send(self, *assignments: str) -> bool:
        """Send ``KEY=VALUE`` assignments in one datagram; True if it went out."""
        if self.address is None or not assignments:
            return False
        for a in assignments:
            if "=" not in a or "\n" in a:
                raise ValueError(f"sd_notify assignment must be one KEY=VALUE line, got {a!r}")
        data = "\n".join(assignments).encode("utf-8", "replace")
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.sendto(data, self.address)
        except OSError as exc:
            self.failures += 1
            if self.last_error is None:
                log.warning("systemd notification failed (%s); the daemon goes on", exc)
            self.last_error = str(exc)
            return False
        key = assignments[0].split("=", 1)[0]
        self.sent[key] = self.sent.get(key, 0) + 1
        return True

    def ready(self, status: str | None = None) -> bool:
        """READY=1: the device and zenoh are up (and STATUS= when given)."""
        extra = [self._status_line(status)] if status else []
        if status:
            self._last_status = _clean(status)
        return self.send("READY=1", *extra)

    def status(self, text: str) -> bool:
        """STATUS=<text>, sent only when it differs from the last one sent."""
        text = _clean(text)
        if text == self._last_status:
            return False
        self._last_status = text
        return self.send(self._status_line(text))

    def watchdog(self) -> bool:
        """WATCHDOG=1 (keep-alive ping)."""
        self._last_ping = time.monotonic()
        return self.send("WATCHDOG=1")

    def watchdog_due(self, now: float | None = None) -> bool:
        """True when a ping is due: a watchdog is set and a quarter of its interval has passed."""
        if self.watchdog_s is None:
            return False
        now = time.monotonic() if now is None else now
        return now - self._last_ping >= self.watchdog_s / 4.0

    def reloading(self) -> bool:
        """RELOADING=1 with MONOTONIC_USEC (what Type=notify-reload expects; harmless for Type=notify)."""
        return self.send("RELOADING=1", f"MONOTONIC_USEC={time.clock_gettime_ns(time.CLOCK_MONOTONIC) // 1000}")

    def extend_timeout(self, seconds: float) -> bool:
        """EXTEND_TIMEOUT_USEC: keep a start that is waiting (for the device) from timing out, while alive."""
        return self.send(f"EXTEND_TIMEOUT_USEC={int(seconds * 1e6)}")

    def stopping(self, status: str | None = None) -> bool:
        """STOPPING=1: the daemon is shutting down."""
        extra = [self._status_line(status)] if status else []
        return self.send("STOPPING=1", *extra)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    @staticmethod
    def _status_line(text: str) -> str:
        return "STATUS=" + _clean(text)


def _clean(text: str) -> str:
    return " ".join(str(text).split())[:MAX_STATUS_CHARS]
