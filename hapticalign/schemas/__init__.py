"""The JSON Schemas of every zenoh payload and every recorded topic (a package so the wheel carries
them), and the one loader the payload validation, the recorder and the live view read them through.

Each file ``<stem>.json`` is one schema; a recorded topic names its schema by ``title``
(``hapticalign.StylusState``), a zenoh payload by file stem (``hmd``).
"""
from __future__ import annotations

import json
import logging
from functools import lru_cache
from importlib import resources

log = logging.getLogger(__name__)


@lru_cache(maxsize=None)
def load(stem: str) -> dict:
    """The schema ``hapticalign/schemas/<stem>.json`` as a dict (FileNotFoundError when none)."""
    return json.loads(resources.files(__name__).joinpath(f"{stem}.json").read_text(encoding="utf-8"))


@lru_cache(maxsize=None)
def _packaged() -> tuple[tuple[str, dict], ...]:
    found: dict[str, dict] = {}
    for entry in resources.files(__name__).iterdir():
        if not entry.name.endswith(".json"):
            continue
        try:
            schema = json.loads(entry.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            log.warning("schema file %s is not valid JSON; not used", entry.name)
            continue
        if isinstance(schema, dict):
            found.setdefault(entry.name[: -len(".json")], schema)
            if isinstance(schema.get("title"), str):
                found.setdefault(schema["title"], schema)
    return tuple(found.items())


def packaged() -> dict[str, dict]:
    """Every shipped schema, by file stem and by title (a fresh dict: callers may add to it)."""
    return dict(_packaged())
