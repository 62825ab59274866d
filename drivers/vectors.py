"""Builds docs/protocol-vectors.json: hex bytes -> decoded fields (or the error), shared by the
Python tests and the C encoder test (drivers/bridge/test_frame_encoder.c).

    python -m hapticalign.drivers.vectors --write docs/protocol-vectors.json   # rebuild
    python -m hapticalign.drivers.vectors --check docs/protocol-vectors.json   # exit 1 if stale

Float fields are float32 values written exactly (as their float64 expansion), so a C ``strtod``
then a cast to ``float`` gives the same bits as Python's struct ``f``.
"""
from __future__ import annotations

import argparse
import json
import struct
import sys
import zlib

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.drivers import protocol as p


def f32(values) -> tuple:
    return tuple(struct.unpack(f"<{len(values)}f", struct.pack(f"<{len(values)}f", *values)))


def frame(seq, t, pos, rot_cm, buttons=0, status=p.STATUS_CALIBRATED, joints=None, gimbal=None) -> p.Frame:
    return p.Frame(seq, t, f32(pos), f32(rot_cm), buttons, status,
                   None if joints is None else f32(joints), None if gimbal is None else f32(gimbal))


def raw_frame(version: int, payload: bytes) -> bytes:
    head = bytes([version, len(payload)])
    return p.SYNC + head + payload + struct.pack("<I", zlib.crc32(head + payload))


IDENTITY = (1, 0, 0, 0, 1, 0, 0, 0, 1)
ROT_Y90 = tuple(Rotation.from_euler("y", 90, degrees=True).as_matrix().round(12).reshape(-1, order="F"))
GENERAL = tuple(Rotation.from_euler("zyx", [30, -20, 65], degrees=True).as_matrix().reshape(-1, order="F"))


