"""Unix-socket transport: protocol frames from a stream socket, the OpenHaptics bridge's output.

URL format:  unix:///ABSOLUTE/PATH
Example:     open_device("unix:///run/hapticalign/lab1/touch.sock")   # hapticalign-bridge@lab1.socket

The bridge's socket unit (systemd/hapticalign-bridge@.socket) owns the listening socket, group
``hapticalign``, mode 0660, under /run (not /tmp: the daemon's unit has a private /tmp). The
daemon connects as a client; a connection refused or a socket not there (yet) is a device that is
absent, waited for by the reader; an end of stream (the bridge exited or restarted) is a
disconnect, and the reader connects again.
"""
from __future__ import annotations

import errno
import socket
import urllib.parse

from hapticalign.drivers.socket_stream import SocketStreamDevice
from hapticalign.errors import DeviceError, DevicePermissionError

PERMISSION_FIX = ("permission denied on the bridge's socket: the daemon's user must be in the socket's group "
                  "(SupplementaryGroups=hapticalign in hapticalign@.service; SocketGroup= in hapticalign-bridge@.socket)")


def parse_unix_url(url: str) -> str:
    """The socket path of ``unix:///path``; DeviceError naming the problem otherwise."""
    parsed = urllib.parse.urlsplit(url)
    if parsed.scheme != "unix" or parsed.netloc or not parsed.path.startswith("/") or parsed.query:
        raise DeviceError(f"{url}: expected unix:///ABSOLUTE/PATH (three slashes, no host, no options)")
    return parsed.path


class UnixSocketDevice(SocketStreamDevice):
    """Frames read from a connected AF_UNIX stream socket."""

    def __init__(self, url: str, timeout: float = 0.1) -> None:
        super().__init__(url, timeout)
        path = parse_unix_url(url)
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            self._sock.connect(path)
        except OSError as exc:
            self._sock.close()
            if exc.errno in (errno.EACCES, errno.EPERM):
                raise DevicePermissionError(f"{url}: {PERMISSION_FIX}") from None
            if exc.errno in (errno.ENOENT, errno.ECONNREFUSED):
                raise DeviceError(f"{url}: no such device (bridge not running: {exc.strerror})") from None
            raise DeviceError(f"{url}: cannot connect: {exc.strerror or exc}") from None
        self._sock.setblocking(False)


def open_url(url: str, timeout: float = 0.1, **options) -> UnixSocketDevice:
    # options (the daemon's read_period_ms for serial ports) do not apply: a socket read wakes per chunk
    return UnixSocketDevice(url, timeout)
