"""Where the whole records of an MCAP file end, by the format's framing alone (MCAP spec: magic,
then records of opcode u8 + length u64 little-endian + body, the footer record, magic again).

The reader uses it to read a file cut short (killed daemon) up to its last whole record; salvage
uses it to decide what of such a file to keep. Neither decodes a record here.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

from mcap.opcode import Opcode

MAGIC = bytes([137, 77, 67, 65, 80, 48, 13, 10])
RECORD_HEAD = 9   # opcode u8 + length u64
_KNOWN_OPCODES = frozenset(int(op) for op in Opcode)


@dataclass(frozen=True)
class Scan:
    """``whole_bytes``: bytes from the start through the last whole record (for a complete file:
    through the closing magic); ``complete``: footer and closing magic are there; ``damage``: why the
    framing is broken before the end (an opcode no MCAP record has, a length that runs past the end
    of a file that does end in magic, a footer without its magic), else None."""

    whole_bytes: int
    complete: bool
    damage: str | None = None


def scan(data: bytes) -> Scan:
    """Walk the record framing of ``data`` (never raises; a file without the magic scans as 0 bytes)."""
    if len(data) < len(MAGIC) or data[: len(MAGIC)] != MAGIC:
        return Scan(0, False, "not an MCAP file (no magic)")
    size, pos = len(data), len(MAGIC)
    while size - pos >= RECORD_HEAD:
        opcode, length = struct.unpack_from("<BQ", data, pos)
        if opcode not in _KNOWN_OPCODES and opcode < 0x80:
            # 0x80..0xFF are reserved for user records; below that, an unknown opcode is damage.
            return Scan(pos, False, f"corrupt record at byte {pos}: opcode {opcode:#04x} is not an MCAP record")
        end = pos + RECORD_HEAD + length
        if end > size:
            if data.endswith(MAGIC) and size > 2 * len(MAGIC):
                return Scan(pos, False, f"corrupt record at byte {pos}: length {length} runs past the end of the file")
            return Scan(pos, False)
        if opcode == Opcode.FOOTER:
            if data[end:end + len(MAGIC)] == MAGIC:
                return Scan(end + len(MAGIC), True)
            return Scan(pos, False, f"corrupt footer at byte {pos}: end magic missing")
        pos = end
    return Scan(pos, False)
