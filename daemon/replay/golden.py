"""Golden regression sessions (gpsd-style): checked-in recordings beside their expected replay output.

For every ``NAME.mcap`` in a directory, ``NAME.expected.json`` holds ``golden_view`` of its replay
with this version's default configuration (``config_source="current"``, so a changed default
threshold shows up as a diff, not as a faithful reproduction of the old recording). ``check_dir``
replays each session and diffs against the expected output; ``regenerate`` rewrites the expected
files when a change is intended (``hapticalign replay --regenerate tests/sessions``), to be
reviewed with ``git diff``.

What legitimately varies and is filtered out: the file's path, the software version, the
floating-point noise of the replay-vs-recording difference (kept as ``ok`` and ``problems``), and
float round-off: numbers compare with ``|a - b| <= ABS_TOL + REL_TOL * |b|``. Everything else —
every decision and its reason and detail text, every estimate, σ, outliers, the state and the
finish reason — must be equal.

A session with check recordings (``checks/`` beside it, found by their metadata: ``replay.life``)
is replayed with them, and its view gains ``checks``: every check press's capture and drift
judgement (d², Λ, CUSUM), the alarm, every refined pose; the replay-vs-recording differences there
are dropped as at the top level (they stay in ``checks.ok`` / ``checks.problems``).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from hapticalign.daemon.replay.life import replay_life
from hapticalign.daemon.replay.session import Tolerance

EXPECTED_SUFFIX = ".expected.json"
ABS_TOL = 1e-9
REL_TOL = 1e-6
FLOAT_DIGITS = 10
_DROPPED = ("path", "software_version", "difference", "compares_methods", "comparison")
_CHECKS_DROPPED = ("final_difference",)


def _round(value):
    if isinstance(value, float):
        return float(f"{value:.{FLOAT_DIGITS}g}") if math.isfinite(value) else value
    if isinstance(value, dict):
        return {k: _round(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_round(v) for v in value]
    return value


def golden_view(report) -> dict:
    """The part of a replay report (``ReplayReport``, ``LifeReport`` or its JSON) a golden file pins
    down (see the module doc)."""
    j = dict(report) if isinstance(report, dict) else report.to_json()
    name = Path(j.get("path", "")).name
    out = {k: v for k, v in j.items() if k not in _DROPPED}
    out["session"] = name
    out["warnings"] = [w.replace(j.get("path", "") or "\0", name) for w in j.get("warnings", [])]
    if isinstance(out.get("checks"), dict):
        checks = {k: v for k, v in out["checks"].items() if k not in _CHECKS_DROPPED}
        checks["refinements"] = [{k: v for k, v in r.items() if k != "difference"} for r in checks["refinements"]]
        checks["warnings"] = [_short(w) for w in checks["warnings"]]
        out["checks"] = checks
    return _round(out)


def _short(text: str) -> str:
    """A warning without the directories of the paths it names (they differ from checkout to checkout)."""
    return " ".join(Path(w).name if "/" in w and w.endswith((".mcap", ".mcap:")) else w for w in text.split(" "))


def diff(expected, actual, where: str = "") -> list[str]:
    """Differences between two golden views, each naming its JSON path; empty when they agree."""
    here = where or "(top)"
    if isinstance(expected, bool) or isinstance(actual, bool) or expected is None or actual is None:
        return [] if expected == actual else [f"{here}: expected {expected!r}, got {actual!r}"]
    if isinstance(expected, (int, float)) and isinstance(actual, (int, float)):
        if isinstance(expected, int) and isinstance(actual, int):
            return [] if expected == actual else [f"{here}: expected {expected}, got {actual}"]
        if math.isclose(actual, expected, rel_tol=REL_TOL, abs_tol=ABS_TOL):
            return []
        return [f"{here}: expected {expected!r}, got {actual!r}"]
    if isinstance(expected, dict) and isinstance(actual, dict):
        out = []
        for k in expected:
            if k not in actual:
                out.append(f"{where}.{k}: missing from the replay")
            else:
                out += diff(expected[k], actual[k], f"{where}.{k}")
        out += [f"{where}.{k}: not in the expected output (got {actual[k]!r:.80})" for k in actual if k not in expected]
        return out
    if isinstance(expected, list) and isinstance(actual, list):
        out = []
        if len(expected) != len(actual):
            out.append(f"{here}: expected {len(expected)} items, got {len(actual)}")
        for i, (e, a) in enumerate(zip(expected, actual)):
            out += diff(e, a, f"{where}[{i}]")
        return out
    return [] if expected == actual else [f"{here}: expected {expected!r:.120}, got {actual!r:.120}"]


def sessions(directory: str | Path) -> list[Path]:
    return sorted(Path(directory).glob("*.mcap"))


def expected_path(session: Path) -> Path:
    return session.with_name(session.name[: -len(".mcap")] + EXPECTED_SUFFIX)


def replay_golden(session: str | Path) -> dict:
    """Replay one golden session the way the golden check does and return its golden view."""
    return golden_view(replay_life(session, config_source="current", tolerance=Tolerance()))


def check_session(session: str | Path) -> list[str]:
    """Problems with one golden session: a missing or unreadable expected file, or every diff."""
    session = Path(session)
    exp = expected_path(session)
    if not exp.is_file():
        return [f"{exp}: missing expected output; create it with `hapticalign replay --regenerate {session.parent}`"]
    try:
        expected = json.loads(exp.read_text(encoding="utf-8"))
    except ValueError as exc:
        return [f"{exp}: not valid JSON ({exc})"]
    found = diff(expected, replay_golden(session))
    if not found:
        return []
    head = (f"{session.name}: {len(found)} difference(s) from {exp.name}. If the change is intended (a new threshold, "
            f"a changed estimator), run `hapticalign replay --regenerate {session.parent}` and review `git diff {session.parent}`")
    return [head] + [f"{session.name}: {d}" for d in found]


def check_dir(directory: str | Path) -> dict[str, list[str]]:
    """``{session file name: problems}`` for every session in ``directory``."""
    return {s.name: check_session(s) for s in sessions(directory)}


def regenerate(directory: str | Path) -> list[Path]:
    """Rewrite ``NAME.expected.json`` for every ``NAME.mcap`` in ``directory``; returns the files written."""
    written = []
    for s in sessions(directory):
        view = replay_golden(s)
        p = expected_path(s)
        p.write_text(json.dumps(view, indent=1, sort_keys=True, allow_nan=False) + "\n", encoding="utf-8")
        written.append(p)
    return written
