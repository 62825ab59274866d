"""hapticalign: markerless alignment of a grounded haptic device with a mixed-reality headset.

Parts (each a folder at the repository root, each imported as ``hapticalign.<part>``):
``core`` shared types, ``conventions`` world conventions, ``sim_devices`` the physical-setup
simulator and simulated hardware, ``models`` the estimators and the network, ``drivers`` the
stylus device layer, ``daemon`` the service, ``bench`` the benchmarks.
"""
__version__ = "0.1.0"
