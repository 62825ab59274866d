"""hapticalign: markerless alignment of a grounded haptic device with a mixed-reality headset.

This package's own modules are the core (shared types, ``conventions``, errors, the zenoh config
builder, the recording format, the CLI dispatcher). The parts, each a folder at the repository
root imported as ``hapticalign.<part>``, stack on it: ``drivers`` the stylus device layer and
``models`` the estimators and the network; ``daemon`` the service; ``gateway`` the WebSocket
bridge; ``sim_devices`` the physical-setup simulator and simulated hardware; ``demo`` and
``bench`` on top (DEVELOPERS.md, "Layering").
"""
__version__ = "0.1.0"
