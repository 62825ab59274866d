"""The records directory must be one the daemon can write, or it does not start.

Chosen over "run on with a loud status": a session run unrecorded loses what the project promises
to keep (every stylus frame, every sample, every decision), and a misconfigured path is fixed once
at install time, where exit status 2 with the path and the problem is seen at once
(``systemctl status``, the journal). A directory that breaks later (disk full, remounted
read-only) is the recorder's to report: status ``recording.ok`` false and "RECORDING FAILED" in
the systemd STATUS line, while the daemon keeps calibrating.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

from hapticalign.errors import ConfigError


def check_writable(directory: str | os.PathLike) -> Path:
    """Create ``directory`` if needed and prove a file can be made in it; ConfigError naming the
    path and the problem otherwise. Returns the path."""
    d = Path(directory)
    if d.exists() and not d.is_dir():
        raise ConfigError(f"recording.dir: {d} is not a directory (it is a {'file' if d.is_file() else 'special file'}); "
                          f"give a directory for the session files, or --no-record")
    if not d.exists():
        above = d.parent
        while not above.exists() and above != above.parent:
            above = above.parent
        if not above.is_dir():
            raise ConfigError(f"recording.dir: {d} cannot be created: {above} is not a directory")
        try:
            d.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"recording.dir: {d} cannot be created: {exc.strerror or exc}") from None
    try:
        fd, probe = tempfile.mkstemp(prefix=".hapticalign-write-test-", dir=d)
    except OSError as exc:
        raise ConfigError(f"recording.dir: {d} is not writable: {exc.strerror or exc}; "
                          f"session files could not be recorded (give a writable directory, or --no-record)") from None
    os.close(fd)
    os.unlink(probe)
    return d
