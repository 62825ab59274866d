"""Serial-line transport through pyserial: a device path, a pty, ``loop://`` or ``socket://``.

URL format:  PATH | loop:// | socket://HOST:PORT | any other pyserial URL (rfc2217://, spy://, ...)
             optional query on paths: ``?baudrate=N`` (ignored by USB CDC-ACM and ptys),
             ``?read_period_ms=P`` (wake every P ms and take every frame buffered; default 0: a wake per frame)
Example:     open_device("/dev/hapticalign-touch")   # the udev symlink (systemd/99-hapticalign-touch.rules)
             open_device("/dev/hapticalign-touch?read_period_ms=2")   # 500 wake-ups a second at 1 kHz
             open_device("socket://127.0.0.1:7777")  # a bridge writing frames to TCP

Opening clears whatever the kernel buffered before we came (stale frames with stale times).
A vanished port raises DeviceError from ``recv``; EACCES raises DevicePermissionError naming the fix.

Wake-ups. By default (``read_period_ms`` 0) a port with a file descriptor is read as frames come:
on a terminal the fd is blocking with VMIN 0 and VTIME = the timeout in tenths of a second, so the
read itself waits (no select before it). With ``read_period_ms=P`` the fd is non-blocking and read
on a fixed grid every P ms, taking whatever the kernel buffered since: at 1 kHz a wake-up then
carries P frames, and the Python work of each wake-up runs once warm instead of once per frame
(``hapticalign bench drivers``), for at most P ms more between a frame's arrival and its state.
Ports without a descriptor (``loop://``, ``socket://``) are read as frames come.
"""
from __future__ import annotations

import errno
import io
import math
import os
import select
import time
import urllib.parse

import serial

try:
    import termios
except ImportError:  # not posix: pyserial's own reads
    termios = None

from hapticalign.drivers.device import StreamDevice
from hapticalign.errors import DeviceError, DevicePermissionError

PERMISSION_FIX = (
    "permission denied: add yourself to the dialout group (sudo usermod -aG dialout $USER, then log in "
    "again) or install the udev rule: sudo cp systemd/99-hapticalign-touch.rules /etc/udev/rules.d/ && "
    "sudo udevadm control --reload && sudo udevadm trigger"
)
READ_CHUNK = 4096
READ_PERIOD_MS = 0.0      # the driver's default: a wake-up per frame (the daemon sets its own)
MAX_READ_PERIOD_MS = 50.0  # beyond this a frame waits longer than any consumer of 1 kHz states allows


def _split(url: str) -> tuple[str, dict]:
    if "://" in url:
        return url, {}
    path, _, query = url.partition("?")
    opts = {k: v[-1] for k, v in urllib.parse.parse_qs(query).items()}
    return path, opts


def check_path_url(url: str) -> None:
    """DeviceError unless a path URL's query has only known options with numeric values (the path
    itself may be absent: that is a device to wait for, not a bad URL)."""
    path, opts = _split(url)
    if not path:
        raise DeviceError(f"{url}: no device path")
    unknown = set(opts) - {"baudrate", "read_period_ms"}
    if unknown:
        raise DeviceError(f"{url}: unknown option(s) {', '.join(sorted(unknown))} (known: baudrate=, read_period_ms=)")
    for name, value in opts.items():
        try:
            ok = math.isfinite(float(value)) and float(value) >= 0
        except ValueError:
            ok = False
        if not ok or (name == "read_period_ms" and float(value) > MAX_READ_PERIOD_MS):
            raise DeviceError(f"{url}: {name}={value!r} is not a valid number"
                              + (f" of ms from 0 to {MAX_READ_PERIOD_MS:g}" if name == "read_period_ms" else ""))


