"""The stylus frame protocol, version 1 (docs/protocol.md is the normative text).

Wire frame (little-endian)::

    0xA5 0x5A | version u8 | length u8 | payload[length] | CRC-32 u32

The CRC is zlib's CRC-32 (IEEE 802.3) over version, length and payload. Payload v1::

    0  u8   content   bit0 joint angles follow, bit1 gimbal angles follow
    1  u8   buttons   bit0 button 1 (grey), bit1 button 2 (white)
    2  u8   status    bit0 in inkwell, bit1 calibrated, bit2 device fault
    3  u8   reserved  0
    4  u32  sequence  +1 per servo tick, wraps at 2**32
    8  i64  device time, ns
    16 f32[3] position, mm, OpenHaptics device axes (HD_CURRENT_TRANSFORM elements 12..14)
    28 f32[9] rotation, column-major (HD_CURRENT_TRANSFORM elements 0,1,2, 4,5,6, 8,9,10)
    64 f32[3] joint angles, rad (HD_CURRENT_JOINT_ANGLES)   if content bit0
    .. f32[3] gimbal angles, rad (HD_CURRENT_GIMBAL_ANGLES) if content bit1

HID carries the same bytes minus the sync: input report id 0x01, 96 bytes including the id,
``id | version | length | payload | CRC | zero padding``.

This module is the one place where millimetres and the column-major matrix become SI:
``Frame.to_state`` returns T_D_P in metres with a scipy Rotation; {D} keeps the OpenHaptics axes.
"""
from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass

import numpy as np

from hapticalign.core import ABSURD_DEVICE_M, Pose, StylusState
from hapticalign.drivers.decoded_state import DecodedStylusState
from hapticalign.errors import FrameError

SYNC = b"\xA5\x5A"
VERSION = 1
HEADER_SIZE = 4
CRC_SIZE = 4

CONTENT_JOINTS = 0x01
CONTENT_GIMBAL = 0x02
BUTTON_1 = 0x01
BUTTON_2 = 0x02
STATUS_INKWELL = 0x01
STATUS_CALIBRATED = 0x02
STATUS_FAULT = 0x04

BASE_PAYLOAD_SIZE = 64
ANGLES_SIZE = 12
PAYLOAD_SIZES = {
    0: BASE_PAYLOAD_SIZE,
    CONTENT_JOINTS: BASE_PAYLOAD_SIZE + ANGLES_SIZE,
    CONTENT_GIMBAL: BASE_PAYLOAD_SIZE + ANGLES_SIZE,
    CONTENT_JOINTS | CONTENT_GIMBAL: BASE_PAYLOAD_SIZE + 2 * ANGLES_SIZE,
}
VALID_LENGTHS = frozenset(PAYLOAD_SIZES.values())
MAX_FRAME_SIZE = HEADER_SIZE + max(VALID_LENGTHS) + CRC_SIZE

HID_REPORT_ID = 0x01
HID_REPORT_SIZE = 96

# A float32 rotation matrix from a real device is orthonormal to ~1e-6; 1e-3 rejects garbage
# that happens to pass the CRC (a buggy emitter) without rejecting honest rounding.
ORTHONORMAL_TOLERANCE = 1e-3
ABSURD_DEVICE_MM = ABSURD_DEVICE_M * 1000.0

