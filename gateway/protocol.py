"""The WebSocket gateway's frames: one JSON text message each, carrying the zenoh API's keys and payloads.

The keys are the zenoh keys without the ``hapticalign/<station>/`` prefix and the payloads are the
zenoh payloads as JSON values, unchanged (docs/zenoh-api.md, docs/clients.md):

    client -> gateway   {"op": "put", "key": "xr/hmd" | "xr/fingertip", "payload": {...hmd.json...}}
                        {"op": "sub", "keys": ["base_pose", "status", "stylus"]}
                        {"op": "get", "key": "status" | "base_pose" | "cmd/<name>", "payload"?: {...}, "id"?: any}
    gateway -> client   {"op": "hello", "station", "prefix", "convention", "put", "sub", "get", "limits"}
                        {"op": "sample", "key": "base_pose", "payload": {...}}
                        {"op": "reply", "key", "id", "ok": {...}} or {..., "err": {...}}
                        {"op": "error", "reason", "message", "key"?, "id"?}
                        {"op": "daemon", "alive": true | false, "message"}   the daemon came or went

An XR payload is checked here exactly as the daemon checks it (``hapticalign.daemon.wire.payloads``:
size cap, strict JSON, schema, finite values, world-range and unit-quaternion checks) so the
sender hears what was wrong, and only payloads the daemon would take are put on zenoh.
"""
from __future__ import annotations

import json
from dataclasses import dataclass

from hapticalign.daemon.wire import payloads
from hapticalign.daemon.wire.payloads import PayloadError

# key -> how the daemon parses it. Not xr/ground_truth nor sim/truth: like the lab's zenoh access
# control (docs/service.md), the gateway takes no simulator or collect-mode keys from the network.
PUT_KEYS = {"xr/hmd": "hmd", "xr/fingertip": "fingertip"}
SUB_KEYS = ("base_pose", "status", "stylus")
COMMANDS = ("start", "cancel", "finish", "reset")
GET_KEYS = ("base_pose", "status") + tuple(f"cmd/{c}" for c in COMMANDS)
# The envelope around a payload: {"op":"put","key":"xr/fingertip","payload":...} and an id.
ENVELOPE_SLACK_BYTES = 1024
# Reasons of an "error" frame beyond the payload reasons (payloads.REASONS).
FRAME_REASONS = ("frame", "unknown_key", "rate_limited", "busy", "zenoh", "daemon_gone")


class FrameError(PayloadError):
    """A frame the gateway did not act on; ``reason`` is one of payloads.REASONS or FRAME_REASONS."""


@dataclass(frozen=True)
class Put:
    key: str
    payload: bytes          # compact JSON, exactly what goes on zenoh


@dataclass(frozen=True)
class Sub:
    keys: tuple


@dataclass(frozen=True)
class Get:
    key: str
    payload: bytes | None
    id: object = None


