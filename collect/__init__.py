"""Collect mode (paper §2.3): record what a training set needs while the user moves the stylus freely.

- ``live``: ``Collector``, the station's device and XR streams into one collect-mode MCAP file;
- ``simulated``: simulated collections written as such files;
- ``cli``: ``hapticalign collect``.

A second front end of the station beside the daemon (it never runs a calibration), on the
daemon's configuration, validation and recording format.
"""
