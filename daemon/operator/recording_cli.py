"""``hapticalign recording repair FILE [--out COPY]``: make a session file cut short (the daemon
SIGKILLed, power lost, disk full) whole again, and say what was recovered.

A cut file is valid MCAP up to its last whole record, but it has no summary and no index, and
mcap's default ``make_reader(f).iter_messages()`` orders by log time, which needs them: it yields
nothing before its error. ``iter_messages(log_time_order=False)`` reads the cut file as it is
(docs/recording.md). The daemon repairs such files in its records directory when it starts; this
command does the same for a file anywhere, with the mcap library's own stream reader and writer
(hapticalign.recording.salvage): the file is cut back to its last whole record and rebuilt with summary
and index, a ``hapticalign.repair`` metadata record saying so. ``--out`` leaves the original as it
was and writes the repaired copy there. Exit status 0 when the result reads whole, 2 otherwise.

It never deletes a file it did not write: a file with nothing to recover (empty, not MCAP, an MCAP
another tool wrote, a session cut before its metadata) is left byte for byte as it was, exit 2, and
the message says what was found. With ``--out`` the copy it made is taken away again in that case
(it wrote that one), and the message says so and that FILE was left as it was.
"""
from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

from hapticalign.errors import InputError


def add_arguments(parser) -> None:
    parser.add_argument("file", help="the session MCAP file")
    parser.add_argument("--out", metavar="COPY", help="write the repaired file here and leave FILE untouched")
    parser.add_argument("--json", action="store_true", help="print the report as one JSON object")


def _topics(path: Path) -> dict[str, int]:
    """Messages per topic, read with mcap's default reader (log-time order: needs summary and index)."""
    from mcap.reader import make_reader

    counts: dict[str, int] = {}
    with open(path, "rb") as f:
        for _, channel, _ in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


def repair_file(src: Path, out: Path | None = None) -> dict:
    """Repair ``src`` in place, or a copy of it at ``out``; the report (see ``run``)."""
    from hapticalign.recording.salvage import repair

    if src.is_dir():
        raise InputError(f"{src}: is a directory, not a session file; nothing was changed (give one .mcap file)")
    if not src.exists():
        raise InputError(f"{src}: no such file")
    if not src.is_file():
        raise InputError(f"{src}: not a regular file; nothing was changed")
    target = src
    if out is not None:
        if out.exists():
            raise InputError(f"{out}: already exists; give a new path for the repaired copy")
        shutil.copyfile(src, out)
        target = out
    size = target.stat().st_size
    r = repair(target)   # never removes: remove_unrecoverable is the daemon's, for its own files
    report = {"file": str(src), "written": str(target), "action": r["action"], "bytes_before": size,
              "detail": r["detail"]}
    if r["action"] == "unrecoverable":
        report.update(messages=0, found=r["found"], whole=False, written=None)
        if target != src:
            target.unlink()   # the copy this command made: nothing in it worth keeping
        return report
    report["bytes_after"] = target.stat().st_size
    try:
        report["topics"] = _topics(target)
        report["messages"] = sum(report["topics"].values())
        report["whole"] = True
    except Exception as exc:    # a trimmed file the writer could not finish (a full disk)
        report.update(whole=False, messages=r["messages"], error=str(exc)[:300])
    return report


def run(args) -> int:
    rep = repair_file(Path(args.file), Path(args.out) if args.out else None)
    if args.json:
        print(json.dumps(rep))
    else:
        if rep["action"] == "unrecoverable":
            copy = f"; no copy written to {args.out}" if args.out else ""
            print(f"{rep['file']}: {rep['found']}: nothing to recover. Left as it was{copy}.", file=sys.stderr)
            return 2
        what = {"complete": "already complete, nothing to do", "rebuilt": "repaired: cut back to its last whole record, "
                "summary and index written", "trimmed": "trimmed to its last whole record but could not be finished"}[rep["action"]]
        print(f"{rep['written'] or rep['file']}: {what}")
        print(f"  {rep['messages']} messages recovered; {rep['bytes_before']} bytes before, {rep.get('bytes_after', 0)} after"
              + (f" ({rep['detail']})" if rep["detail"] else ""))
        for topic, n in sorted((rep.get("topics") or {}).items()):
            print(f"  {topic}: {n}")
    return 0 if rep.get("whole") else 2
