"""``open_device(url)``: one call for every transport, the way pyserial's ``serial_for_url`` works.

Schemes of this layer: ``hid://`` (handler_hid), ``unix://`` (handler_unix: the OpenHaptics
bridge's socket), ``keyed://`` (handler_keyed: a bridge across a network, every frame
authenticated); everything else, including plain paths, ptys, ``loop://`` and ``socket://``,
goes to pyserial (handler_serial). Each handler module has ``open_url(url, timeout, **options)``
(and may have ``check_url(url)``) and states its URL format at the top.

Other parts add schemes as pyserial is extended: a package on ``protocol_handler_packages`` with a
module ``protocol_<scheme>`` handles ``<scheme>://`` (pyserial: ``serial.protocol_handler_packages``
and ``protocol_<scheme>`` modules). ``hapticalign.sim_devices`` puts itself there when imported
(``sim://``). A process that has not imported that part, such as the daemon given ``--device
sim://...``, finds it through the entry point group ``hapticalign.device_handlers`` (name: the
scheme, value: the package to import, pyproject.toml), loaded the first time a scheme is not
found. So this layer never imports a part above it.

``check_url(url)`` tells a URL that can never open (an unknown scheme, a malformed HID id or
socket address) from a device that is merely absent: the first is a configuration error, raised
before anything starts; the second is waited for.
"""
from __future__ import annotations

import importlib
import importlib.metadata
import importlib.util
from types import ModuleType

from hapticalign.drivers.device import StylusDevice
from hapticalign.errors import ConfigError, DeviceError

HANDLERS = {
    "hid": "hapticalign.drivers.handler_hid",
    "unix": "hapticalign.drivers.handler_unix",
    "keyed": "hapticalign.drivers.handler_keyed",
}
DEFAULT_HANDLER = "hapticalign.drivers.handler_serial"
# Packages searched, in order, for a module protocol_<scheme> (extended by the parts that add schemes).
protocol_handler_packages: list[str] = []
ENTRY_POINT_GROUP = "hapticalign.device_handlers"
PYSERIAL_SCHEMES = ("socket", "loop", "rfc2217", "spy")
_looked_up: set[str] = set()  # schemes whose entry points were loaded already


def _registered(scheme: str) -> ModuleType | None:
    for package in list(protocol_handler_packages):
        name = f"{package}.protocol_{scheme}"
        try:
            found = importlib.util.find_spec(name) is not None
        except ModuleNotFoundError as exc:  # the package itself is gone: pyserial skips it too
            if exc.name != package:
                raise
            continue
        if found:
            return importlib.import_module(name)
    return None


def _entry_points(scheme: str | None = None) -> list:
    eps = importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)
    return [ep for ep in eps if scheme is None or ep.name == scheme]


def registered_handler(scheme: str) -> ModuleType | None:
    """The ``protocol_<scheme>`` module another part registered for ``scheme``, or None.

    Looks on ``protocol_handler_packages``, then imports the packages the entry points name for
    ``scheme`` (which put themselves on the list) and looks again. An entry point whose package
    fails to import is a DeviceError naming it."""
    if not scheme.isidentifier():
        return None
    module = _registered(scheme)
    if module is not None or scheme in _looked_up:
        return module
    for ep in _entry_points(scheme):
        try:
            importlib.import_module(ep.value)
        except ImportError as exc:
            raise DeviceError(f"{scheme}://: the handler package {ep.value!r} (entry point {ENTRY_POINT_GROUP}) "
                              f"does not import: {exc}") from None
        if ep.value not in protocol_handler_packages:
            protocol_handler_packages.append(ep.value)
    _looked_up.add(scheme)
    return _registered(scheme)


def open_device(url: str, timeout: float = 0.1, **options) -> StylusDevice:
    """Open a stylus device by URL; ``timeout`` (s) is the default for ``recv``.

    ``options`` go to the handler (e.g. ``hid_module=`` for a simulated hidapi). Raises
    DeviceError (DevicePermissionError when access is denied, naming the fix).
    """
    if not isinstance(url, str) or not url:
        raise DeviceError(f"device URL must be a non-empty string, got {url!r}")
    scheme = url.split("://", 1)[0].lower() if "://" in url else ""
    if scheme in HANDLERS:
        module = importlib.import_module(HANDLERS[scheme])
    else:
        module = (registered_handler(scheme) if scheme else None) or importlib.import_module(DEFAULT_HANDLER)
    return module.open_url(url, timeout, **options)


def check_url(url: str, key: str = "device.url") -> None:
    """Raise ConfigError naming ``key`` when ``url`` can never open, whatever is plugged in.

    Checked: the scheme has a handler (ours or a pyserial URL handler), ``hid://VID:PID`` has two
    hex ids, ``socket://HOST:PORT`` has a port, ``unix://`` an absolute path, ``keyed://`` a port
    and a readable key file that holds a key, a path's query
    options are known. A path that does not exist (yet) passes: the daemon waits for the device.
    """
    if not isinstance(url, str) or not url:
        raise ConfigError(f"{key}: not set; give a device URL (e.g. unix:///run/hapticalign/<station>/touch.sock)")
    if "://" not in url:
        from hapticalign.drivers.handler_serial import check_path_url

        _as_config(key, url, check_path_url)
        return
    scheme = url.split("://", 1)[0].lower()
    if scheme == "hid":
        from hapticalign.drivers.handler_hid import parse_hid_url

        _as_config(key, url, parse_hid_url)
    elif scheme == "unix":
        from hapticalign.drivers.handler_unix import parse_unix_url

        _as_config(key, url, parse_unix_url)
    elif scheme == "keyed":
        from hapticalign.drivers.handler_keyed import check_url as check_keyed_url

        _as_config(key, url, check_keyed_url)
    elif scheme == "socket":
        host, _, port = url.split("://", 1)[1].partition("/")[0].rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise ConfigError(f"{key}: {url!r}: expected socket://HOST:PORT with a port from 1 to 65535")
    elif (handler := _as_config(key, scheme, registered_handler)) is not None:
        if hasattr(handler, "check_url"):
            _as_config(key, url, handler.check_url)
    elif not (scheme.isidentifier() and importlib.util.find_spec(f"serial.urlhandler.protocol_{scheme}")):
        known = sorted(set(HANDLERS) | set(PYSERIAL_SCHEMES) | {ep.name for ep in _entry_points()})
        raise ConfigError(f"{key}: {url!r}: unknown URL scheme {scheme + '://'!r} (known: "
                          f"{', '.join(k + '://' for k in known)}, or a device path such as /dev/ttyACM0; a scheme "
                          f"another part adds needs the package installed, for its {ENTRY_POINT_GROUP} entry point)")


def _as_config(key: str, url: str, parse):
    try:
        return parse(url)
    except DeviceError as exc:
        raise ConfigError(f"{key}: {exc}") from None
