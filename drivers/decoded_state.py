"""The decoded stylus state: the one measured fast path of the device side.

A ``DecodedStylusState`` is a ``core.StylusState`` whose Rotation is built from the wire matrix only
when something asks for it. Decoding a frame into one costs ~1.7 µs; building the scipy Rotation
at once made it ~57 µs (``/work`` timeit of ``Frame.to_state`` against ``Rotation.from_matrix``,
22:38 UTC, load 4), i.e. ~6 % of a core at 1 kHz for states that are mostly only filed and
recorded. ``rotation_cm`` reads the wire matrix back without a Rotation; ``fill_quats`` gives a
batch its quaternions in one scipy call (the recorder's path).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import StylusState


class DecodedStylusState(StylusState):
    """A StylusState whose ``orientation`` Rotation is built from the wire matrix on first access.

    scipy's Rotation constructor costs more than all the rest of decoding together, and at 1 kHz
    most states are only buffered, never looked at; the conversion itself is the same
    (``Rotation.from_matrix`` on the column-major matrix, validated orthonormal on decode).
    Behaves as a StylusState everywhere (fields, equality, ``dataclasses.replace``).
    """

    def __init__(self, device_time_ns, host_time_ns, position, orientation=None, buttons=0, flags=0, sequence=0,
                 joints_rad=None, *, rotation_cm=None) -> None:
        if orientation is None and rotation_cm is None:
            raise ValueError("DecodedStylusState needs an orientation or the wire rotation_cm")
        # one dict update instead of nine frozen-dataclass setattrs: this runs 1000 times a second
        self.__dict__.update(device_time_ns=device_time_ns, host_time_ns=host_time_ns, position=position,
                             _orientation=orientation, _rotation_cm=rotation_cm, buttons=buttons, flags=flags,
                             sequence=sequence, joints_rad=joints_rad)

    @property
    def orientation(self) -> Rotation:
        r = self._orientation
        if r is None:
            m = np.array(self._rotation_cm).reshape(3, 3, order="F")
            r = Rotation.from_matrix(m, assume_valid=True)
            self.__dict__["_orientation"] = r
        return r

    @property
    def quat_xyzw(self) -> tuple:
        """R_D_P as a quaternion (x, y, z, w) of Python floats (scipy's ``as_quat``), kept once computed."""
        q = self.__dict__.get("_quat")
        if q is None:
            q = tuple(self.orientation.as_quat().tolist())
            self.__dict__["_quat"] = q
        return q


def rotation_cm(s: StylusState):
    """R_D_P as 9 column-major numbers: a decoded state's wire matrix as it is (no Rotation built),
    any other state's from its Rotation."""
    rc = s.__dict__.get("_rotation_cm") if isinstance(s, DecodedStylusState) else None
    return rc if rc is not None else s.orientation.as_matrix().reshape(-1, order="F")


def fill_quats(states) -> None:
    """Give many decoded states their ``quat_xyzw`` with one scipy call over their wire matrices
    (the recorder's 1 kHz path: a Rotation per state costs tens of µs, a batch of 20 about the same
    as one). The numbers are those of each state's own ``orientation.as_quat()``."""
    todo = [s for s in states if isinstance(s, DecodedStylusState) and "_quat" not in s.__dict__
            and s._orientation is None and s._rotation_cm is not None]
    if not todo:
        return
    # column-major on the wire: a C-order reshape gives each matrix transposed
    m = np.array([s._rotation_cm for s in todo], dtype=float).reshape(len(todo), 3, 3).transpose(0, 2, 1)
    for s, q in zip(todo, Rotation.from_matrix(m, assume_valid=True).as_quat().tolist()):
        s.__dict__["_quat"] = tuple(q)
