"""A device read from a connected stream socket (a bridge's Unix socket, its keyed TCP link).

The reading and closing every socket transport shares: a read waits up to ``timeout`` for what
the bridge sent, and a closed or failed socket is the device gone, named by its URL.
"""
from __future__ import annotations

import select

from hapticalign.drivers.device import StreamDevice
from hapticalign.errors import DeviceError

READ_CHUNK = 4096


class SocketStreamDevice(StreamDevice):
    """A StreamDevice over ``self._sock`` (connected, non-blocking), set by the subclass."""

    _sock = None

    def _read(self, timeout: float) -> bytes:
        try:
            ready, _, _ = select.select([self._sock], [], [], max(0.0, timeout))
            if not ready:
                return b""
            data = self._sock.recv(READ_CHUNK)
        except BlockingIOError:
            return b""
        except OSError as exc:
            raise DeviceError(f"{self.url}: device disconnected ({exc})") from None
        if not data:
            raise DeviceError(f"{self.url}: device disconnected (the bridge closed the stream)")
        return data

    def _shutdown_internal(self) -> None:
        try:
            self._sock.close()
        except OSError:
            pass
