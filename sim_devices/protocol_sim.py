"""``sim://``: an in-process simulated Touch for ``open_device``. Frames come from the
physical-setup simulator's scripted user, are encoded and decoded through the real protocol code
and paced in real time (no pty, no thread).

URL format:  sim://[?seed=N][&rate=HZ][&faults=SPEC][&clock=scenario|monotonic|wall][&placement=NAME]
             [&n_presses=N][&joints=0|1]
Example:     open_device("sim://?seed=3&rate=1000&faults=garbage=0.01;bitflip=0.001")

Inside the URL, separate fault items with ';' (',' works too when the URL is quoted whole).
Faults: garbage, bitflip, truncate, drop, stall (see hapticalign.sim_devices.touch.faults);
unplug and eperm need a port and live in ``hapticalign sim touch --pty``.

The driver layer never imports this module by name: ``hapticalign.sim_devices`` puts itself on
``hapticalign.drivers.url.protocol_handler_packages`` (as pyserial's URL handlers are found through
``serial.protocol_handler_packages``), and a process that has not imported it finds it through the
``hapticalign.device_handlers`` entry point (docs/drivers.md).
"""
from __future__ import annotations

import time
import urllib.parse

from hapticalign.drivers.device import StreamDevice
from hapticalign.errors import ConfigError, DeviceError
from hapticalign.sim_devices.physical import Scenario
from hapticalign.sim_devices.touch import FrameSource, clock_offset, parse_faults
from hapticalign.sim_devices.touch.pty_touch import CLOCKS

OPTIONS = {"seed", "rate", "faults", "clock", "placement", "n_presses", "joints"}


def parse_sim_url(url: str) -> dict:
    """The options of a ``sim://`` URL as typed values (seed, rate Hz, faults, clock, joints,
    scenario kwargs); DeviceError names an unknown option, a bad value or a fault that needs a port."""
    # split by hand: parse_qs would turn the '+' of stall=AT+DUR into a space
    q = {}
    for item in filter(None, urllib.parse.urlsplit(url).query.split("&")):
        key, _, value = item.partition("=")
        q[urllib.parse.unquote(key)] = urllib.parse.unquote(value)
    unknown = set(q) - OPTIONS
    if unknown:
        raise DeviceError(f"{url}: unknown option(s) {', '.join(sorted(unknown))} (known: {', '.join(sorted(OPTIONS))})")
    try:
        out = {
            "seed": int(q.get("seed", 0)),
            "rate": float(q.get("rate", 1000)),
            "faults": parse_faults(q.get("faults", "").replace(";", ",")),
            "clock": q.get("clock", "scenario"),
            "joints": q.get("joints", "1") not in ("0", "false", "no"),
            "scenario_kwargs": {},
        }
        if "placement" in q:
            out["scenario_kwargs"]["placement"] = q["placement"]
        if "n_presses" in q:
            out["scenario_kwargs"]["n_presses"] = int(q["n_presses"])
    except (ValueError, ConfigError) as exc:
        raise DeviceError(f"{url}: {exc}") from None
    if out["clock"] not in CLOCKS:
        raise DeviceError(f"{url}: clock must be one of {', '.join(CLOCKS)}, got {out['clock']!r}")
    if out["faults"].unplug or out["faults"].eperm:
        raise DeviceError(f"{url}: unplug and eperm need a port: use `hapticalign sim touch --pty --faults ...`")
    return out


class SimDevice(StreamDevice):
    """Generates the bytes due by now on each read, so decode cost and timing are the real ones."""

    def __init__(self, url: str, timeout: float = 0.1, scenario=None) -> None:
        super().__init__(url, timeout)
        o = parse_sim_url(url)
        if scenario is None:
            scenario = Scenario(o["seed"], **o["scenario_kwargs"])
        self.source = FrameSource(scenario, o["rate"], o["faults"], seed=o["seed"], joints=o["joints"],
                                  clock_offset_ns=clock_offset(o["clock"]))
        self.source.start(time.monotonic_ns())

    def _read(self, timeout: float) -> bytes:
        if self.source.finished:
            raise DeviceError(f"{self.url}: the scenario has ended")
        chunks = self.source.due(time.monotonic_ns())
        if chunks:
            return b"".join(chunks)
        wait = (self.source.next_due_ns() - time.monotonic_ns()) / 1e9
        time.sleep(max(0.0, min(wait, timeout)))
        return b"".join(self.source.due(time.monotonic_ns()))


def open_url(url: str, timeout: float = 0.1, **options) -> SimDevice:
    return SimDevice(url, timeout, scenario=options.get("scenario"))


def check_url(url: str) -> None:
    """Raise DeviceError when ``url`` can never open (``hapticalign.drivers.url.check_url``)."""
    parse_sim_url(url)
