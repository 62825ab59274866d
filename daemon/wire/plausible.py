"""Values that pass the schema and the unit checks but that no calibration station produces.

The payload checks (``payloads``) refuse what cannot be a measurement: non-finite numbers,
positions beyond 100 m (``core.ABSURD_WORLD_M``, millimetres sent as metres), quaternions off
unit norm. This adds what cannot be *this* measurement: the headset and the fingertip of a user
pressing a stylus on a desk sit within a room. The XR app's world origin is where its reference
space puts it (OpenXR STAGE: the centre of the play area; LOCAL: where the head was at start), so
the limit is generous, a large lab's extent, not an arm's reach.
"""
from __future__ import annotations

import math

from hapticalign.daemon.wire.payloads import PayloadError, WorldSample

# A large lab's extent from its tracking origin (m). Beyond it a sample is refused as "range".
PLAUSIBLE_WORLD_M = 20.0


def check_sample(ws: WorldSample, limit_m: float = PLAUSIBLE_WORLD_M) -> PayloadError | None:
    """None when ``ws`` is plausible, else the PayloadError (reason ``range``) naming the field.
    An untracked fingertip's position is never used and is not judged."""
    if not ws.tracked:
        return None
    p = ws.position
    d = math.sqrt(float(p[0]) ** 2 + float(p[1]) ** 2 + float(p[2]) ** 2)
    if d > limit_m:
        return PayloadError("range", f"position is {d:.1f} m from the world origin; a station's samples lie within "
                                     f"{limit_m:g} m of it")
    return None
