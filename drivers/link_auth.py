"""The keyed link (docs/protocol.md, "Keyed link"): the daemon's side of the handshake, and the
check of every record. Pure bytes in, bytes out; the socket is ``handler_keyed``'s. The bridge's
side is drivers/bridge/link_auth.c; both are held to RFC 4231 and to each other by the tests.

::

    bridge -> daemon  HELLO   b"HAL1" | nonce_b (16 random bytes)
    daemon -> bridge  ANSWER  b"HAL1" | nonce_d (16) | HMAC(K, b"hapticalign link v1 daemon" | nonce_b | nonce_d)[:16]
    bridge -> daemon  PROOF   HMAC(K, b"hapticalign link v1 bridge" | nonce_b | nonce_d)[:16]
    session key       S = HMAC(K, b"hapticalign link v1 session" | nonce_b | nonce_d)
    records           frame (A5 5A .. CRC) | counter u64 LE (0, 1, ...) | HMAC(S, frame | counter)[:16]

K is the station's 32-byte bridge key (a file of 64 hex digits, ``hapticalign keys``). Fresh
nonces from both sides make S new on every connection, so a record from an earlier connection
fails its tag (counted *forged*); one repeated within a connection has a counter already seen
(counted *replayed*).
"""
from __future__ import annotations

import hashlib
import hmac
import os
import stat
import struct
import zlib
from pathlib import Path

from hapticalign.drivers.protocol import (CRC_SIZE, HEADER_SIZE, SYNC, VALID_LENGTHS, VERSION, Frame, StreamDecoder,
                                          decode_payload)
from hapticalign.errors import DeviceError, FrameError, LinkAuthError

MAGIC = b"HAL1"
KEY_SIZE = 32
NONCE_SIZE = 16
TAG_SIZE = 16          # HMAC-SHA256 truncated to 128 bits (RFC 2104 section 5: at least half the output)
COUNTER_SIZE = 8
HELLO_SIZE = len(MAGIC) + NONCE_SIZE
ANSWER_SIZE = len(MAGIC) + NONCE_SIZE + TAG_SIZE
PROOF_SIZE = TAG_SIZE
RECORD_EXTRA = COUNTER_SIZE + TAG_SIZE
LABEL_DAEMON = b"hapticalign link v1 daemon"
LABEL_BRIDGE = b"hapticalign link v1 bridge"
LABEL_SESSION = b"hapticalign link v1 session"
_COUNTER = struct.Struct("<Q")
_CRC = struct.Struct("<I")


def hmac_sha256(key: bytes, message: bytes) -> bytes:
    """HMAC-SHA256 (RFC 2104 with FIPS 180-4's SHA-256), the whole 32 bytes."""
    return hmac.new(key, message, hashlib.sha256).digest()


def parse_key(text: str, where: str) -> bytes:
    """The 32-byte key in ``text`` (64 hex digits, whitespace around allowed); DeviceError naming ``where``."""
    digits = text.strip()
    if len(digits) != 2 * KEY_SIZE:
        raise DeviceError(f"{where}: a bridge key is {2 * KEY_SIZE} hex digits (32 bytes), this holds {len(digits)} characters")
    try:
        return bytes.fromhex(digits)
    except ValueError:
        raise DeviceError(f"{where}: the bridge key is not hex digits") from None


