"""Leave no half-written session file behind: trim a cut-short MCAP to whole records, then finish it.

A session file is cut short when the daemon is killed (SIGKILL, power loss) or its disk fills up
or fails mid-write. ``repair(path)``:

1. a complete file (footer + end magic) is left alone;
2. otherwise the file is cut back to the end of its last whole MCAP record (a partial record
   from a short write is dropped), so every byte left is valid MCAP;
3. then it is rebuilt through the mcap writer into ``<name>.repair`` (same schemas, channels,
   messages with their times and sequence numbers, metadata, plus a ``hapticalign.repair``
   metadata record saying what happened) and renamed over the original: a complete file with
   summary and index. On a disk that is still full the rebuild fails; the trimmed file stays
   (readable to its last whole chunk, like a crash file) and nothing else is left;
4. a file with nothing to recover is left as it was and said so (``action: "unrecoverable"``,
   ``found`` says what it is: empty, not MCAP, an MCAP from another writer, a hapticalign file cut
   before its session metadata). Only with ``remove_unrecoverable`` (the daemon, on the files of its
   own records directory) is it removed, and then only when it can be one the daemon itself began:
   empty, or MCAP cut before a header or with hapticalign's own header. A file that is not MCAP, or
   an MCAP another library wrote, is never removed by anyone.

``repair_dir(records_dir)`` does this for every ``*.mcap`` there (the daemon's start-up and the
recording-failure path call it); it never touches a file another writer holds open, which the
caller guarantees by naming only files of sessions that ended.
"""
from __future__ import annotations

import io
import logging
import os
from pathlib import Path

from mcap.exceptions import EndOfFile
from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from hapticalign.errors import RecordingError
from hapticalign.recording.mcap_scan import MAGIC, scan

log = logging.getLogger("hapticalign.daemon")

REPAIR_METADATA = "hapticalign.repair"


def whole_prefix(data: bytes) -> tuple[int, bool]:
    """(bytes up to the end of the last whole record, whether the file is complete)."""
    framing = scan(data)
    return framing.whole_bytes, framing.complete


def _records(prefix: bytes) -> list:
    out = []
    try:
        for rec in StreamReader(io.BytesIO(prefix), validate_crcs=True).records:
            out.append(rec)
    except EndOfFile:
        pass  # the prefix ends on a record boundary
    return out


