"""One MCAP file per calibration session, written with the mcap library's own writer.

Every channel is JSON-encoded with a JSON Schema registered on first use of its topic; a later
write to the same topic with another schema is refused (RecordingError), as foxglove/mcap writers
do. Poses also go out as the Foxglove well-known ``foxglove.PoseInFrame`` on their own topic plus
a ``foxglove.FrameTransform`` on ``/tf``, so a session opens in Foxglove with a 3D view.

Crash safety: a background thread closes the open chunk and flushes the file (``Writer.flush``,
then ``os.fsync``) at least twice per ``flush_interval_s``, so a SIGKILL or a crash loses at most
the last ``flush_interval_s`` of data; ``close()`` (call it from a SIGTERM handler) writes the
summary and index. With an mcap library older than ``Writer.flush`` the recorder writes
un-chunked records straight to the file and flushes the file object on the same timer instead.

Times: ``log_time_ns`` is whatever clock the caller logs on (the daemon uses host monotonic ns);
message fields keep both device and host times where the message has them. When the session
metadata has ``log_time_offset_ns`` (the daemon gives Unix-epoch ns minus host monotonic ns), it is
added to every MCAP log and publish time and to the Foxglove messages' own timestamps, so the file
shows real dates in Foxglove while the payloads keep their monotonic stamps; the reader
(``recording.reader``) subtracts it again.
"""
from __future__ import annotations

import io
import json
import logging
import math
import os
import socket
import threading
import time
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from hapticalign import __version__
from hapticalign.core import Pose
from hapticalign import schemas
from hapticalign.recording import foxglove
from hapticalign.recording.foxglove_scene import SCENE_UPDATE, SCENE_UPDATE_SCHEMA
from hapticalign.errors import RecordingError
from hapticalign.threads import named_thread

log = logging.getLogger(__name__)

# Written first, outside any chunk, so even a file cut short names its session and provenance.
SESSION_METADATA_NAME = "hapticalign.session"
# In that record: what was added to the caller's log times (ns); absent or 0 in older files.
LOG_TIME_OFFSET_KEY = "log_time_offset_ns"
PROFILE = ""  # no ROS profile: plain JSON channels
LIBRARY = f"hapticalign/{__version__}"
# Chunks close on the timer long before this; the size bound only caps memory in a burst.
CHUNK_SIZE_BYTES = 4 * 1024 * 1024
_WRITER_HAS_FLUSH = callable(getattr(Writer, "flush", None))


