"""How much a long-running station keeps of its recordings, and how much room is left for them.

Each session and each check press is a file (about 1.6 MB a minute of session). Nothing bounds
them unless ``[recording] keep_days`` / ``keep_max_bytes`` say so (both 0, off, by default, as
journald keeps everything until told otherwise). Then, oldest first (by modification time):
files older than ``keep_days`` go, and while the rest are more than ``keep_max_bytes`` the oldest
go. Only files the daemon wrote are considered: ``<station>-*.mcap`` in the records directory and
``checks/<station>-*-check-*.mcap``. Never removed: the live calibration's session file and its
check recordings (``<station>-<its session id>...``), and the file being written.

``free_space`` tells status how much room is left where the recordings go, so it can warn before
the filesystem is full (``recording.warn_free_mb``); the calibration keeps working when it is full
(docs/service.md: a recording failure is reported, base poses are still published).
"""
from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger("hapticalign.daemon")

# Retention is cheap (a listing), but there is no hurry: at start, then this often.
PRUNE_EVERY_S = 600.0


@dataclass(frozen=True)
class Recorded:
    """One recording file: path, size (bytes), modification time (s since 1970)."""

    path: Path
    size: int
    mtime: float


def daemon_files(record_dir: str | os.PathLike, station: str) -> list[Recorded]:
    """The recordings the daemon of ``station`` wrote in ``record_dir`` (sessions and check presses)."""
    d = Path(record_dir)
    out = []
    for pattern in (f"{station}-*.mcap", f"checks/{station}-*-check-*.mcap"):
        for p in d.glob(pattern):
            try:
                st = p.stat()
            except OSError:
                continue
            if p.is_file():
                out.append(Recorded(p, st.st_size, st.st_mtime))
    return out


def protected_names(station: str, live_session_id: str | None, open_path: str | None) -> tuple[set, str | None]:
    """(file names never removed, the prefix of the live calibration's check recordings)."""
    names = set()
    prefix = None
    if live_session_id:
        names.add(f"{station}-{live_session_id}.mcap")
        prefix = f"{station}-{live_session_id}-check-"
    if open_path:
        names.add(Path(open_path).name)
    return names, prefix


def plan(files: list[Recorded], *, keep_days: float, keep_max_bytes: int, protected: set, protected_prefix: str | None,
         now: float) -> list[Recorded]:
    """The files to remove, oldest first (see the module doc); none when both limits are 0."""
    if keep_days <= 0 and keep_max_bytes <= 0:
        return []

    def is_protected(f: Recorded) -> bool:
        return f.path.name in protected or (protected_prefix is not None and f.path.name.startswith(protected_prefix))

    candidates = sorted((f for f in files if not is_protected(f)), key=lambda f: f.mtime)
    remove = []
    if keep_days > 0:
        cutoff = now - keep_days * 86400.0
        remove = [f for f in candidates if f.mtime < cutoff]
    if keep_max_bytes > 0:
        total = sum(f.size for f in files) - sum(f.size for f in remove)
        for f in candidates:
            if total <= keep_max_bytes:
                break
            if f not in remove:
                remove.append(f)
                total -= f.size
    return remove


def prune(cfg, *, live_session_id: str | None, open_path: str | None, now: float | None = None) -> list[Recorded]:
    """Apply ``cfg.recording``'s retention to the records directory; the files removed."""
    rec = cfg.recording
    if rec.keep_days <= 0 and rec.keep_max_bytes <= 0:
        return []
    protected, prefix = protected_names(cfg.station, live_session_id, open_path)
    gone = []
    for f in plan(daemon_files(rec.dir, cfg.station), keep_days=rec.keep_days, keep_max_bytes=rec.keep_max_bytes,
                  protected=protected, protected_prefix=prefix, now=time.time() if now is None else now):
        try:
            f.path.unlink()
            gone.append(f)
            log.info("retention: removed %s (%d bytes, %.1f days old)", f.path, f.size,
                     ((time.time() if now is None else now) - f.mtime) / 86400.0)
        except OSError as exc:
            log.warning("retention: cannot remove %s: %s", f.path, exc)
    return gone


def free_space(record_dir: str | os.PathLike, warn_free_mb: float) -> dict:
    """``{"free_bytes", "low_space", "warning"}`` for the filesystem holding ``record_dir``."""
    try:
        st = os.statvfs(record_dir)
    except OSError as exc:
        return {"free_bytes": None, "low_space": False, "warning": f"cannot read free space of {record_dir}: {exc.strerror}"}
    free = st.f_bavail * st.f_frsize
    low = free < warn_free_mb * 1e6
    warning = (f"only {free / 1e6:.0f} MB free for recordings in {record_dir} (warns below {warn_free_mb:g} MB): free "
               "space, or set [recording] keep_days / keep_max_bytes; calibration goes on if it fills up, its recording "
               "does not") if low else None
    return {"free_bytes": int(free), "low_space": low, "warning": warning}
