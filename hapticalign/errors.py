"""The one small exception tree (python-can style): catch ``HapticAlignError`` for everything ours.

Each message names what is wrong (the press and field, the config key, the device URL) so it can
be shown to a user as it is, without a trace.
"""


class HapticAlignError(Exception):
    """Base of every error this package raises on purpose."""


class InputError(HapticAlignError, ValueError):
    """A press, payload or file that cannot be used: message names the item and field."""


class EstimationError(HapticAlignError):
    """Valid input from which no pose can be estimated (degenerate geometry, too many outliers)."""


class ConfigError(HapticAlignError, ValueError):
    """A configuration key that is unknown, of the wrong type or impossible: message names the key."""


class DeviceError(HapticAlignError, OSError):
    """The stylus device cannot be opened or has gone away."""


class DevicePermissionError(DeviceError):
    """The device exists but this user may not open it; message names the fix (udev rule, group)."""


class LinkAuthError(DeviceError):
    """A keyed link whose other end did not prove the station key (a wrong key, or not our bridge):
    refused and counted (``auth_failures``), then tried again like a device that is absent."""


class FrameError(HapticAlignError, ValueError):
    """A corrupt, truncated or unknown stylus frame (counted and skipped by the device layer)."""


class RecordingError(HapticAlignError):
    """A session recording that cannot be written or read (corrupt, truncated, foreign)."""
