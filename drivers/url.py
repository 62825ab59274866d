"""``open_device(url)``: one call for every transport, the way pyserial's ``serial_for_url`` works.

Schemes: ``hid://`` (handler_hid), ``sim://`` (handler_sim); everything else, including plain
paths, ptys, ``loop://`` and ``socket://``, goes to pyserial (handler_serial). Each handler module
has ``open_url(url, timeout, **options)`` and states its URL format at the top.
"""
from __future__ import annotations

import importlib

from hapticalign.drivers.device import StylusDevice
from hapticalign.errors import DeviceError

HANDLERS = {
    "hid": "hapticalign.drivers.handler_hid",
    "sim": "hapticalign.drivers.handler_sim",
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
