"""A calibration replayed with its life: the session, then its check presses (``replay.checks``).

``replay_life(SESSION.mcap)`` replays the session (``session.replay``) and then the check
recordings that check it: the ones given (``checks=[...]``), else those found in the ``checks/``
folder beside the session file (the daemon writes them to ``<recording.dir>/checks/``), matched by
the station and session id in their metadata, not by name. ``replay_dir(DIR)`` does that for every
session file in a record directory and refuses (``RecordingError``) a check file in ``DIR/checks``
whose session is not in ``DIR``. A session without check recordings replays as before.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from hapticalign.daemon.replay import checks as ck
from hapticalign.daemon.replay.report import ReplayReport
from hapticalign.daemon.replay.session import load_session, replay
from hapticalign.errors import RecordingError


@dataclass
class LifeReport:
    """A session's replay report and, when it has check recordings, theirs (``checks``)."""

    session: ReplayReport
    checks: ck.ChecksReport | None = None

    @property
    def path(self) -> str:
        return self.session.path

    def problems(self) -> list[str]:
        return self.session.problems() + ([] if self.checks is None else self.checks.problems())

    @property
    def ok(self) -> bool:
        return not self.problems()

    @property
    def warnings(self) -> list[str]:
        return self.session.warnings + ([] if self.checks is None else self.checks.warnings)

    def to_json(self) -> dict:
        j = self.session.to_json()
        if self.checks is not None:
            j["checks"] = self.checks.to_json()
            j["problems"] = self.problems()
            j["ok"] = self.ok
        return j


def replay_life(session: str | Path, *, checks: list | None = None, discover: bool = True, **kwargs) -> LifeReport:
    """Replay ``session`` and its check recordings (``checks``: paths; None: found beside it when
    ``discover``); ``kwargs`` go to ``session.replay``."""
    rec = load_session(session)
    if checks is not None:
        found = [ck.load_check(c) for c in checks]
        for c in found:
            why = ck.bound_to(c, rec)
            if why:
                raise RecordingError(why)
    else:
        found = ck.discover(rec) if discover else []
    rep = replay(rec, **kwargs)
    return LifeReport(rep, ck.replay_checks(rec, rep, found) if found else None)


def session_files(directory: str | Path) -> list[Path]:
    """The session recordings of a record directory (its ``*.mcap``; check files live in ``checks/``)."""
    return sorted(Path(directory).glob("*.mcap"))


def replay_dir(directory: str | Path, **kwargs) -> list[LifeReport]:
    """Every session of record directory ``directory`` with its check recordings (see the module doc)."""
    d = Path(directory)
    paths = session_files(d)
    checks = [ck.load_check(p) for p in ck.check_files_in(d)]
    if not paths and not checks:
        raise RecordingError(f"{d}: no session recordings (*.mcap) and no check recordings (checks/*.mcap)")
    # read once for what each session is, and again one at a time to replay it: a lab's record
    # directory holds more sessions than fit in memory at once
    keys = set()
    for p in paths:
        meta = load_session(p).session
        keys.add((meta.get("station"), meta.get("session_id")))
    for c in checks:
        if (c.session.get("station"), c.session.get("session_id")) not in keys:
            raise RecordingError(f"{c.path}: checks calibration session {c.session.get('session_id')!r} of station "
                                 f"{c.session.get('station')!r}, which has no session recording in {d}")
    out = []
    for p in paths:
        s = load_session(p)
        mine = ck.discover(s, checks)
        rep = replay(s, **kwargs)
        out.append(LifeReport(rep, ck.replay_checks(s, rep, mine) if mine else None))
    return out