def _json_default(value: Any):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Pose):
        return value.to_json()
    if isinstance(value, (set, tuple)):
        return list(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def encode_json(message: Any, what: str) -> bytes:
    """Compact UTF-8 JSON; NaN/inf and unserialisable values raise RecordingError naming ``what``."""
    try:
        return json.dumps(message, separators=(",", ":"), allow_nan=False, default=_json_default).encode()
    except ValueError as exc:
        raise RecordingError(f"{what}: message has NaN or inf ({exc}); not valid JSON") from None
    except TypeError as exc:
        raise RecordingError(f"{what}: {exc}") from None


def _metadata_strings(metadata: dict) -> dict[str, str]:
    """MCAP metadata values are strings: strings stay as they are, anything else is JSON."""
    out: dict[str, str] = {}
    for key, value in metadata.items():
        if not isinstance(key, str):
            raise RecordingError(f"metadata key {key!r} is not a string")
        out[key] = value if isinstance(value, str) else encode_json(value, f"metadata {key!r}").decode()
    return out


def named_schema_bytes(name: str) -> bytes:
    """The schema data a recorder registers for the schema ``name``, byte for byte (for the live view)."""
    known = {**schemas.packaged(), **foxglove.SCHEMAS, SCENE_UPDATE: SCENE_UPDATE_SCHEMA}
    return json.dumps(known.get(name, {"title": name, "type": "object"}), sort_keys=True, separators=(",", ":")).encode()


class SessionRecorder:
    """Record one calibration session to an MCAP file (or a binary stream, e.g. io.BytesIO).

    ``metadata`` (config, model sha256, station, ...) becomes the ``hapticalign.session``
    metadata record, with ``software_version``, ``host`` and ``started_unix_ns`` added when not
    given. ``flush_interval_s`` bounds what a crash can lose. Thread-safe: the device thread and
    zenoh callbacks may write concurrently.
    """

    def __init__(
        self,
        path: str | os.PathLike | IO[bytes],
        metadata: dict,
        flush_interval_s: float = 1.0,
        *,
        compression: str = "zstd",
        fsync: bool = True,
        chunked: bool | None = None,
        tee=None,
    ) -> None:
        if not (flush_interval_s > 0 and math.isfinite(flush_interval_s)):
            raise RecordingError(f"flush_interval_s must be a positive number of seconds, got {flush_interval_s!r}")
        if not isinstance(metadata, dict):
            raise RecordingError(f"metadata must be a dict, got {type(metadata).__name__}")
        try:
            codec = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[compression]
        except KeyError:
            raise RecordingError(f"compression {compression!r} unknown; expected zstd, lz4 or none") from None
        self._chunked = _WRITER_HAS_FLUSH if chunked is None else bool(chunked)
        if self._chunked and not _WRITER_HAS_FLUSH:
            raise RecordingError("this mcap library has no Writer.flush(); chunked recording cannot be crash-safe")

        self._own_stream = isinstance(path, (str, os.PathLike))
        if self._own_stream:
            self.path: Path | None = Path(path)
            try:
                if not self.path.parent.is_dir():
                    self.path.parent.mkdir(parents=True)   # where a file is in the way: "not a directory", not "exists"
                self._stream: IO[bytes] = open(self.path, "xb")
            except FileExistsError:
                if not self.path.parent.is_dir():
                    raise RecordingError(f"{self.path.parent}: not a directory; cannot create recording {self.path.name}") from None
                raise RecordingError(f"{self.path}: already exists; a session never overwrites another") from None
            except OSError as exc:
                raise RecordingError(f"{self.path}: cannot create recording: {exc.strerror or exc}") from None
        else:
            self.path = None
            self._stream = path  # type: ignore[assignment]
        self._name = str(self.path) if self.path else "<stream>"
        # tee(topic, schema name, schema bytes, message bytes, log time): each message written, also
        # handed on (the live Foxglove view, daemon/foxglove_live.py)
        self._tee = tee
        self.log_time_offset_ns = self._time(metadata.get(LOG_TIME_OFFSET_KEY, 0) or 0, "(metadata)", LOG_TIME_OFFSET_KEY)
        self._fsync = fsync and self._own_stream
        self.flush_interval_s = float(flush_interval_s)

        self._lock = threading.RLock()
        self._schema_ids: dict[str, tuple[int, bytes]] = {}  # schema name -> (id, data)
        self._channels: dict[str, tuple[int, str]] = {}  # topic -> (channel id, schema name)
        self._counts: dict[str, int] = {}
        self._known = {**schemas.packaged(), **foxglove.SCHEMAS, SCENE_UPDATE: SCENE_UPDATE_SCHEMA}
        # (topic, schema name) -> channel id for writes already checked: serialising the schema
        # to compare it costs more than the rest of a write, and /stylus/state comes at 1 kHz.
        # Only named schemas are cached; register_schema empties it, so a redefinition is caught.
        self._checked: dict[tuple[str, str], int] = {}
        self._closed = False
        self._dirty = False
        self._error: str | None = None
        self._flushes = 0
        self._last_flush_mono = time.monotonic()

        self._writer = Writer(
            self._stream,
            chunk_size=CHUNK_SIZE_BYTES,
            compression=codec,
            use_chunking=self._chunked,
        )
        meta = {
            "software_version": __version__,
            "host": socket.gethostname(),
            "started_unix_ns": time.time_ns(),
            "flush_interval_s": self.flush_interval_s,
            **metadata,
        }
        try:
            self._writer.start(profile=PROFILE, library=LIBRARY)
            self._writer.add_metadata(SESSION_METADATA_NAME, _metadata_strings(meta))
            self._stream.flush()
        except OSError as exc:
            self._abandon()
            raise RecordingError(f"{self._name}: cannot write header: {exc}") from None
        except RecordingError:
            self._abandon()
            raise

        self._stop = threading.Event()
        self._thread = named_thread(self._flush_loop, f"mcap-flush {self._name}", "ha-mcap-flush")
        self._thread.start()

    # --- writing -------------------------------------------------------------------------------

    def register_schema(self, name: str, json_schema: dict) -> None:
        """Make ``name`` resolve to ``json_schema`` for later ``write(..., schema=name)`` calls."""
        if not isinstance(json_schema, dict):
            raise RecordingError(f"schema {name!r}: expected a JSON Schema object, got {type(json_schema).__name__}")
        with self._lock:
            self._known[name] = json_schema
            self._checked.clear()

    def _schema_for(self, schema: str | dict, topic: str) -> tuple[str, bytes]:
        if isinstance(schema, dict):
            name = schema.get("title")
            if not isinstance(name, str) or not name:
                raise RecordingError(f"topic {topic!r}: a JSON Schema given inline needs a 'title' to name it")
            body = schema
        elif isinstance(schema, str) and schema:
            name = schema
            body = self._known.get(name, {"title": name, "type": "object"})
        else:
            raise RecordingError(f"topic {topic!r}: schema must be a name or a JSON Schema, got {schema!r}")
        return name, json.dumps(body, sort_keys=True, separators=(",", ":")).encode()

    def _channel_id(self, topic: str, schema: str | dict) -> int:
        if isinstance(schema, str):
            channel_id = self._checked.get((topic, schema))
            if channel_id is not None:
                return channel_id
        name, data = self._schema_for(schema, topic)
        existing = self._channels.get(topic)
        if existing is not None:
            channel_id, registered = existing
            if registered != name or self._schema_ids[name][1] != data:
                raise RecordingError(
                    f"topic {topic!r} is recorded with schema {registered!r}; refusing a message with schema {name!r}"
                )
            if isinstance(schema, str):
                self._checked[(topic, schema)] = channel_id
            return channel_id
        if name in self._schema_ids:
            schema_id, known_data = self._schema_ids[name]
            if known_data != data:
                raise RecordingError(f"schema {name!r} already registered with a different definition")
        else:
            schema_id = self._writer.register_schema(name=name, encoding=SchemaEncoding.JSONSchema, data=data)
            self._schema_ids[name] = (schema_id, data)
        channel_id = self._writer.register_channel(
            topic=topic, message_encoding=MessageEncoding.JSON, schema_id=schema_id
        )
        self._channels[topic] = (channel_id, name)
        self._counts[topic] = 0
        if isinstance(schema, str):
            self._checked[(topic, schema)] = channel_id
        return channel_id

    def write(
        self,
        topic: str,
        message: dict,
        log_time_ns: int,
        *,
        schema: str | dict,
        publish_time_ns: int | None = None,
    ) -> None:
        """Append one JSON message on ``topic`` at ``log_time_ns`` (int ns, ≥ 0).

        ``message`` is a dict, or ``bytes`` holding it already encoded as compact UTF-8 JSON (what
        ``encode_json`` would give; the caller answers for it), written as they are.
        """
        if not isinstance(topic, str) or not topic:
            raise RecordingError(f"topic must be a non-empty string, got {topic!r}")
        off = self.log_time_offset_ns
        if type(log_time_ns) is int and 0 <= log_time_ns + off < 2**64:   # the common case, checked inline
            log_t = log_time_ns + off
        else:
            log_t = self._time(log_time_ns, topic, "log_time_ns") + off
        pub_t = log_t if publish_time_ns is None else self._time(publish_time_ns, topic, "publish_time_ns") + off
        data = message if type(message) is bytes else encode_json(message, f"topic {topic!r}")
        with self._lock:
            self._check_open()
            channel_id = self._channel_id(topic, schema)
            seq = self._counts[topic]
            try:
                self._writer.add_message(channel_id=channel_id, log_time=log_t, data=data, publish_time=pub_t, sequence=seq)
            except OSError as exc:
                self._error = f"{self._name}: write failed: {exc}"
                raise RecordingError(self._error) from None
            self._counts[topic] = seq + 1
            self._dirty = True
            if self._tee is not None:
                name = self._channels[topic][1]
                self._tee(topic, name, self._schema_ids[name][1], data, log_t)

    def write_pose(self, topic: str, pose: Pose, *, parent_frame: str, child_frame: str, time_ns: int) -> None:
        """``pose`` = T_parent_child as foxglove.PoseInFrame on ``topic`` and FrameTransform on /tf."""
        if topic == foxglove.TF_TOPIC:
            raise RecordingError(f"topic {topic!r} is the transform channel; give the pose its own topic")
        # Foxglove draws transforms at their own timestamp: on the file's clock, like the log time
        in_frame, transform = foxglove.pose_messages_json(pose, parent_frame=parent_frame, child_frame=child_frame,
                                                          time_ns=time_ns + self.log_time_offset_ns)
        with self._lock:
            self.write(topic, in_frame, time_ns, schema=foxglove.POSE_IN_FRAME)
            self.write(foxglove.TF_TOPIC, transform, time_ns, schema=foxglove.FRAME_TRANSFORM)

    def add_metadata(self, name: str, data: dict) -> None:
        """An extra metadata record (e.g. the final result); non-string values are stored as JSON."""
        strings = _metadata_strings(data)
        with self._lock:
            self._check_open()
            try:
                self._writer.add_metadata(name, strings)
            except OSError as exc:
                raise RecordingError(f"{self._name}: metadata write failed: {exc}") from None
            self._dirty = True

    @staticmethod
    def _time(value, topic: str, what: str) -> int:
        if isinstance(value, (bool, float)) or not isinstance(value, (int, np.integer)):
            raise RecordingError(f"topic {topic!r}: {what} must be int nanoseconds, got {value!r}")
        value = int(value)
        if not 0 <= value < 2**64:
            raise RecordingError(f"topic {topic!r}: {what} {value} outside 0..2^64")
        return value

    def _check_open(self) -> None:
        if self._closed:
            raise RecordingError(f"{self._name}: recorder is closed")
        if self._error:
            raise RecordingError(self._error)

    # --- flushing and closing ------------------------------------------------------------------

    def flush(self) -> None:
        """Close the open chunk and push everything written so far to the OS (and disk, with fsync)."""
        with self._lock:
            if self._closed or not self._dirty:
                return
            try:
                if self._chunked:
                    self._writer.flush()
                else:
                    self._stream.flush()
            except (OSError, ValueError) as exc:
                self._error = f"{self._name}: flush failed: {exc}"
                raise RecordingError(self._error) from None
            self._dirty = False
            self._flushes += 1
            self._last_flush_mono = time.monotonic()
        if self._fsync:
            # Outside the lock: a slow disk must not stall the 1 kHz writers.
            try:
                os.fsync(self._stream.fileno())
            except (OSError, ValueError):
                pass  # closed meanwhile or a stream without a descriptor: the OS flush already happened

    def _flush_loop(self) -> None:
        # Twice per interval, so the newest message waits at most interval/2 plus one flush.
        period = self.flush_interval_s / 2
        while not self._stop.wait(period):
            try:
                self.flush()
            except RecordingError as exc:
                log.error("%s", exc)
            except Exception:  # never let the timer die silently: the file would stop growing
                log.exception("%s: unexpected error while flushing", self._name)

    def close(self) -> None:
        """Finish the file (summary, indexes, footer) and close it. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._stop.set()
            try:
                self._writer.finish()
                self._stream.flush()
                if self._fsync:
                    os.fsync(self._stream.fileno())
            except (OSError, ValueError) as exc:
                raise RecordingError(f"{self._name}: could not finish the recording: {exc}") from None
            finally:
                if self._own_stream:
                    try:
                        self._stream.close()
                    except OSError as exc:
                        # closing flushes the last buffered bytes: a full disk shows up here too
                        raise RecordingError(f"{self._name}: could not close the recording: {exc}") from None
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=5)

    def _abandon(self) -> None:
        self._closed = True
        if self._own_stream:
            try:
                self._stream.close()
            except OSError:
                pass

    @property
    def closed(self) -> bool:
        return self._closed

    def stats(self) -> dict:
        """Messages per topic, bytes written so far, flush count (for status and benchmarks)."""
        with self._lock:
            try:
                size = self._stream.tell() if not (self._own_stream and self._stream.closed) else self.path.stat().st_size
            except (OSError, ValueError, io.UnsupportedOperation):
                size = None
            return {
                "path": self._name,
                "messages": sum(self._counts.values()),
                "per_topic": dict(self._counts),
                "bytes": size,
                "flushes": self._flushes,
                "chunked": self._chunked,
                "closed": self._closed,
                "error": self._error,
            }

    def __enter__(self) -> "SessionRecorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