_BASE = struct.Struct("<BBBBIq3f9f")
_ANGLES = struct.Struct("<3f")
# one struct per content value: a whole payload in a single unpack
_FULL = {c: struct.Struct("<BBBBIq3f9f" + "3f" * ((size - BASE_PAYLOAD_SIZE) // ANGLES_SIZE))
         for c, size in PAYLOAD_SIZES.items()}
_CRC = struct.Struct("<I")
_HEAD = struct.Struct("<BB")


@dataclass(frozen=True)
class Frame:
    """One decoded frame in wire units: position in mm, rotation as 9 column-major floats."""

    sequence: int
    device_time_ns: int
    position_mm: tuple
    rotation_cm: tuple
    buttons: int = 0
    status: int = 0
    joints_rad: tuple | None = None
    gimbal_rad: tuple | None = None

    def rotation_matrix(self) -> np.ndarray:
        """R_D_P as a 3×3 array (rows × columns), from the column-major wire order."""
        return np.array(self.rotation_cm).reshape(3, 3, order="F")

    def to_state(self, host_time_ns: int) -> StylusState:
        """The SI StylusState: T_D_P in metres, rotation via scipy, joints = arm + gimbal (NaN if absent)."""
        joints = None
        if self.joints_rad is not None or self.gimbal_rad is not None:
            nan3 = (math.nan, math.nan, math.nan)
            joints = np.array((self.joints_rad or nan3) + (self.gimbal_rad or nan3))
        x, y, z = self.position_mm
        return DecodedStylusState(self.device_time_ns, int(host_time_ns), np.array((x * 0.001, y * 0.001, z * 0.001)), None,
                                  self.buttons, self.status, self.sequence, joints, rotation_cm=self.rotation_cm)

    def to_json(self) -> dict:
        out = {
            "sequence": self.sequence,
            "device_time_ns": self.device_time_ns,
            "position_mm": list(self.position_mm),
            "rotation_cm": list(self.rotation_cm),
            "buttons": self.buttons,
            "status": self.status,
        }
        if self.joints_rad is not None:
            out["joints_rad"] = list(self.joints_rad)
        if self.gimbal_rad is not None:
            out["gimbal_rad"] = list(self.gimbal_rad)
        return out

    @classmethod
    def from_json(cls, obj: dict) -> "Frame":
        j, g = obj.get("joints_rad"), obj.get("gimbal_rad")
        return cls(
            sequence=int(obj["sequence"]),
            device_time_ns=int(obj["device_time_ns"]),
            position_mm=tuple(float(v) for v in obj["position_mm"]),
            rotation_cm=tuple(float(v) for v in obj["rotation_cm"]),
            buttons=int(obj.get("buttons", 0)),
            status=int(obj.get("status", 0)),
            joints_rad=None if j is None else tuple(float(v) for v in j),
            gimbal_rad=None if g is None else tuple(float(v) for v in g),
        )


def frame_from_pose(
    sequence: int,
    device_time_ns: int,
    T_D_P: Pose,
    buttons: int = 0,
    status: int = STATUS_CALIBRATED,
    joints_rad=None,
) -> Frame:
    """Build a wire Frame from an SI pose T_D_P (m) and optional 6 joint angles (3 arm + 3 gimbal, rad)."""
    arm = gimbal = None
    if joints_rad is not None:
        j = [float(v) for v in joints_rad]
        arm, gimbal = tuple(j[:3]), tuple(j[3:6]) if len(j) >= 6 else None
    return Frame(
        sequence=sequence & 0xFFFFFFFF,
        device_time_ns=int(device_time_ns),
        position_mm=tuple((np.asarray(T_D_P.translation, dtype=float) * 1000.0).tolist()),
        rotation_cm=tuple(T_D_P.rotation.as_matrix().reshape(-1, order="F").tolist()),
        buttons=buttons,
        status=status,
        joints_rad=arm,
        gimbal_rad=gimbal,
    )


def encode_payload(frame: Frame) -> bytes:
    content = (CONTENT_JOINTS if frame.joints_rad is not None else 0) | (
        CONTENT_GIMBAL if frame.gimbal_rad is not None else 0
    )
    parts = [
        _BASE.pack(
            content,
            frame.buttons & 0xFF,
            frame.status & 0xFF,
            0,
            frame.sequence & 0xFFFFFFFF,
            frame.device_time_ns,
            *frame.position_mm,
            *frame.rotation_cm,
        )
    ]
    if frame.joints_rad is not None:
        parts.append(_ANGLES.pack(*frame.joints_rad))
    if frame.gimbal_rad is not None:
        parts.append(_ANGLES.pack(*frame.gimbal_rad))
    return b"".join(parts)


def _body(frame: Frame) -> bytes:
    """version | length | payload | CRC: what follows the sync on a stream and the id in HID."""
    payload = encode_payload(frame)
    head = _HEAD.pack(VERSION, len(payload))
    return head + payload + _CRC.pack(zlib.crc32(head + payload))


def encode_frame(frame: Frame) -> bytes:
    """The stream form: sync + version + length + payload + CRC."""
    return SYNC + _body(frame)


def encode_hid_report(frame: Frame) -> bytes:
    """The HID input report: id 0x01 followed by the frame without its sync, zero-padded to 96 bytes."""
    body = bytes([HID_REPORT_ID]) + _body(frame)
    return body + bytes(HID_REPORT_SIZE - len(body))


def _frame_dtype(content: int, hid: bool) -> np.dtype:
    """The whole frame as one little-endian record: sync (stream) or report id (HID), header,
    payload as in the module docstring, CRC, and the HID report's zero padding."""
    fields = [("id", "u1")] if hid else [("sync", "S2")]
    fields += [("version", "u1"), ("length", "u1"), ("content", "u1"), ("buttons", "u1"), ("status", "u1"),
               ("reserved", "u1"), ("sequence", "<u4"), ("device_time_ns", "<i8"), ("position_mm", "<f4", (3,)),
               ("rotation_cm", "<f4", (9,))]
    fields += [("angles", "<f4", (3 * bin(content).count("1"),))] if content else []
    fields += [("crc", "<u4")]
    size = (1 if hid else 2) + HEADER_SIZE - 2 + PAYLOAD_SIZES[content] + CRC_SIZE
    if hid:
        fields += [("pad", "V%d" % (HID_REPORT_SIZE - size))]
    return np.dtype(fields)


def encode_frames(sequences, device_times_ns, positions_mm, rotations_cm, buttons, status,
                  joints_rad=None, gimbal_rad=None, hid: bool = False) -> list[bytes]:
    """Many frames at once, byte for byte what ``encode_frame`` (or ``encode_hid_report``) makes
    of each: arrays of N sequences, device times (ns), positions (N, 3) mm, column-major rotations
    (N, 9), buttons, status, and optionally joint and gimbal angles (N, 3) rad. For an emitter at
    1 kHz: one numpy fill and a CRC a frame instead of a struct pack and a Frame a frame."""
    content = (CONTENT_JOINTS if joints_rad is not None else 0) | (CONTENT_GIMBAL if gimbal_rad is not None else 0)
    dt = _frame_dtype(content, hid)
    rec = np.zeros(len(sequences), dtype=dt)
    if hid:
        rec["id"] = HID_REPORT_ID
    else:
        rec["sync"] = SYNC
    rec["version"], rec["length"], rec["content"] = VERSION, PAYLOAD_SIZES[content], content
    rec["buttons"] = np.asarray(buttons, dtype=np.int64) & 0xFF
    rec["status"] = np.asarray(status, dtype=np.int64) & 0xFF
    rec["sequence"] = np.asarray(sequences, dtype=np.int64) & 0xFFFFFFFF
    rec["device_time_ns"] = device_times_ns
    rec["position_mm"] = positions_mm
    rec["rotation_cm"] = rotations_cm
    if content:
        rec["angles"] = np.concatenate([a for a in (joints_rad, gimbal_rad) if a is not None], axis=1)
    raw = rec.tobytes()
    lead = 1 if hid else 2                  # the CRC covers version … payload: after the sync or the id
    crc_at = dt.fields["crc"][1]
    size = dt.itemsize
    crc = np.fromiter((zlib.crc32(raw[i + lead:i + crc_at]) for i in range(0, len(raw), size)),
                      dtype="<u4", count=len(rec))
    rec["crc"] = crc
    raw = rec.tobytes()
    return [raw[i:i + size] for i in range(0, len(raw), size)]


def decode_payload(payload, offset: int = 0, length: int | None = None) -> Frame:
    """Decode and validate a v1 payload (``length`` bytes at ``offset``); FrameError names what is wrong."""
    n = len(payload) - offset if length is None else length
    if n < BASE_PAYLOAD_SIZE:
        raise FrameError(f"payload of {n} bytes is shorter than the {BASE_PAYLOAD_SIZE}-byte v1 base")
    content = payload[offset]
    if content & ~(CONTENT_JOINTS | CONTENT_GIMBAL):
        raise FrameError(f"unknown content bits 0x{content:02x}")
    if PAYLOAD_SIZES[content] != n:
        raise FrameError(f"length {n} does not match content 0x{content:02x} (expected {PAYLOAD_SIZES[content]})")
    v = _FULL[content].unpack_from(payload, offset)
    _, buttons, status, _, seq, t_ns = v[:6]
    pos = v[6:9]
    rot = v[9:18]
    # pure-Python checks: ~10x cheaper than numpy on 9 numbers, and this runs 1000 times a second.
    # A NaN or inf anywhere makes the sum NaN or inf, and float32 values cannot overflow it.
    if not math.isfinite(sum(v[6:])):
        raise FrameError("a position, rotation or angle value is NaN or inf")
    if pos[0] * pos[0] + pos[1] * pos[1] + pos[2] * pos[2] > ABSURD_DEVICE_MM * ABSURD_DEVICE_MM:
        raise FrameError(f"position {pos} mm is outside any Touch workspace")
    if not _is_rotation(rot):
        raise FrameError("rotation is not a proper orthonormal matrix")
    joints = gimbal = None
    if content == CONTENT_JOINTS:
        joints = v[18:21]
    elif content == CONTENT_GIMBAL:
        gimbal = v[18:21]
    elif content:
        joints, gimbal = v[18:21], v[21:24]
    # the frozen dataclass's __init__ sets each field through object.__setattr__; one dict update
    # gives the same Frame for a third of the cost (1 kHz)
    f = _new_frame(Frame)
    f.__dict__.update(sequence=seq, device_time_ns=t_ns, position_mm=pos, rotation_cm=rot, buttons=buttons,
                      status=status, joints_rad=joints, gimbal_rad=gimbal)
    return f


_new_frame = object.__new__


def _is_rotation(c) -> bool:
    """Columns orthonormal within ORTHONORMAL_TOLERANCE and right-handed (det > 0)."""
    a, b, d = c[0:3], c[3:6], c[6:9]
    tol = ORTHONORMAL_TOLERANCE
    for u, w, target in ((a, a, 1.0), (b, b, 1.0), (d, d, 1.0), (a, b, 0.0), (a, d, 0.0), (b, d, 0.0)):
        if abs(u[0] * w[0] + u[1] * w[1] + u[2] * w[2] - target) > tol:
            return False
    # (a x b) . d is the determinant
    return (a[1] * b[2] - a[2] * b[1]) * d[0] + (a[2] * b[0] - a[0] * b[2]) * d[1] + (a[0] * b[1] - a[1] * b[0]) * d[2] > 0


def decode_frame(data) -> Frame:
    """Decode exactly one complete stream frame (sync included); FrameError says why it is not one."""
    data = bytes(data)
    if len(data) < HEADER_SIZE + CRC_SIZE:
        raise FrameError(f"incomplete frame: {len(data)} bytes")
    if data[:2] != SYNC:
        raise FrameError("no sync bytes A5 5A at the start")
    return _decode_body(data[2:])


def _decode_body(body: bytes) -> Frame:
    version, length = body[0], body[1]
    total = 2 + length + CRC_SIZE
    if len(body) < total:
        raise FrameError(f"incomplete frame: {len(body)} of {total} bytes after the sync")
    (crc,) = _CRC.unpack_from(body, 2 + length)
    if zlib.crc32(body[: 2 + length]) != crc:
        raise FrameError("CRC mismatch")
    if version != VERSION:
        raise FrameError(f"unsupported protocol version {version} (this driver reads version {VERSION})")
    return decode_payload(body, 2, length)


def decode_hid_report(report) -> Frame:
    """Decode one HID input report (report id first, as hidapi returns numbered reports)."""
    data = bytes(report)
    if not data:
        raise FrameError("empty HID report")
    if data[0] != HID_REPORT_ID:
        raise FrameError(f"unknown HID report id 0x{data[0]:02x} (expected 0x{HID_REPORT_ID:02x})")
    if len(data) < 3:
        raise FrameError(f"incomplete HID report: {len(data)} bytes")
    return _decode_body(data[1:])


class StreamDecoder:
    """Turns a byte stream into Frames, resynchronising after garbage; never raises for bad bytes.

    Counters: ``frames`` decoded, ``crc_failures`` (a plausible header whose CRC failed),
    ``resyncs`` (runs of bytes discarded to find the next sync), ``bytes_skipped``, ``invalid``
    (CRC-valid frames whose content failed validation), ``unsupported_version``.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._skipping = False
        self.frames = 0
        self.crc_failures = 0
        self.resyncs = 0
        self.bytes_skipped = 0
        self.invalid = 0
        self.unsupported_version = 0
        self.last_error = ""

    def counters(self) -> dict:
        return {
            "frames": self.frames,
            "crc_failures": self.crc_failures,
            "resyncs": self.resyncs,
            "bytes_skipped": self.bytes_skipped,
            "invalid_frames": self.invalid,
            "unsupported_version": self.unsupported_version,
        }

    def _skip(self, n: int) -> None:
        if n <= 0:
            return
        del self._buf[:n]
        self.bytes_skipped += n
        if not self._skipping:
            self._skipping = True
            self.resyncs += 1

    def feed(self, data) -> list[Frame]:
        """Append bytes and return every complete frame now available (possibly none)."""
        buf = self._buf
        buf += data
        out: list[Frame] = []
        while True:
            i = buf.find(SYNC)
            if i < 0:
                # keep a trailing first sync byte: the second may be in the next read
                self._skip(len(buf) - (1 if buf[-1:] == SYNC[:1] else 0))
                return out
            self._skip(i)
            if len(buf) < HEADER_SIZE:
                return out
            version, length = buf[2], buf[3]
            if (version == VERSION and length not in VALID_LENGTHS) or length < 8:
                self._skip(1)
                continue
            total = HEADER_SIZE + length + CRC_SIZE
            if len(buf) < total:
                return out
            (crc,) = _CRC.unpack_from(buf, HEADER_SIZE + length)
            if zlib.crc32(buf[2 : HEADER_SIZE + length]) != crc:
                self.crc_failures += 1
                self.last_error = "CRC mismatch"
                self._skip(1)
                continue
            if version != VERSION:
                self.unsupported_version += 1
                self.last_error = f"unsupported protocol version {version}"
                del buf[:total]
                continue
            try:
                frame = decode_payload(buf, HEADER_SIZE, length)
            except FrameError as exc:
                self.invalid += 1
                self.last_error = str(exc)
                del buf[:total]
                continue
            del buf[:total]
            self._skipping = False
            self.frames += 1
            out.append(frame)
