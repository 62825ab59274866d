"""Read a recorded session back: topics, decoded messages, metadata — with the mcap library's readers.

A complete file (footer and end magic present) is read through ``mcap.reader.make_reader`` and its
summary; its message count is checked against the summary statistics. A file cut short (a killed
daemon, a full disk) is read with ``mcap.stream_reader.StreamReader`` up to its last complete
record, with a warning saying how much was recovered (or RecordingError with
``allow_truncated=False``). Anything else wrong — not an MCAP file, a damaged chunk, a message
that is not JSON, an MCAP written by something else — raises RecordingError naming what is wrong.
"""
from __future__ import annotations

import io
import json
import logging
import os
import struct
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator

from mcap.exceptions import EndOfFile, McapError
from mcap.reader import make_reader
from mcap.records import Channel, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from hapticalign.recording.mcap_scan import MAGIC, scan
from hapticalign.recording.writer import LOG_TIME_OFFSET_KEY, SESSION_METADATA_NAME
from hapticalign.errors import RecordingError

log = logging.getLogger(__name__)



@dataclass(frozen=True)
class RecordedMessage:
    """One decoded message: ``message`` is the JSON object; the times are the MCAP ns stamps less the
    session's ``log_time_offset_ns`` (the recorder's clock again: host monotonic for the daemon's
    files, whose MCAP stamps are Unix-epoch ns); ``log_time_ns + Recording.log_time_offset_ns`` is
    the stamp in the file."""

    topic: str
    schema: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    message: dict


@dataclass
class TopicInfo:
    schema: str
    message_encoding: str
    count: int = 0


@dataclass
class Recording:
    """A session file read back. ``complete`` is False when the file was cut short."""

    path: str
    profile: str
    library: str
    complete: bool
    metadata: dict[str, dict[str, str]]
    topics: dict[str, TopicInfo]
    warnings: list[str] = field(default_factory=list)
    _messages: list[RecordedMessage] = field(default_factory=list, repr=False)

    @property
    def session(self) -> dict:
        """The ``hapticalign.session`` metadata with JSON values decoded (strings stay strings)."""
        return decode_metadata(self.metadata.get(SESSION_METADATA_NAME, {}))

    def messages(self, topics: str | Iterable[str] | None = None) -> Iterator[RecordedMessage]:
        """Messages in log-time order, optionally only those on ``topics``."""
        wanted = None if topics is None else ({topics} if isinstance(topics, str) else set(topics))
        for m in self._messages:
            if wanted is None or m.topic in wanted:
                yield m

    def count(self, topic: str) -> int:
        info = self.topics.get(topic)
        return 0 if info is None else info.count

    @property
    def message_count(self) -> int:
        return len(self._messages)

    @property
    def log_time_offset_ns(self) -> int:
        """What the recorder added to its callers' log times (0 for files from before it did)."""
        return int(self.metadata.get(SESSION_METADATA_NAME, {}).get(LOG_TIME_OFFSET_KEY, 0) or 0)


def decode_metadata(strings: dict[str, str]) -> dict:
    """Undo the recorder's encoding: values that parse as JSON are decoded, others stay strings."""
    out: dict = {}
    for key, value in strings.items():
        try:
            out[key] = json.loads(value)
        except ValueError:
            out[key] = value
    return out


def _decode(message: Message, channel: Channel, schema: Schema | None, name: str) -> RecordedMessage:
    schema_name = schema.name if schema is not None else ""
    if channel.message_encoding != "json":
        raise RecordingError(
            f"{name}: topic {channel.topic!r} uses encoding {channel.message_encoding!r}; hapticalign records JSON"
        )
    try:
        obj = json.loads(message.data)
    except (ValueError, UnicodeDecodeError) as exc:
        raise RecordingError(
            f"{name}: message on {channel.topic!r} at log time {message.log_time} ns is not valid JSON ({exc})"
        ) from None
    return RecordedMessage(channel.topic, schema_name, message.log_time, message.publish_time, message.sequence, obj)


