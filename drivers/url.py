"""``open_device(url)``: one call for every transport, the way pyserial's ``serial_for_url`` works.

Schemes: ``hid://`` (handler_hid), ``sim://`` (handler_sim), ``unix://`` (handler_unix: the
OpenHaptics bridge's socket); everything else, including plain paths, ptys, ``loop://`` and
``socket://``, goes to pyserial (handler_serial). Each handler module has
``open_url(url, timeout, **options)`` and states its URL format at the top.

``check_url(url)`` tells a URL that can never open (an unknown scheme, a malformed HID id or
socket address) from a device that is merely absent: the first is a configuration error, raised
before anything starts; the second is waited for.
"""
from __future__ import annotations

import importlib
import importlib.util

from hapticalign.drivers.device import StylusDevice
from hapticalign.errors import ConfigError, DeviceError

HANDLERS = {
    "hid": "hapticalign.drivers.handler_hid",
    "sim": "hapticalign.drivers.handler_sim",
    "unix": "hapticalign.drivers.handler_unix",
}
DEFAULT_HANDLER = "hapticalign.drivers.handler_serial"


def open_device(url: str, timeout: float = 0.1, **options) -> StylusDevice:
    """Open a stylus device by URL; ``timeout`` (s) is the default for ``recv``.

    ``options`` go to the handler (e.g. ``hid_module=`` for a simulated hidapi). Raises
    DeviceError (DevicePermissionError when access is denied, naming the fix).
    """
    if not isinstance(url, str) or not url:
        raise DeviceError(f"device URL must be a non-empty string, got {url!r}")
    scheme = url.split("://", 1)[0].lower() if "://" in url else ""
    module = importlib.import_module(HANDLERS.get(scheme, DEFAULT_HANDLER))
    return module.open_url(url, timeout, **options)


def check_url(url: str, key: str = "device.url") -> None:
    """Raise ConfigError naming ``key`` when ``url`` can never open, whatever is plugged in.

    Checked: the scheme has a handler (ours or a pyserial URL handler), ``hid://VID:PID`` has two
    hex ids, ``socket://HOST:PORT`` has a port, ``unix://`` an absolute path, a path's query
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
    elif scheme == "sim":
        return
    elif scheme == "socket":
        host, _, port = url.split("://", 1)[1].partition("/")[0].rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise ConfigError(f"{key}: {url!r}: expected socket://HOST:PORT with a port from 1 to 65535")
    elif not (scheme.isidentifier() and importlib.util.find_spec(f"serial.urlhandler.protocol_{scheme}")):
        known = sorted(set(HANDLERS) | {"socket", "loop", "rfc2217", "spy"})
        raise ConfigError(f"{key}: {url!r}: unknown URL scheme {scheme + '://'!r} (known: "
                          f"{', '.join(k + '://' for k in known)}, or a device path such as /dev/ttyACM0)")


def _as_config(key: str, url: str, parse) -> None:
    try:
        parse(url)
    except DeviceError as exc:
        raise ConfigError(f"{key}: {exc}") from None
