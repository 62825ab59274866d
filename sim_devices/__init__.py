"""hapticalign.sim_devices: the physical-setup simulator and the simulated Touch and headset.

Importing this part registers its ``sim://`` device URLs (``protocol_sim``) with the driver layer,
the way a package extends pyserial's ``serial.protocol_handler_packages``; the
``hapticalign.device_handlers`` entry point (pyproject.toml) imports it for a process that has not.
"""
from hapticalign.drivers import url as _url

if __name__ not in _url.protocol_handler_packages:
    _url.protocol_handler_packages.append(__name__)