def read_recording(
    source: str | os.PathLike | bytes,
    *,
    allow_truncated: bool = True,
    require_session: bool = True,
) -> Recording:
    """Read a whole session file into memory (a session is minutes: ~8 MB a minute, see
    docs/recording.md). ``source`` is a path or the file's bytes."""
    if isinstance(source, (bytes, bytearray, memoryview)):
        data, name = bytes(source), "<bytes>"
    else:
        name = str(source)
        try:
            data = Path(source).read_bytes()
        except FileNotFoundError:
            raise RecordingError(f"{name}: no such recording") from None
        except OSError as exc:
            raise RecordingError(f"{name}: cannot read: {exc.strerror or exc}") from None
    if len(data) < len(MAGIC) or data[: len(MAGIC)] != MAGIC:
        raise RecordingError(f"{name}: not an MCAP file (starts with {data[:8]!r}, expected the MCAP magic)")

    framing = scan(data)
    if framing.damage is not None:
        raise RecordingError(f"{name}: {framing.damage}")
    complete = framing.complete
    end = framing.whole_bytes
    warnings: list[str] = []
    try:
        if complete:
            rec = _read_complete(data, name)
        else:
            if not allow_truncated:
                raise RecordingError(f"{name}: truncated at byte {end} of {len(data)} (no footer); not read")
            rec = _read_prefix(data[:end], name)
            warnings.append(
                f"{name}: truncated (no summary, the writer did not finish): read {rec.message_count} messages "
                f"from the first {end} of {len(data)} bytes; anything after that is lost"
            )
    except RecordingError:
        raise
    except (McapError, ValueError, struct.error, EOFError, KeyError) as exc:
        raise RecordingError(f"{name}: corrupt recording: {type(exc).__name__}: {exc}") from None
    except Exception as exc:  # zstd / lz4 raise their own error types on damaged chunks
        if type(exc).__module__.split(".")[0] in ("zstandard", "zstd", "lz4", "_lz4"):
            raise RecordingError(f"{name}: corrupt chunk: cannot decompress: {exc}") from None
        raise
    offset = rec.log_time_offset_ns
    if offset:
        rec._messages = [RecordedMessage(m.topic, m.schema, m.log_time_ns - offset, m.publish_time_ns - offset, m.sequence,
                                         m.message) for m in rec._messages]
    rec.warnings.extend(warnings)
    for w in warnings:
        log.warning("%s", w)
    if require_session and SESSION_METADATA_NAME not in rec.metadata:
        raise RecordingError(
            f"{name}: not a hapticalign session (written by {rec.library!r}; no {SESSION_METADATA_NAME!r} metadata)"
        )
    rec.path = name
    return rec


def _read_complete(data: bytes, name: str) -> Recording:
    reader = make_reader(io.BytesIO(data), validate_crcs=True)
    header = reader.get_header()
    summary = reader.get_summary()
    metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    messages: list[RecordedMessage] = []
    topics: dict[str, TopicInfo] = {}
    for schema, channel, message in reader.iter_messages(log_time_order=True):
        rm = _decode(message, channel, schema, name)
        info = topics.setdefault(channel.topic, TopicInfo(rm.schema, channel.message_encoding))
        info.count += 1
        messages.append(rm)
    if summary is not None:
        for channel in summary.channels.values():
            schema = summary.schemas.get(channel.schema_id)
            topics.setdefault(channel.topic, TopicInfo(schema.name if schema else "", channel.message_encoding))
        stats = summary.statistics
        if stats is not None and stats.message_count != len(messages):
            raise RecordingError(
                f"{name}: corrupt index: summary counts {stats.message_count} messages, {len(messages)} readable"
            )
    return Recording(name, header.profile, header.library, True, metadata, topics, _messages=messages)


def _read_prefix(prefix: bytes, name: str) -> Recording:
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    metadata: dict[str, dict[str, str]] = {}
    messages: list[RecordedMessage] = []
    header: Header | None = None
    reader = StreamReader(io.BytesIO(prefix), validate_crcs=True)
    try:
        for record in reader.records:
            if isinstance(record, Header):
                header = record
            elif isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Metadata):
                metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    raise RecordingError(f"{name}: corrupt: message for unknown channel id {record.channel_id}")
                messages.append(_decode(record, channel, schemas.get(channel.schema_id), name))
    except EndOfFile:
        pass  # the prefix ends on a record boundary by construction
    if header is None:
        raise RecordingError(f"{name}: truncated before the MCAP header; nothing to read")
    messages.sort(key=lambda m: m.log_time_ns)
    counts = Counter(m.topic for m in messages)
    topics = {}
    for channel in channels.values():
        schema = schemas.get(channel.schema_id)
        topics[channel.topic] = TopicInfo(schema.name if schema else "", channel.message_encoding, counts[channel.topic])
    return Recording(name, header.profile, header.library, False, metadata, topics, _messages=messages)
