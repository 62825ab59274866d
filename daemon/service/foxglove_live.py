"""The live Foxglove view: the official ``foxglove-sdk`` WebSocket server, serving what the session's
MCAP file gets, as it is written (opt-in: ``[foxglove] listen = "127.0.0.1:8765"``).

Every message the recorder writes is also logged on a foxglove-sdk channel of the same topic,
schema (name, ``jsonschema`` encoding, the same bytes) and JSON payload, at the same log time
(Unix-epoch ns), so Foxglove's "Open connection" shows the same channels as the file and the same
layout (``docs/foxglove-layout.json``) works for both. It runs in the daemon's process on the
recorder's writer thread: live only while a session is recorded (``recording.enabled``), from
its pre-roll on. A failure of the live view is logged once and turns it off; the recording goes on.
"""
from __future__ import annotations

import functools
import logging

from hapticalign.errors import ConfigError
from hapticalign.recording.writer import SessionRecorder, named_schema_bytes

log = logging.getLogger("hapticalign.daemon")


def split_listen(listen: str) -> tuple[str, int]:
    host, sep, port = listen.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(f"foxglove.listen: {listen!r} is not HOST:PORT (e.g. 127.0.0.1:8765)")
    return host, int(port)


class LiveView:
    """One foxglove-sdk WebSocket server on ``listen`` with its own Context; ``tee`` is the recorder's hook."""

    def __init__(self, listen: str, *, name: str):
        self.host, self.port = split_listen(listen)
        self.name = name
        self._server = None
        self._ctx = None
        self._channels: dict[str, object] = {}
        self.failed: str | None = None
        self.logged = 0

    def start(self, topics: dict | None = None) -> "LiveView":
        """Serve; ``topics`` (topic -> schema name) are advertised at once, so a viewer connected
        before a session subscribes in time for its first message on each (a channel made on its
        first message would go out before anyone could subscribe to it)."""
        try:
            import foxglove
        except ImportError:
            raise ConfigError("foxglove.listen is set but foxglove-sdk is not installed (pip install 'hapticalign[foxglove]')") from None
        self._ctx = foxglove.Context()
        try:
            self._server = foxglove.start_server(name=self.name, host=self.host, port=self.port, context=self._ctx)
        except Exception as exc:
            raise ConfigError(f"foxglove.listen: cannot serve on {self.host}:{self.port}: {exc}") from None
        log.info("foxglove live view on ws://%s:%d (Foxglove: Open connection)", self.host, self._server.port)
        for topic, name in (topics or {}).items():
            self._channel(topic, name, named_schema_bytes(name))
        return self

    def _channel(self, topic: str, schema_name: str, schema_data: bytes):
        ch = self._channels.get(topic)
        if ch is None:
            import foxglove

            schema = foxglove.Schema(name=schema_name, encoding="jsonschema", data=schema_data)
            ch = self._channels[topic] = foxglove.Channel(topic, schema=schema, message_encoding="json", context=self._ctx)
        return ch

    def stop(self) -> None:
        if self._server is not None:
            self._server.stop()
            self._server = None

    def wrap(self, factory):
        """``factory`` (a SessionRecorder-like class, or None for SessionRecorder) whose recorders tee here."""
        return functools.partial(factory or SessionRecorder, tee=self.tee)

    def tee(self, topic: str, schema_name: str, schema_data: bytes, data: bytes, log_time_ns: int) -> None:
        """One recorded message (already JSON bytes) onto its live channel; never raises."""
        if self.failed is not None or self._server is None:
            return
        try:
            self._channel(topic, schema_name, schema_data).log(data, log_time=log_time_ns)
            self.logged += 1
        except Exception as exc:
            self.failed = f"{topic}: {exc}"
            log.error("foxglove live view off (the recording goes on): %s", self.failed)