def build() -> dict:
    valid = [
        ("home_inkwell", "stylus in the inkwell at the measured home position, identity rotation",
         frame(0, 0, (0.0, -65.51, -88.11), IDENTITY, 0, p.STATUS_INKWELL | p.STATUS_CALIBRATED)),
        ("button1_rotated", "button 1 held, stylus turned 90 deg about +y (column-major matters)",
         frame(1, 1_000_000, (12.5, 30.25, -4.0), ROT_Y90, p.BUTTON_1)),
        ("both_buttons_joints", "both buttons, joint angles present, gimbal absent",
         frame(2, 2_000_000, (-100.0, 50.0, 20.0), GENERAL, p.BUTTON_1 | p.BUTTON_2, p.STATUS_CALIBRATED,
               joints=(0.1, 0.5, 0.25))),
        ("joints_and_gimbal", "joint and gimbal angles present (88-byte payload)",
         frame(3, 3_000_000, (215.0, 203.0, 95.0), GENERAL, 0, p.STATUS_CALIBRATED,
               joints=(-0.98, 1.75, -0.81), gimbal=(4.5, -0.5, 2.58))),
        ("gimbal_only", "gimbal angles without joint angles",
         frame(4, 4_000_000, (-215.0, -112.0, -123.0), IDENTITY, 0, p.STATUS_CALIBRATED, gimbal=(3.92, 1.75, -2.58))),
        ("sequence_wrap", "last sequence number before the wrap, large device time",
         frame(0xFFFFFFFF, 2**62, (1.0, 2.0, 3.0), IDENTITY)),
        ("max_time_fault", "largest int64 device time, device-fault status, not calibrated",
         frame(5, 2**63 - 1, (0.0, 0.0, 0.0), ROT_Y90, 0, p.STATUS_FAULT)),
        ("negative_time", "a negative device time (a clock offset before the epoch) is legal",
         frame(6, -1_000_000_000, (0.5, -0.5, 0.25), IDENTITY)),
    ]
    vectors = []
    for name, text, fr in valid:
        vectors.append({"name": name, "description": text, "kind": "frame", "hex": p.encode_frame(fr).hex(),
                        "fields": fr.to_json()})
    hid_fr = valid[3][2]
    vectors.append({"name": "hid_joints_and_gimbal", "description": "the joints_and_gimbal frame as a HID report",
                    "kind": "hid", "hex": p.encode_hid_report(hid_fr).hex(), "fields": hid_fr.to_json()})
    base = bytearray(p.encode_frame(valid[0][2]))
    flipped = bytearray(base)
    flipped[20] ^= 0x10
    payload0 = p.encode_payload(valid[0][2])
    nan_payload = bytearray(payload0)
    nan_payload[16:20] = struct.pack("<f", float("nan"))
    scaled = bytearray(payload0)
    scaled[28:64] = struct.pack("<9f", *(2.0 * v for v in IDENTITY))
    mirrored = bytearray(payload0)
    mirrored[28:64] = struct.pack("<9f", -1, 0, 0, 0, 1, 0, 0, 0, 1)
    far = bytearray(payload0)
    far[16:28] = struct.pack("<3f", 2000.0, 0.0, 0.0)
    reserved = bytearray(payload0)
    reserved[0] = 0x04
    bad_len = payload0 + b"\x00"
    hid_bad_id = bytearray(p.encode_hid_report(hid_fr))
    hid_bad_id[0] = 0x02
    errors = [
        ("crc_bitflip", "home_inkwell with one payload bit flipped", "frame", bytes(flipped), "CRC mismatch"),
        ("truncated", "home_inkwell cut after 40 bytes", "frame", bytes(base[:40]), "incomplete"),
        ("no_sync", "home_inkwell without its first byte", "frame", bytes(base[1:]), "sync"),
        ("unsupported_version", "version 2 frame with a valid CRC", "frame", raw_frame(2, payload0),
         "unsupported protocol version 2"),
        ("length_mismatch", "65-byte payload, valid CRC", "frame", raw_frame(1, bad_len), "does not match content"),
        ("reserved_content_bit", "content bit 2 set", "frame", raw_frame(1, bytes(reserved)), "unknown content bits"),
        ("nan_position", "NaN in position, valid CRC", "frame", raw_frame(1, bytes(nan_payload)), "NaN"),
        ("not_a_rotation", "rotation scaled by 2, valid CRC", "frame", raw_frame(1, bytes(scaled)), "orthonormal"),
        ("mirror_rotation", "a reflection (det -1), valid CRC", "frame", raw_frame(1, bytes(mirrored)), "orthonormal"),
        ("absurd_position", "2 m from the inkwell, valid CRC", "frame", raw_frame(1, bytes(far)), "workspace"),
        ("hid_wrong_report_id", "HID report with id 0x02", "hid", bytes(hid_bad_id), "report id"),
    ]
    for name, text, kind, data, err in errors:
        vectors.append({"name": name, "description": text, "kind": kind, "hex": data.hex(), "error": err})
    garbage = bytes(np.random.default_rng(7).integers(0, 256, 37, dtype=np.uint8))
    stream = (garbage + p.encode_frame(valid[1][2]) + bytes(base[:30]) + p.encode_frame(valid[2][2])
              + b"\xa5" + p.encode_frame(valid[3][2]) + bytes(flipped) + p.encode_frame(valid[4][2]) + b"\xa5")
    vectors.append({"name": "stream_resync", "kind": "stream",
                    "description": "garbage, frame 1, a truncated frame, frame 2, a lone A5, frame 3, a corrupt frame, "
                                   "frame 4, a trailing A5: the decoder yields sequences 1, 2, 3, 4",
                    "hex": stream.hex(), "sequences": [1, 2, 3, 4]})
    return {
        "protocol": "hapticalign stylus frame",
        "version": p.VERSION,
        "crc": "CRC-32/ISO-HDLC (zlib.crc32) over version, length, payload; little-endian",
        "hid_report_id": p.HID_REPORT_ID,
        "hid_report_size": p.HID_REPORT_SIZE,
        "vectors": vectors,
    }


def render() -> str:
    return json.dumps(build(), indent=1) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--write", metavar="PATH")
    g.add_argument("--check", metavar="PATH")
    args = ap.parse_args(argv)
    text = render()
    if args.write:
        with open(args.write, "w") as fh:
            fh.write(text)
        return 0
    with open(args.check) as fh:
        if fh.read() != text:
            print(f"{args.check} is stale: rebuild with --write", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
