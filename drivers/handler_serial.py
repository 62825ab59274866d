"""Serial-line transport through pyserial: a device path, a pty, ``loop://`` or ``socket://``.

URL format:  PATH | loop:// | socket://HOST:PORT | any other pyserial URL (rfc2217://, spy://, ...)
             optional query on paths: ``?baudrate=N`` (ignored by USB CDC-ACM and ptys)
Example:     open_device("/dev/hapticalign-touch")   # the udev symlink (systemd/99-hapticalign-touch.rules)
             open_device("socket://127.0.0.1:7777")  # a bridge writing frames to TCP

Opening clears whatever the kernel buffered before we came (stale frames with stale times).
A vanished port raises DeviceError from ``recv``; EACCES raises DevicePermissionError naming the fix.
"""
from __future__ import annotations

import errno
import io
import os
import select
import urllib.parse

import serial

from hapticalign.drivers.device import StreamDevice
from hapticalign.errors import DeviceError, DevicePermissionError

PERMISSION_FIX = (
    "permission denied: add yourself to the dialout group (sudo usermod -aG dialout $USER, then log in "
    "again) or install the udev rule: sudo cp systemd/99-hapticalign-touch.rules /etc/udev/rules.d/ && "
    "sudo udevadm control --reload && sudo udevadm trigger"
)
READ_CHUNK = 4096


def _split(url: str) -> tuple[str, dict]:
    if "://" in url:
        return url, {}
    path, _, query = url.partition("?")
    opts = {k: v[-1] for k, v in urllib.parse.parse_qs(query).items()}
    return path, opts


class SerialDevice(StreamDevice):
    """Frames from a pyserial port (posix ports are read with select on their fd: no per-call reconfigure)."""

    def __init__(self, url: str, timeout: float = 0.1, baudrate: int | None = None) -> None:
        super().__init__(url, timeout)
        port, opts = _split(url)
        baud = int(opts.get("baudrate", baudrate or 115200))
        try:
            self._ser = serial.serial_for_url(port, baudrate=baud, timeout=timeout)
        except serial.SerialException as exc:
            raise _map_open_error(url, exc) from None
        except (OSError, ValueError) as exc:
            raise _map_open_error(url, exc) from None
        try:
            self._fd = self._ser.fileno()
        except (AttributeError, io.UnsupportedOperation, OSError):
            self._fd = None
        try:
            self._ser.reset_input_buffer()
        except (serial.SerialException, OSError) as exc:
            self._ser.close()
            raise DeviceError(f"{url}: cannot clear the input buffer: {exc}") from None

    def _read(self, timeout: float) -> bytes:
        try:
            if self._fd is not None:
                # select + one os.read on pyserial's (non-blocking) fd: a third of pyserial.read's cost
                ready, _, _ = select.select([self._fd], [], [], timeout)
                if not ready:
                    return b""
                try:
                    data = os.read(self._fd, READ_CHUNK)
                except BlockingIOError:
                    return b""
                if not data:
                    raise DeviceError(f"{self.url}: device disconnected (end of file)")
                return data
            return self._ser.read(self._ser.in_waiting or 1)
        except DeviceError:
            raise
        except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
            # a vanished port: EIO on a pty whose master closed, SerialException from pyserial
            raise DeviceError(f"{self.url}: device disconnected ({exc})") from None

    def _send_internal(self, data: bytes) -> None:
        try:
            self._ser.write(data)
        except (serial.SerialException, OSError) as exc:
            raise DeviceError(f"{self.url}: write failed ({exc})") from None

    def _shutdown_internal(self) -> None:
        try:
            self._ser.close()
        except (serial.SerialException, OSError):
            pass


def _map_open_error(url: str, exc: Exception) -> DeviceError:
    code = getattr(exc, "errno", None)
    if isinstance(exc, PermissionError) or code in (errno.EACCES, errno.EPERM) or "Permission denied" in str(exc):
        return DevicePermissionError(f"{url}: {PERMISSION_FIX}")
    if code == errno.ENOENT or "No such file" in str(exc):
        return DeviceError(f"{url}: no such device (unplugged? check `ls -l /dev/ttyACM* /dev/hapticalign-touch`)")
    return DeviceError(f"{url}: cannot open: {exc}")


def open_url(url: str, timeout: float = 0.1, **options) -> SerialDevice:
    return SerialDevice(url, timeout, baudrate=options.get("baudrate"))