def parse_frame(text: str | bytes, *, convention: str, max_payload_bytes: int, host_time_ns: int = 0):
    """One client frame -> Put | Sub | Get; FrameError (with ``reason``) naming what is wrong.

    ``convention`` is the daemon's ``xr.world_convention``; the checks that depend on it (a position
    beyond 100 m) are the same in every convention, it is passed so the very parser the daemon
    uses runs here.
    """
    if isinstance(text, (bytes, bytearray)):
        raise FrameError("frame", "binary frames are not used: send JSON as a text frame")
    try:
        obj = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise FrameError("not_json", f"frame is not JSON: {exc}") from None
    if not isinstance(obj, dict) or not isinstance(obj.get("op"), str):
        raise FrameError("frame", 'a frame is a JSON object with "op": "put" | "sub" | "get"')
    op = obj["op"]
    extra = set(obj) - {"op", "key", "keys", "payload", "id"}
    if extra:
        raise FrameError("frame", f"unknown field(s) {sorted(extra)} in a {op!r} frame")
    if op == "put":
        key = obj.get("key")
        schema_name = PUT_KEYS.get(key) if isinstance(key, str) else None
        if schema_name is None:
            raise FrameError("unknown_key", f"put: key {key!r} is not one of {', '.join(PUT_KEYS)}")
        if "payload" not in obj:
            raise FrameError("frame", f"put {key}: no payload")
        raw = _compact(obj["payload"], key)
        try:
            if schema_name == "fingertip":
                payloads.parse_fingertip(raw, convention=convention, host_time_ns=host_time_ns, max_bytes=max_payload_bytes)
            else:
                payloads.parse_hmd(raw, convention=convention, host_time_ns=host_time_ns, max_bytes=max_payload_bytes)
        except PayloadError as exc:
            raise FrameError(exc.reason, f"put {key}: {exc}") from None
        return Put(key, raw)
    if op == "sub":
        keys = obj.get("keys")
        if not isinstance(keys, list) or not keys or not all(isinstance(k, str) for k in keys):
            raise FrameError("frame", f'sub: "keys" must be a non-empty list of {", ".join(SUB_KEYS)}')
        unknown = [k for k in keys if k not in SUB_KEYS]
        if unknown:
            raise FrameError("unknown_key", f"sub: {unknown} not among {', '.join(SUB_KEYS)}")
        return Sub(tuple(dict.fromkeys(keys)))
    if op == "get":
        key = obj.get("key")
        if key not in GET_KEYS:
            raise FrameError("unknown_key", f"get: key {key!r} is not one of {', '.join(GET_KEYS)}")
        raw = None
        if obj.get("payload") is not None:
            if not key.startswith("cmd/"):
                raise FrameError("frame", f"get {key}: takes no payload")
            raw = _compact(obj["payload"], key)
            try:
                payloads.parse_command(raw, max_bytes=max_payload_bytes)
            except PayloadError as exc:
                raise FrameError(exc.reason, f"get {key}: {exc}") from None
        return Get(key, raw, obj.get("id"))
    raise FrameError("frame", f'op {op!r} is not one of "put", "sub", "get"')


def _compact(value, key: str) -> bytes:
    # NaN / Infinity (and 1e999, read as inf) are written as such and refused by the daemon's own
    # strict decoder that follows, with its reason "non_finite".
    try:
        return json.dumps(value, separators=(",", ":")).encode("utf-8")
    except (ValueError, RecursionError) as exc:
        raise FrameError("not_json", f"{key}: payload cannot be written as JSON: {exc}") from None


def sample_frame(key: str, payload: bytes) -> str:
    """The frame for a zenoh sample on ``<prefix>/<key>`` (its JSON payload inlined, not re-parsed)."""
    return '{"op":"sample","key":%s,"payload":%s}' % (json.dumps(key), payload.decode("utf-8"))


def reply_frame(key: str, request_id, *, ok: bytes | None = None, err: bytes | None = None) -> str:
    body = ok if ok is not None else err
    field = "ok" if ok is not None else "err"
    try:
        json.loads(body or b"null")
    except (ValueError, UnicodeDecodeError):   # an error text (zenoh's own) rather than a JSON payload
        body = json.dumps(body.decode("utf-8", errors="replace")).encode()
    return '{"op":"reply","key":%s,"id":%s,"%s":%s}' % (json.dumps(key), json.dumps(request_id), field,
                                                        body.decode("utf-8") if body else "null")


def error_frame(reason: str, message: str, *, key: str | None = None, request_id=None) -> str:
    out = {"op": "error", "reason": reason, "message": message}
    if key is not None:
        out["key"] = key
    if request_id is not None:
        out["id"] = request_id
    return json.dumps(out)


def daemon_frame(alive: bool, message: str) -> str:
    """The frame telling every app that the daemon's liveliness token came (``alive``) or went."""
    return json.dumps({"op": "daemon", "alive": alive, "message": message})
