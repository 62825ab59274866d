"""hapticalign.drivers: the stylus device layer.

``open_device(url)`` opens any transport (serial path, pty, loop://, socket://, hid://, unix://, keyed://,
and sim://, which ``hapticalign.sim_devices`` registers) and returns a ``StylusDevice`` whose ``recv`` gives ``core.StylusState`` in SI units and {D};
``DeviceReader`` keeps one open on a thread, with reconnects, debounced ``ButtonEvent``s,
``ConnectionEvent``s, a history of recent states (``history``: ``drivers.history.StylusHistory``) and counters. The wire format is in
``hapticalign.drivers.protocol`` and docs/protocol.md.
"""
from hapticalign.drivers.device import StreamDevice, StylusDevice
from hapticalign.drivers.events import ButtonEdge, ButtonEvent, ConnectionEvent
from hapticalign.drivers.reader import DeviceReader
from hapticalign.drivers.url import open_device

__all__ = ["open_device", "DeviceReader", "ButtonEvent", "ButtonEdge", "ConnectionEvent", "StylusDevice", "StreamDevice"]
