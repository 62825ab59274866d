"""Serial-line transport through pyserial: a device path, a pty, ``loop://`` or ``socket://``.

URL format:  PATH | loop:// | socket://HOST:PORT | any other pyserial URL (rfc2217://, spy://, ...)
             optional query on paths: ``?baudrate=N`` (ignored by USB CDC-ACM and ptys),
             ``?batch_frames=N`` (frames per wake-up on a terminal; default 1, no batching)
Example:     open_device("/dev/hapticalign-touch")   # the udev symlink (systemd/99-hapticalign-touch.rules)
             open_device("socket://127.0.0.1:7777")  # a bridge writing frames to TCP

Opening clears whatever the kernel buffered before we came (stale frames with stale times).
A vanished port raises DeviceError from ``recv``; EACCES raises DevicePermissionError naming the fix.

Batched wake-ups (terminals: USB CDC-ACM, ptys; opt-in, ``?batch_frames=2``): while frames come
faster than one per ``BATCH_MAX_PERIOD_NS``, the port's VMIN is set to ``batch_frames`` whole
frames (at most 255 bytes), so the reader wakes once per batch instead of once per frame, and the
first frame of a batch waits ``batch_frames - 1`` frame periods longer. A batch cut short (the
stream slows or stops) is read when ``recv``'s timeout runs out, and a slower stream turns
batching off. The default, 1, wakes once per frame, the read itself blocking (VMIN 0, VTIME = the
timeout in tenths of a second; no select before it). Sockets and ``loop://`` are never batched.
"""
from __future__ import annotations

import errno
import io
import math
import os
import select
import urllib.parse

import serial

try:
    import termios
except ImportError:  # not posix: no batching
    termios = None

from hapticalign.drivers import protocol
from hapticalign.drivers.device import StreamDevice
from hapticalign.errors import DeviceError, DevicePermissionError

PERMISSION_FIX = (
    "permission denied: add yourself to the dialout group (sudo usermod -aG dialout $USER, then log in "
    "again) or install the udev rule: sudo cp systemd/99-hapticalign-touch.rules /etc/udev/rules.d/ && "
    "sudo udevadm control --reload && sudo udevadm trigger"
)
READ_CHUNK = 4096
# Off by default: batching two frames saves ~1.5 % of a core at 1 kHz (hapticalign bench drivers)
# but delays half the frames, and so button edges, by a frame period (write->state p99 2.5 ms vs 1.4).
BATCH_FRAMES = 1
# Batch only a stream at least this fast (~670 Hz), so the first frame of a batch waits ≤ 1.5 ms.
BATCH_MAX_PERIOD_NS = 1_500_000
MAX_VMIN = 255  # VMIN is one byte


def _split(url: str) -> tuple[str, dict]:
    if "://" in url:
        return url, {}
    path, _, query = url.partition("?")
    opts = {k: v[-1] for k, v in urllib.parse.parse_qs(query).items()}
    return path, opts


class SerialDevice(StreamDevice):
    """Frames from a pyserial port (posix ports are read with select on their fd: no per-call reconfigure)."""

    def __init__(self, url: str, timeout: float = 0.1, baudrate: int | None = None,
                 batch_frames: int | None = None) -> None:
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
        batch = opts.get("batch_frames", BATCH_FRAMES if batch_frames is None else batch_frames)
        try:
            self.batch_frames = int(batch)
        except ValueError:
            self.batch_frames = 0
        if self.batch_frames < 1:
            self._ser.close()
            raise DeviceError(f"{url}: batch_frames must be a whole number ≥ 1, got {batch!r}")
        self._tty_attrs = None
        self._blocking_vtime: int | None = None   # set: a terminal read blocking, VMIN 0, this VTIME
        if termios is not None and self._fd is not None:
            try:
                if os.isatty(self._fd):
                    self._tty_attrs = termios.tcgetattr(self._fd)
            except (termios.error, OSError):
                self._tty_attrs = None
        self.vmin = 0                 # as pyserial leaves it: wake on any byte
        if self._tty_attrs is not None and self.batch_frames == 1:
            self._tty_attrs = self._set_blocking_reads(self._tty_attrs)
        self._last_dev_ns: int | None = None
        self.batched_reads = 0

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
        data = os.read(self._fd, READ_CHUNK)
        if data:
            return data
        # nothing: the VTIME ran out, or the line hung up (then it reads as ready and empty at once)
        ready, _, _ = select.select([self._fd], [], [], 0)
        if not ready:
            return b""
        data = os.read(self._fd, READ_CHUNK)
        if not data:
            raise DeviceError(f"{self.url}: device disconnected (end of file)")
        return data

    def _set_vmin(self, vmin: int) -> None:
        attrs = self._tty_attrs
        attrs[6][termios.VMIN] = vmin
        attrs[6][termios.VTIME] = 0
        try:
            termios.tcsetattr(self._fd, termios.TCSANOW, attrs)
        except (termios.error, OSError):
            self._tty_attrs = None    # cannot tune this port: plain wake-ups from now on
            return
        self.vmin = vmin

    def _frames_read(self, frames: list) -> None:
        if self._tty_attrs is None or self._blocking_vtime is not None:
            return
        last = self._last_dev_ns
        self._last_dev_ns = frames[-1].device_time_ns
        first = frames[0].device_time_ns if last is None else last
        n = len(frames) if last is None else len(frames) + 1
        fast = n > 1 and 0 < (self._last_dev_ns - first) <= BATCH_MAX_PERIOD_NS * (n - 1)
        if fast:
            f = frames[-1]
            size = protocol.HEADER_SIZE + protocol.BASE_PAYLOAD_SIZE + protocol.CRC_SIZE + protocol.ANGLES_SIZE * (
                (f.joints_rad is not None) + (f.gimbal_rad is not None))
            k = min(self.batch_frames, MAX_VMIN // size)
            want = k * size if k > 1 else 0
        else:
            want = 0
        if want != self.vmin:
            self._set_vmin(want)

    def _read(self, timeout: float) -> bytes:
        try:
            if self._blocking_vtime is not None:
                return self._read_blocking(timeout)
            if self._fd is not None:
                # select + os.read on pyserial's (non-blocking) fd: a third of pyserial.read's cost
                ready, _, _ = select.select([self._fd], [], [], timeout)
                if self.vmin > 1:
                    return self._read_batch(bool(ready))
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

    def _read_batch(self, ready: bool) -> bytes:
        """Everything buffered. With VMIN > 64 a terminal read returns at most 64 bytes (the tty
        layer's copy buffer), so read until the buffer is empty; when select timed out with
        fewer than VMIN bytes there (a batch cut short), this takes those too."""
        parts = []
        n = 0
        while n < READ_CHUNK:
            try:
                chunk = os.read(self._fd, READ_CHUNK)
            except BlockingIOError:
                break
            if not chunk:
                if parts:
                    break
                raise DeviceError(f"{self.url}: device disconnected (end of file)")
            parts.append(chunk)
            n += len(chunk)
        if not ready and not parts:
            return b""
        self.batched_reads += 1
        if not ready:
            self._last_dev_ns = None   # the stream paused: learn its rate again before batching
            self._set_vmin(0)
        return parts[0] if len(parts) == 1 else b"".join(parts)

    def _backend_counters(self) -> dict:
        out = super()._backend_counters()
        out["batched_reads"] = self.batched_reads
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
    return SerialDevice(url, timeout, baudrate=options.get("baudrate"), batch_frames=options.get("batch_frames"))
