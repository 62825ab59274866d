"""A simulated Touch behind hidapi's own interface (``device()`` / ``enumerate()``), for the hid:// path.

These machines have no /dev/uhid or /dev/hidraw, so ``SimHidBus`` stands in for the ``hid``
module: pass it as ``open_device("hid://2988:0302", hid_module=bus)``. Semantics follow
cython-hidapi on Linux hidraw: ``open`` raises OSError("open failed") when no device matches or
access is denied; ``read(max_length, timeout_ms)`` returns a list of ints (report id first), []
on timeout, blocks when timeout_ms is 0 unless non-blocking; reading, writing, the string getters and
set_nonblocking on a handle not open raise ValueError("not open"); reading from an unplugged device raises
OSError("read error"); reading a closed handle raises ValueError("not open"). Each open handle
queues up to 64 reports, like hidraw, dropping the oldest.
"""
from __future__ import annotations

import collections
import threading
import time

from hapticalign.sim_devices.touch.faults import parse_faults
from hapticalign.sim_devices.touch.pty_touch import clock_offset
from hapticalign.sim_devices.touch.source import FrameSource
from hapticalign.sim_devices.worker import SimWorker, sleep_until_due

HIDRAW_QUEUE = 64
TOUCH_VID, TOUCH_PID = 0x2988, 0x0302


class SimHidBus:
    """Stands in for the ``hid`` module: the simulated devices currently plugged in."""

    def __init__(self) -> None:
        self._devices: dict[bytes, "SimHidTouch"] = {}
        self._lock = threading.Lock()

    def plug(self, dev: "SimHidTouch") -> None:
        with self._lock:
            self._devices[dev.path] = dev

    def unplug(self, dev: "SimHidTouch") -> None:
        with self._lock:
            self._devices.pop(dev.path, None)

    def enumerate(self, vendor_id: int = 0, product_id: int = 0) -> list[dict]:
        with self._lock:
            devs = list(self._devices.values())
        return [d.info() for d in devs
                if (not vendor_id or d.vendor_id == vendor_id) and (not product_id or d.product_id == product_id)]

    def find(self, vendor_id: int, product_id: int, serial: str | None) -> "SimHidTouch | None":
        with self._lock:
            for d in self._devices.values():
                if ((not vendor_id or d.vendor_id == vendor_id) and (not product_id or d.product_id == product_id)
                        and (serial is None or d.serial == serial)):
                    return d
        return None

    def find_path(self, path: bytes) -> "SimHidTouch | None":
        with self._lock:
            return self._devices.get(bytes(path))

    def device(self) -> "SimHidHandle":
        return SimHidHandle(self)


class SimHidHandle:
    """One ``hid.device()`` object: open / read / write / close with hidapi's semantics."""

    def __init__(self, bus: SimHidBus) -> None:
        self._bus = bus
        self._dev: SimHidTouch | None = None
        self._queue: collections.deque = collections.deque(maxlen=HIDRAW_QUEUE)
        self._cond = threading.Condition()
        self._nonblocking = False
        self._gone = False

    def open(self, vendor_id: int = 0, product_id: int = 0, serial_number: str | None = None) -> None:
        self._attach(self._bus.find(vendor_id, product_id, serial_number))

    def open_path(self, path: bytes) -> None:
        self._attach(self._bus.find_path(path))

    def _attach(self, dev: "SimHidTouch | None") -> None:
        if dev is None or dev.faults.eperm:
            raise OSError("open failed")
        self._dev = dev
        self._gone = False
        dev._handles.add(self)

    def _push(self, report: bytes) -> None:
        with self._cond:
            self._queue.append(report)
            self._cond.notify()

    def _disconnect(self) -> None:
        with self._cond:
            self._gone = True
            self._cond.notify_all()

    def read(self, max_length: int, timeout_ms: int = 0) -> list[int]:
        if self._dev is None:
            raise ValueError("not open")
        deadline = None if timeout_ms <= 0 else time.monotonic() + timeout_ms / 1000.0
        with self._cond:
            while not self._queue:
                if self._gone:
                    raise OSError("read error")
                if deadline is None and self._nonblocking:
                    return []
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return []
                self._cond.wait(left)
            if self._gone and not self._queue:
                raise OSError("read error")
            return list(self._queue.popleft()[:max_length])

    def write(self, buff) -> int:
        if self._dev is None:
            raise ValueError("not open")
        if self._gone:
            raise OSError("write error")
        return len(buff)

    def set_nonblocking(self, v) -> int:
        self._opened()
        self._nonblocking = bool(v)
        return 0

    def close(self) -> None:
        if self._dev is not None:
            self._dev._handles.discard(self)
            self._dev = None

    def _opened(self) -> "SimHidTouch":
        if self._dev is None:
            raise ValueError("not open")   # cython-hidapi 0.15 on a handle not open
        return self._dev

    def get_serial_number_string(self) -> str:
        return self._opened().serial

    def get_product_string(self) -> str:
        self._opened()
        return "Touch (simulated)"

    def get_manufacturer_string(self) -> str:
        self._opened()
        return "hapticalign"

    def error(self) -> str:
        return ""