def load_key(path: str | os.PathLike) -> bytes:
    """The bridge key from its file; DeviceError naming the file when it is unreadable, malformed
    or readable by others (a key anyone on the machine can read keys nothing)."""
    p = Path(path)
    try:
        mode = p.stat().st_mode
        text = p.read_text()
    except OSError as exc:
        raise DeviceError(f"{p}: cannot read the bridge key: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise DeviceError(f"{p}: the bridge key is not text (64 hex digits)") from None
    if mode & stat.S_IROTH:
        raise DeviceError(f"{p}: the bridge key is readable by every user: chmod o-r {p} (0600 or 0640)")
    return parse_key(text, str(p))


def format_key(key: bytes) -> str:
    """The key file's text."""
    if len(key) != KEY_SIZE:
        raise ValueError(f"a bridge key is {KEY_SIZE} bytes, got {len(key)}")
    return key.hex() + "\n"


class Handshake:
    """The daemon's side: ``answer(hello)`` gives the ANSWER to send, ``finish(proof)`` the session key."""

    def __init__(self, key: bytes, nonce_d: bytes | None = None) -> None:
        if len(key) != KEY_SIZE:
            raise ValueError(f"a bridge key is {KEY_SIZE} bytes, got {len(key)}")
        self._key = key
        self.nonce_d = os.urandom(NONCE_SIZE) if nonce_d is None else nonce_d
        self.nonce_b = b""

    def _mac(self, label: bytes) -> bytes:
        return hmac_sha256(self._key, label + self.nonce_b + self.nonce_d)

    def answer(self, hello: bytes) -> bytes:
        """ANSWER to the bridge's HELLO; LinkAuthError when HELLO is not one (a keyless bridge sends frames)."""
        if len(hello) != HELLO_SIZE or hello[: len(MAGIC)] != MAGIC:
            what = "stylus frames without a handshake (a keyless bridge: give it --key)" if hello[:2] == SYNC else \
                f"{hello[:4]!r}, not a keyed bridge's hello"
            raise LinkAuthError(f"the link's first bytes are {what}")
        self.nonce_b = hello[len(MAGIC):]
        return MAGIC + self.nonce_d + self._mac(LABEL_DAEMON)[:TAG_SIZE]

    def finish(self, proof: bytes) -> bytes:
        """The session key once the bridge's PROOF checks; LinkAuthError when it was made with another key."""
        if not hmac.compare_digest(proof, self._mac(LABEL_BRIDGE)[:TAG_SIZE]):
            raise LinkAuthError("the bridge's proof was not made with the station key (a wrong key on one side, or an "
                                "impostor)")
        return self._mac(LABEL_SESSION)


class KeyedStreamDecoder(StreamDecoder):
    """Records from a keyed link to Frames: a frame reaches the decoder only with a good tag and a
    counter above every one seen on this connection. Never raises for bad bytes.

    Counters as ``protocol.StreamDecoder``'s (its buffer, resync and counting are this one's) plus
    ``forged_frames`` (a well-formed frame, CRC right, whose tag is not the session key's:
    injected, altered, or replayed from an earlier connection) and ``replayed_frames`` (a good
    tag on a counter already seen).
    """

    def __init__(self, session_key: bytes) -> None:
        super().__init__()
        self._key = session_key
        self._next_counter = 0
        self.forged = self.replayed = 0

    def counters(self) -> dict:
        return {**super().counters(), "forged_frames": self.forged, "replayed_frames": self.replayed}

    def feed(self, data) -> list[Frame]:
        """Append bytes; every authentic new frame now complete (possibly none)."""
        buf = self._buf
        buf += data
        out: list[Frame] = []
        while True:
            i = buf.find(SYNC)
            if i < 0:
                self._skip(len(buf) - (1 if buf[-1:] == SYNC[:1] else 0))
                return out
            self._skip(i)
            if len(buf) < HEADER_SIZE:
                return out
            length = buf[3]
            if length not in VALID_LENGTHS:
                self._skip(1)
                continue
            frame_end = HEADER_SIZE + length + CRC_SIZE
            total = frame_end + RECORD_EXTRA
            if len(buf) < total:
                return out
            body = bytes(buf[: frame_end + COUNTER_SIZE])
            crc_ok = zlib.crc32(body[2: HEADER_SIZE + length]) == _CRC.unpack_from(body, HEADER_SIZE + length)[0]
            if not hmac.compare_digest(hmac_sha256(self._key, body)[:TAG_SIZE], bytes(buf[frame_end + COUNTER_SIZE: total])):
                if crc_ok:   # a whole frame someone made without the session key: refuse it whole
                    self.forged += 1
                    self.last_error = "a frame whose tag is not the session key's (forged or from another connection)"
                    del buf[:total]
                else:        # line noise, or a false sync: look one byte on
                    self.crc_failures += 1
                    self._skip(1)
                continue
            del buf[:total]
            (counter,) = _COUNTER.unpack_from(body, frame_end)
            if counter < self._next_counter:
                self.replayed += 1
                self.last_error = f"a replayed frame (link counter {counter}, already past {self._next_counter - 1})"
                continue
            self._next_counter = counter + 1
            self._skipping = False
            if not crc_ok:   # authentic but corrupt: the bridge's encoder, not the network
                self.crc_failures += 1
                continue
            if body[2] != VERSION:
                self.unsupported_version += 1
                continue
            try:
                frame = decode_payload(body, HEADER_SIZE, length)
            except FrameError as exc:
                self.invalid += 1
                self.last_error = str(exc)
                continue
            self.frames += 1
            out.append(frame)