class SerialDevice(StreamDevice):
    """Frames from a pyserial port (posix ports are read with select on their fd: no per-call reconfigure)."""

    def __init__(self, url: str, timeout: float = 0.1, baudrate: int | None = None,
                 read_period_ms: float | None = None) -> None:
        super().__init__(url, timeout)
        port, opts = _split(url)
        period = opts.get("read_period_ms", READ_PERIOD_MS if read_period_ms is None else read_period_ms)
        try:
            self.read_period_ms = float(period)
        except (TypeError, ValueError):
            self.read_period_ms = math.nan
        if not 0.0 <= self.read_period_ms <= MAX_READ_PERIOD_MS:
            raise DeviceError(f"{url}: read_period_ms must be a number of milliseconds from 0 to "
                              f"{MAX_READ_PERIOD_MS:g}, got {period!r}")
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
        self._tty_attrs = None
        self._blocking_vtime: int | None = None   # set: a terminal read blocking, VMIN 0, this VTIME
        if termios is not None and self._fd is not None:
            try:
                if os.isatty(self._fd):
                    self._tty_attrs = termios.tcgetattr(self._fd)
            except (termios.error, OSError):
                self._tty_attrs = None
        # period reads need a descriptor to read without blocking; without one, frames as they come
        self._period_ns = int(self.read_period_ms * 1e6) if self._fd is not None else 0
        self._next_read_ns = 0
        self.period_reads = 0
        if self._period_ns:
            self._set_polled_reads()
        elif self._tty_attrs is not None:
            self._tty_attrs = self._set_blocking_reads(self._tty_attrs)

    def _set_polled_reads(self) -> None:
        """Non-blocking reads that return at once (a terminal with VMIN 0, VTIME 0)."""
        if self._tty_attrs is not None:
            attrs = self._tty_attrs
            attrs[6][termios.VMIN] = 0
            attrs[6][termios.VTIME] = 0
            try:
                termios.tcsetattr(self._fd, termios.TCSANOW, attrs)
            except (termios.error, OSError):
                pass   # pyserial's own settings also read without waiting on a non-blocking fd
        os.set_blocking(self._fd, False)

    def _set_blocking_reads(self, attrs):
        """One syscall per wake-up instead of two: a blocking read with VMIN 0 and VTIME returns as
        soon as a byte is in or after VTIME tenths of a second, so no select before it (each
        blocking call also gives up and retakes the GIL). None when the port refuses."""
        attrs[6][termios.VMIN] = 0
        attrs[6][termios.VTIME] = 0
        try:
            termios.tcsetattr(self._fd, termios.TCSANOW, attrs)
            os.set_blocking(self._fd, True)
        except (termios.error, OSError):
            return None
        self._blocking_vtime = 0
        return attrs

    def _set_vtime(self, timeout: float) -> None:
        # VTIME counts tenths of a second (at most 25.5 s): a timeout rounds up to the next tenth
        vtime = 0 if timeout <= 0 else min(255, max(1, math.ceil(timeout * 10.0 - 1e-9)))
        if vtime != self._blocking_vtime:
            attrs = self._tty_attrs
            attrs[6][termios.VTIME] = vtime
            try:
                termios.tcsetattr(self._fd, termios.TCSANOW, attrs)
            except termios.error as exc:
                raise DeviceError(f"{self.url}: device disconnected ({exc})") from None
            self._blocking_vtime = vtime

    def _read_blocking(self, timeout: float) -> bytes:
        self._set_vtime(timeout)
        return self._read_buffered()

    def _read_buffered(self) -> bytes:
        """One read of what the terminal holds: b"" when it holds nothing (VTIME ran out, or a
        non-blocking fd), DeviceError when the line hung up (it then reads as ready and empty)."""
        try:
            data = os.read(self._fd, READ_CHUNK)
        except BlockingIOError:
            return b""
        if data:
            return data
        ready, _, _ = select.select([self._fd], [], [], 0)
        if not ready:
            return b""
        data = os.read(self._fd, READ_CHUNK)
        if not data:
            raise DeviceError(f"{self.url}: device disconnected (end of file)")
        return data

    def _read(self, timeout: float) -> bytes:
        try:
            if self._period_ns:
                return self._read_on_grid(timeout)
            if self._blocking_vtime is not None:
                return self._read_blocking(timeout)
            if self._fd is not None:
                # select + os.read on pyserial's (non-blocking) fd: a third of pyserial.read's cost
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

    def _read_on_grid(self, timeout: float) -> bytes:
        """Sleep to the next read time on the P-ms grid (or for ``timeout``, if that comes first),
        then take everything buffered. The grid keeps the wake-up rate at 1/P whatever a wake-up
        costs; a reader that fell behind a whole period reads at once and starts the grid anew."""
        now = time.monotonic_ns()
        due = self._next_read_ns
        if due > now:
            wait_ns = due - now
            if wait_ns > timeout * 1e9:
                time.sleep(max(0.0, timeout))
                return b""
            time.sleep(wait_ns / 1e9)
        self._next_read_ns = due + self._period_ns if due + self._period_ns > now else now + self._period_ns
        parts = []
        while True:
            chunk = self._read_buffered()
            if not chunk:
                break
            parts.append(chunk)
            if len(chunk) < READ_CHUNK:
                break
        self.period_reads += 1
        return parts[0] if len(parts) == 1 else b"".join(parts)

    def _backend_counters(self) -> dict:
        out = super()._backend_counters()
        out["period_reads"] = self.period_reads
        return out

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
    return SerialDevice(url, timeout, baudrate=options.get("baudrate"), read_period_ms=options.get("read_period_ms"))
