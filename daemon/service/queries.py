"""The daemon's zenoh queryables: ``<prefix>/base_pose``, ``<prefix>/status``, ``<prefix>/cmd/<name>``.

Each handler of ``Queryables`` runs on a zenoh callback thread, answers every query (an error
reply when it cannot do better) and never raises. A command is handed to the worker thread, which
runs it on the station core, and its reply waits for it at most 5 s.
"""
from __future__ import annotations

from hapticalign.daemon.wire import payloads
from hapticalign.daemon.core.controls import COMMANDS
from hapticalign.daemon.wire.payloads import JSON_ENCODING, PayloadError

COMMAND_REPLY_WAIT_S = 5.0


class Queryables:
    """The queryables' handlers. ``keeper``: the current calibration (and why it may not be given
    out); ``status()``: the status message; ``submit(name, args)``: hands a command to the worker,
    returning its job (``done``, ``reply``); ``state()``: the session's state; ``malformed`` and
    ``notes``: where a bad command payload is counted and noted."""

    def __init__(self, cfg, *, keeper, status, submit, state, malformed, notes):
        self.cfg, self.prefix = cfg, cfg.prefix
        self.keeper, self.status, self.submit, self.state, self.malformed, self.notes = keeper, status, submit, state, malformed, notes

    def _reply_err(self, query, obj: dict) -> None:
        query.reply_err(payloads.encode(obj), encoding=JSON_ENCODING)

    def on_base_pose(self, query) -> None:
        try:
            msg = self.keeper.current.message
            refusal = self.keeper.query_refusal()
            if refusal is not None:
                self._reply_err(query, refusal)
            elif msg is None:
                self._reply_err(query, {"error": "not calibrated yet", "station": self.cfg.station})
            else:
                query.reply(f"{self.prefix}/base_pose", payloads.encode(msg), encoding=JSON_ENCODING)
        except Exception as exc:
            self.notes.internal_error("base_pose query", exc)

    def on_status(self, query) -> None:
        try:
            query.reply(f"{self.prefix}/status", payloads.encode(self.status()), encoding=JSON_ENCODING)
        except Exception as exc:
            self.notes.internal_error("status query", exc)

    def on_cmd(self, query) -> None:
        key = str(query.key_expr)
        name = key.rsplit("/", 1)[-1]
        try:
            if any(c in key for c in "*$") or not key.startswith(f"{self.prefix}/cmd/"):
                # A wildcard query (``**``, ``cmd/*``) must never fire a command: only an exact key does.
                self._reply_err(query, {"ok": False, "error": "commands need an exact key <prefix>/cmd/<name>"})
                return
            query.reply(f"{self.prefix}/cmd/{name}", payloads.encode(self._command_reply(query, key, name)),
                        encoding=JSON_ENCODING)
        except Exception as exc:
            self.notes.internal_error(f"command {key}", exc)
            try:   # a query is never left without an answer
                self._reply_err(query, {"ok": False, "command": name, "error": f"internal error: {type(exc).__name__}"})
            except Exception:
                pass

    def _command_reply(self, query, key: str, name: str) -> dict:
        if name not in COMMANDS:
            return {"ok": False, "command": name, "state": self.state(),
                    "error": f"unknown command {name!r}; expected one of {', '.join(COMMANDS)}"}
        try:
            args = payloads.parse_command(query.payload.to_bytes() if query.payload is not None else None,
                                          max_bytes=self.cfg.xr.max_payload_bytes)
        except PayloadError as err:
            self.malformed.add(key, err)
            self.notes.dirty.set()
            return {"ok": False, "command": name, "state": self.state(), "error": f"bad command payload: {err}"}
        job = self.submit(name, args)
        if not job.done.wait(COMMAND_REPLY_WAIT_S):
            return {"ok": False, "command": name, "state": self.state(), "error": "daemon busy; command queued"}
        return job.reply