class SimHidTouch(SimWorker):
    """The simulated Touch as a HID device on ``bus``; a thread produces reports at ``rate_hz``."""

    _count = 0

    def __init__(self, scenario, bus: SimHidBus, rate_hz: float = 1000.0, faults=None, *,
                 vendor_id: int = TOUCH_VID, product_id: int = TOUCH_PID, serial: str = "SIM0001",
                 seed: int = 0, clock: "str | int" = "scenario", loop: bool = True, joints: bool = True) -> None:
        SimHidTouch._count += 1
        self.bus = bus
        self.faults = parse_faults(faults)
        self.vendor_id, self.product_id, self.serial = vendor_id, product_id, serial
        self.path = f"sim-hidraw{SimHidTouch._count}".encode()
        self._clock = clock
        self.source = FrameSource(scenario, rate_hz, self.faults, seed=seed, loop=loop, joints=joints, hid=True,
                                  skip_late=True)
        self._handles: set = set()
        self._init_worker()
        self.plugged = False
        self.reports_sent = 0

    def info(self) -> dict:
        return {"path": self.path, "vendor_id": self.vendor_id, "product_id": self.product_id,
                "serial_number": self.serial, "release_number": 0x0100, "manufacturer_string": "hapticalign",
                "product_string": "Touch (simulated)", "usage_page": 0xFF00, "usage": 1, "interface_number": 0}

    def replug(self) -> None:
        if not self.plugged:
            self.plugged = True
            self.bus.plug(self)

    def unplug(self) -> None:
        if self.plugged:
            self.plugged = False
            self.bus.unplug(self)
            for h in list(self._handles):
                h._disconnect()
            self._handles.clear()

    thread_name = "sim-hid-touch"

    def _on_start(self) -> None:
        self.source.warm_up()
        self.replug()
        self.started_ns = time.monotonic_ns()
        self.source.clock_offset_ns = self.started_ns if self._clock == "monotonic" else clock_offset(self._clock)
        self.source.start(self.started_ns)

    def _on_stop(self) -> None:
        self.unplug()

    def _run(self) -> None:
        src = self.source
        plan = sorted([(at, "unplug") for at, _ in self.faults.unplug] +
                      [(at + dur, "replug") for at, dur in self.faults.unplug])
        while not self._stop.is_set() and not src.finished:
            now = time.monotonic_ns()
            elapsed = (now - self.started_ns) / 1e9
            while plan and plan[0][0] <= elapsed:
                _, action = plan.pop(0)
                self.unplug() if action == "unplug" else self.replug()
            for report in src.due(now):
                if self.plugged:
                    self.reports_sent += 1
                    for h in list(self._handles):
                        h._push(report)
            src.prepare()   # the next ticks' work, in this tick's idle time
            sleep_until_due(self._stop, src.next_due_ns())
