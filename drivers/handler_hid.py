"""HID transport through hidapi (cython-hidapi, import name ``hid``): protocol frames as input reports.

URL format:  hid://VID:PID[?serial=SERIAL]      VID, PID in hex
Example:     open_device("hid://2988:0302?serial=T1234")

Each input report is id 0x01 plus the frame without its sync (hapticalign.drivers.protocol,
docs/protocol.md). ``hid_module=`` swaps hidapi for anything with the same ``device()`` /
``enumerate()`` interface (the simulated Touch in hapticalign.sim_devices.touch), because these
machines have no /dev/hidraw or /dev/uhid.
"""
from __future__ import annotations

import time
import urllib.parse

from hapticalign.core import StylusState
from hapticalign.drivers.device import StylusDevice
from hapticalign.drivers.protocol import HID_REPORT_SIZE, decode_hid_report
from hapticalign.errors import DeviceError, DevicePermissionError, FrameError

PERMISSION_FIX = (
    "the HID device is present but cannot be opened: install the udev rule "
    "(sudo cp systemd/99-hapticalign-touch.rules /etc/udev/rules.d/ && sudo udevadm control --reload && "
    "sudo udevadm trigger) and add yourself to the plugdev group"
)


def parse_hid_url(url: str) -> tuple[int, int, str | None]:
    """(vendor id, product id, serial or None) from ``hid://VID:PID[?serial=...]``."""
    parsed = urllib.parse.urlsplit(url)
    ids = parsed.netloc or parsed.path.lstrip("/")
    try:
        vid_s, pid_s = ids.split(":")
        vid, pid = int(vid_s, 16), int(pid_s, 16)
    except ValueError:
        raise DeviceError(f"{url}: expected hid://VID:PID with hex ids, e.g. hid://2988:0302") from None
    query = urllib.parse.parse_qs(parsed.query)
    unknown = set(query) - {"serial"}
    if unknown:
        raise DeviceError(f"{url}: unknown option(s) {', '.join(sorted(unknown))} (only serial=)")
    serial = query["serial"][-1] if "serial" in query else None
    return vid, pid, serial


class HidDevice(StylusDevice):
    """Stylus states from HID input reports (one frame per report; no resync needed)."""

    def __init__(self, url: str, timeout: float = 0.1, hid_module=None) -> None:
        super().__init__(url, timeout)
        if hid_module is None:
            import hid as hid_module
        self._hid = hid_module
        vid, pid, serial = parse_hid_url(url)
        self._handle = hid_module.device()
        try:
            if serial is None:
                self._handle.open(vid, pid)
            else:
                self._handle.open(vid, pid, serial)
        except OSError as exc:
            present = [d for d in hid_module.enumerate(vid, pid)
                       if serial is None or d.get("serial_number") == serial]
            if present:
                raise DevicePermissionError(f"{url}: {PERMISSION_FIX} ({exc})") from None
            raise DeviceError(f"{url}: no HID device {vid:04x}:{pid:04x}"
                              f"{'' if serial is None else ' with serial ' + serial} (unplugged?)") from None
        self.reports = 0
        self.frames = 0
        self.crc_failures = 0
        self.invalid = 0
        self.unsupported_version = 0

    def _recv_internal(self, timeout: float) -> StylusState | None:
        try:
            data = self._handle.read(HID_REPORT_SIZE, max(1, int(timeout * 1000)))
        except (OSError, ValueError) as exc:
            raise DeviceError(f"{self.url}: device disconnected ({exc})") from None
        if not data:
            return None
        host_ns = time.monotonic_ns()
        self.reports += 1
        try:
            frame = decode_hid_report(data)
        except FrameError as exc:
            text = str(exc)
            if "CRC" in text:
                self.crc_failures += 1
            elif "version" in text:
                self.unsupported_version += 1
            else:
                self.invalid += 1
            return None
        self.frames += 1
        return frame.to_state(host_ns)

    def _backend_counters(self) -> dict:
        return {"frames": self.frames, "crc_failures": self.crc_failures, "invalid_frames": self.invalid,
                "unsupported_version": self.unsupported_version, "reports": self.reports}

    def _shutdown_internal(self) -> None:
        try:
            self._handle.close()
        except (OSError, ValueError):
            pass


def open_url(url: str, timeout: float = 0.1, **options) -> HidDevice:
    return HidDevice(url, timeout, hid_module=options.get("hid_module"))