def _rebuild(records: list, dest: Path, note: dict) -> int:
    header = next((r for r in records if isinstance(r, Header)), None)
    if header is None:
        raise RecordingError("no MCAP header")
    with open(dest, "xb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile=header.profile, library=header.library)
        schema_ids, channel_ids, n = {0: 0}, {}, 0
        for r in records:
            if isinstance(r, Schema):
                schema_ids[r.id] = w.register_schema(r.name, r.encoding, r.data)
            elif isinstance(r, Channel):
                channel_ids[r.id] = w.register_channel(r.topic, r.message_encoding, schema_ids.get(r.schema_id, 0),
                                                       dict(r.metadata))
            elif isinstance(r, Message) and r.channel_id in channel_ids:
                w.add_message(channel_ids[r.channel_id], r.log_time, r.data, r.publish_time, r.sequence)
                n += 1
            elif isinstance(r, Metadata):
                w.add_metadata(r.name, dict(r.metadata))
            elif isinstance(r, Attachment):
                w.add_attachment(r.log_time, r.create_time, r.name, r.media_type, r.data)
        w.add_metadata(REPAIR_METADATA, {k: str(v) for k, v in note.items()})
        w.finish()
        f.flush()
        os.fsync(f.fileno())
    return n


def _what_it_is(data: bytes, records: list) -> tuple[str, bool]:
    """(what an unrecoverable file is, in words; whether the daemon could have begun it itself)."""
    if not data:
        return "an empty file (0 bytes)", True
    if data[: len(MAGIC)] != MAGIC[: len(data)]:
        return f"not an MCAP file ({len(data)} bytes, no MCAP magic at the start)", False
    header = next((r for r in records if isinstance(r, Header)), None)
    if header is None:
        return f"an MCAP file cut short before its header ({len(data)} bytes)", True
    ours = header.library.startswith("hapticalign/")
    if not ours:
        return (f"an MCAP file written by {header.library or 'an unnamed library'}, not a hapticalign session "
                f"({len(data)} bytes, no session metadata, no end)"), False
    return f"a hapticalign session file cut short before its session metadata ({len(data)} bytes)", True


def repair(path: str | os.PathLike, *, trust_bytes: int | None = None, remove_unrecoverable: bool = False) -> dict:
    """Make ``path`` a whole MCAP file (see the module doc). Returns what was done:
    ``{"path", "action": "complete" | "rebuilt" | "trimmed" | "unrecoverable" | "removed", "messages",
    "detail"}``, plus ``found`` (what the file is, in words) for the last two.

    ``trust_bytes``: only the first this many bytes are known good (the size at the last flush that
    succeeded); anything after them is dropped even if it looks like records, since a failed write
    may have left a hole that later writes went on after.
    ``remove_unrecoverable``: remove a file with nothing to recover if the daemon could have begun it
    (empty, or MCAP with no header or hapticalign's header); a file that is not MCAP or that another
    library wrote stays whatever this says. Off, nothing is ever removed or changed in such a file."""
    path = Path(path)
    data = path.read_bytes()
    size0 = len(data)
    if trust_bytes is not None and trust_bytes < len(data):
        data = data[:trust_bytes]
        end, complete = whole_prefix(data)
        complete = False
    else:
        end, complete = whole_prefix(data)
    if complete:
        return {"path": str(path), "action": "complete", "messages": None, "detail": ""}
    records = _records(data[:end]) if end else []
    has_session = any(isinstance(r, Header) for r in records) and any(isinstance(r, Metadata) for r in records)
    if not has_session:
        found, could_be_ours = _what_it_is(data, records)
        if remove_unrecoverable and could_be_ours:
            path.unlink()
            log.warning("removed %s: %s, nothing to recover", path, found)
            return {"path": str(path), "action": "removed", "messages": 0, "found": found, "detail": found}
        log.warning("left %s as it was: %s, nothing to recover", path, found)
        return {"path": str(path), "action": "unrecoverable", "messages": 0, "found": found, "detail": found}
    if end < size0:
        with open(path, "r+b") as f:
            f.truncate(end)
            os.fsync(f.fileno())
    tmp = path.with_name(path.name + ".repair")
    note = {"original_bytes": size0, "whole_bytes": end, "reason": "file was not finished (killed or write failed)"}
    try:
        if tmp.exists():
            tmp.unlink()
        n = _rebuild(records, tmp, note)
        os.replace(tmp, path)
    except (OSError, RecordingError, ValueError) as exc:
        try:
            tmp.unlink()
        except FileNotFoundError:
            pass
        n = sum(isinstance(r, Message) for r in records)
        log.warning("trimmed %s to its %d whole bytes (%d messages); could not finish it: %s", path, end, n, exc)
        return {"path": str(path), "action": "trimmed", "messages": n, "detail": str(exc)}
    log.info("repaired %s: %d messages, summary and index written (%d bytes cut)", path, n, size0 - end)
    return {"path": str(path), "action": "rebuilt", "messages": n, "detail": f"{size0 - end} bytes cut"}


def repair_dir(directory: str | os.PathLike, *, exclude=()) -> list[dict]:
    """``repair`` every ``*.mcap`` in ``directory`` except ``exclude``; a missing directory is no work.
    Leftover ``*.repair`` files (a rebuild interrupted) are removed."""
    d = Path(directory)
    if not d.is_dir():
        return []
    skip = {Path(p).resolve() for p in exclude}
    out = []
    for stale in d.glob("*.mcap.repair"):
        stale.unlink(missing_ok=True)
    for p in sorted(d.glob("*.mcap")):
        if p.resolve() in skip:
            continue
        try:
            out.append(repair(p, remove_unrecoverable=True))
        except OSError as exc:
            out.append({"path": str(p), "action": "failed", "messages": None, "detail": str(exc)})
            log.error("cannot repair %s: %s", p, exc)
    return out


def _session_recorder():
    from hapticalign.recording.writer import SessionRecorder

    return SessionRecorder


class SalvagingRecorder:
    """A SessionRecorder (same constructor, same methods) that cleans up after a failed disk.

    It remembers the file size after the last flush that succeeded. If creating the file fails
    part-way (a full disk while writing the header), or the file cannot be finished, or any write
    or flush failed before ``close()``, the file is cut back to that known-good size and repaired
    (``repair``) before the error is passed on, so the caller still reports it and nothing
    half-written stays behind. The daemon gets it as ``recorder_factory``.
    """

    def __init__(self, path, metadata: dict, flush_interval_s: float = 1.0, **kw):
        cls = _session_recorder()
        self.path = Path(path)
        existed = self.path.exists()
        try:
            self._rec = _Flushing(self, path, metadata, flush_interval_s, base=cls, **kw)
        except Exception:
            if not existed and self.path.exists():
                self._salvage(None)
            raise
        self.good_bytes = self._size()

    def _size(self) -> int | None:
        try:
            return self.path.stat().st_size
        except OSError:
            return None

    def _salvage(self, trust: int | None) -> None:
        try:
            repair(self.path, trust_bytes=trust, remove_unrecoverable=True)
        except Exception as exc:  # the original error is what the caller must see
            log.error("could not clean up %s after a recording failure: %s", self.path, exc)

    def __getattr__(self, name):
        return getattr(self._rec, name)

    def close(self) -> None:
        failed = None
        try:
            self._rec.close()
        except Exception as exc:
            failed = exc
        if failed is not None or self._rec.stats().get("error"):
            self._salvage(self.good_bytes)
        if failed is not None:
            raise failed


def _Flushing(owner: SalvagingRecorder, path, metadata, flush_interval_s, *, base, **kw):
    """An instance of a subclass of ``base`` whose successful flushes update ``owner.good_bytes``."""

    class Flushing(base):
        def flush(self) -> None:
            super().flush()
            if not self.stats().get("error"):
                owner.good_bytes = owner._size()

    return Flushing(path, metadata, flush_interval_s, **kw)
