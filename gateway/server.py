"""The WebSocket gateway: XR apps that cannot run zenoh (Unity on HoloLens 2 / UWP, a browser) talk to
the daemon through it, with the zenoh API's keys and payloads (``gateway/protocol.py``).

One asyncio loop serves every connection; one zenoh session (from the project's one builder,
``hapticalign.zenoh_config.build_config``, so a zenoh config file with TLS or access
control applies here as it does to the daemon) carries their traffic to the daemon. Per connection:
a token bucket on incoming frames (a flood is refused, then closed), a bound on the bytes waiting
to go out (a reader that does not keep up is closed, never allowed to grow the gateway's memory or
hold back the others) and on queries in flight. Frames leave each connection in order.
"""
from __future__ import annotations

import asyncio
import collections
import hmac
import ipaddress
import json
import logging
import socket
import time
from http import HTTPStatus
from urllib.parse import parse_qs, urlsplit

from hapticalign.errors import ConfigError
from hapticalign.gateway import protocol
from hapticalign.gateway.limits import TokenBucket

log = logging.getLogger("hapticalign.gateway")
JSON_ENCODING = "application/json"
POLICY_VIOLATION = 1008      # RFC 6455 close code for a client that broke the gateway's rules
QUERY_TIMEOUT_S = 5.0
# How long a closing handshake may take before the socket is dropped (also bounds a shutdown).
CLOSE_TIMEOUT_S = 5.0


def split_listen(listen: str) -> tuple[str, int]:
    """``"127.0.0.1:8780"`` / ``"[::1]:8780"`` -> (host, port); ConfigError naming gateway.listen otherwise."""
    host, sep, port = listen.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) < 65536:
        raise ConfigError(f"gateway.listen: {listen!r} is not HOST:PORT (e.g. 127.0.0.1:8780)")
    return host, int(port)


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False                     # a name other than localhost may resolve anywhere


def _loopback_origin(origin: str) -> bool:
    """An Origin of a page served from this host (http(s)://localhost, 127.0.0.1, [::1]); not "null"
    (file:// pages, but also any site's sandboxed frames)."""
    host = urlsplit(origin).hostname
    return bool(host) and urlsplit(origin).scheme in ("http", "https") and is_loopback(host)


def resolve_token(gw) -> str:
    """The token from ``gateway.token_file`` ('' for none); ConfigError when unreadable or empty."""
    if gw.token_file:
        try:
            with open(gw.token_file, encoding="utf-8") as f:
                token = f.readline().strip()
        except OSError as exc:
            raise ConfigError(f"gateway.token_file: {gw.token_file}: {exc.strerror}") from None
        if not token:
            raise ConfigError(f"gateway.token_file: {gw.token_file} is empty")
        return token
    return ""


def check_exposure(host: str, token: str) -> None:
    """A gateway that listens beyond loopback must have a token: anyone on the network could otherwise
    drive calibrations and inject hand samples."""
    if not is_loopback(host) and not token:
        raise ConfigError(f"gateway.listen: {host} is not loopback, so a token is required "
                          "(gateway.token_file or --token-file)")


class Connection:
    """One client: what it subscribed to, what waits to go out to it, its limits."""

    def __init__(self, ws, gw_cfg, peer: str):
        self.ws = ws
        self.peer = peer
        self.subs: set[str] = set()
        self.bucket = TokenBucket(gw_cfg.rate_hz, gw_cfg.burst)
        self.max_queue_bytes = gw_cfg.max_queue_bytes
        self.queue: collections.deque[str] = collections.deque()
        self.queued_bytes = 0
        self.ready = asyncio.Event()
        self.inflight = 0
        self.closing = False
        self.close_task: asyncio.Task | None = None
        self.last_rate_error = -1e9
        self.counts = collections.Counter()

    def enqueue(self, frame: str) -> bool:
        """Queue ``frame``; False (and the connection closing as a slow reader) when over the bound."""
        if self.closing:
            return False
        size = len(frame)
        if self.queued_bytes + size > self.max_queue_bytes:
            self.close(POLICY_VIOLATION, f"slow reader: {self.queued_bytes} bytes waiting for it, more than "
                                         f"gateway.max_queue_bytes = {self.max_queue_bytes}")
            return False
        self.queue.append(frame)
        self.queued_bytes += size
        self.ready.set()
        return True

    def close(self, code: int, reason: str, *, flush: bool = False) -> None:
        """Close with ``code`` and ``reason``; ``flush``: the frames already queued go first (a flood's
        error frames; never for a slow reader, whose queue is the problem)."""
        if not self.closing:
            self.closing = True
            self.counts["closed_" + str(code)] += 1
            log.warning("gateway: closing %s: %d %s", self.peer, code, reason)
            self.close_task = asyncio.get_running_loop().create_task(self._close(code, reason[:120], flush))

    async def _close(self, code: int, reason: str, flush: bool) -> None:
        if flush:
            try:
                async with asyncio.timeout(CLOSE_TIMEOUT_S):
                    while self.queue:
                        await self.ws.send(self.queue.popleft())
            except Exception:
                pass
        await self.ws.close(code, reason)

    async def writer(self) -> None:
        while not self.closing:
            await self.ready.wait()
            self.ready.clear()
            while self.queue and not self.closing:
                frame = self.queue.popleft()
                self.queued_bytes -= len(frame)
                await self.ws.send(frame)


class Gateway:
    """Serves ``host:port`` until ``stop`` is set, bridging to ``<prefix>/...`` on the zenoh ``session``."""

    def __init__(self, cfg, session, *, host: str, port: int, token: str):
        self.cfg = cfg
        self.gw = cfg.gateway
        self.session = session
        self.prefix = cfg.prefix
        self.host, self.port = host, port
        self.token = token
        self.convention = cfg.xr.world_convention
        self.max_payload = cfg.xr.max_payload_bytes
        self.max_frame = self.max_payload + protocol.ENVELOPE_SLACK_BYTES
        self.conns: set[Connection] = set()
        self.stats = collections.Counter()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._pubs = {}
        self._subs = []
        self.bound_port: int | None = None
        # Whether the daemon's liveliness token <prefix>/alive is there (the CLI waits for it before
        # serving); a change is told to every connected app.
        self.daemon_alive = True
        self.daemon_gone_at: str | None = None

    # --- zenoh side --------------------------------------------------------------------------
    def _open_zenoh(self) -> None:
        for key in protocol.PUT_KEYS:
            self._pubs[key] = self.session.declare_publisher(f"{self.prefix}/{key}", encoding=JSON_ENCODING)
        for key in protocol.SUB_KEYS:
            self._subs.append(self.session.declare_subscriber(f"{self.prefix}/{key}", self._on_sample(key)))
        self._subs.append(self.session.liveliness().declare_subscriber(f"{self.prefix}/alive", self._on_alive,
                                                                        history=True))

    def _on_alive(self, sample) -> None:   # a zenoh thread
        import zenoh

        alive = sample.kind != zenoh.SampleKind.DELETE
        loop = self._loop
        if loop is not None and not loop.is_closed():
            loop.call_soon_threadsafe(self._daemon_changed, alive)

    def _daemon_changed(self, alive: bool) -> None:
        if alive == self.daemon_alive:
            return
        self.daemon_alive = alive
        st = self.cfg.station
        if alive:
            self.daemon_gone_at = None
            message = f"the daemon of station {st} is back"
            log.info("gateway: %s", message)
            frames = [protocol.daemon_frame(True, message)]
        else:
            self.daemon_gone_at = time.strftime("%H:%M:%S")
            message = (f"the daemon of station {st} is gone (its liveliness token went at {self.daemon_gone_at}): "
                       "puts go nowhere and gets get no reply until it is back")
            log.warning("gateway: %s", message)
            frames = [protocol.daemon_frame(False, message), protocol.error_frame("daemon_gone", message)]
        for conn in list(self.conns):
            for frame in frames:
                conn.enqueue(frame)

    def _on_sample(self, key: str):
        def cb(sample) -> None:        # a zenoh thread
            raw = sample.payload.to_bytes()
            try:
                json.loads(raw)
            except (ValueError, UnicodeDecodeError):
                self.stats["bad_samples_from_zenoh"] += 1
                return
            loop = self._loop
            if loop is not None and not loop.is_closed():
                loop.call_soon_threadsafe(self._fanout, key, protocol.sample_frame(key, raw))
        return cb

    def _fanout(self, key: str, frame: str) -> None:
        for conn in list(self.conns):
            if key in conn.subs:
                conn.enqueue(frame)

    def _query(self, key: str, payload: bytes | None):
        """Blocking zenoh get (run on a worker thread): ('ok' | 'err', bytes) or None when nobody answered."""
        kwargs = {"timeout": QUERY_TIMEOUT_S}
        if payload is not None:
            kwargs["payload"] = payload
        for reply in self.session.get(f"{self.prefix}/{key}", **kwargs):
            if reply.ok is not None:
                return "ok", reply.ok.payload.to_bytes()
            if reply.err.payload.to_bytes() == b"Timeout":   # zenoh's own reply: nobody answered in time
                return None
            return "err", reply.err.payload.to_bytes()
        return None

    # --- WebSocket side ----------------------------------------------------------------------
    def _process_request(self, connection, request):
        if not self.token:
            # No token (loopback only): a web page the station's own browser opens from another site
            # must not drive calibrations through it. Browsers always send Origin; native apps do not.
            origin = request.headers.get("Origin")
            if origin is not None and not _loopback_origin(origin):
                self.stats["refused_origin"] += 1
                return connection.respond(HTTPStatus.FORBIDDEN,
                                          f"hapticalign gateway: a page from {origin[:100]} may not connect without a "
                                          "token (serve it from localhost, or set gateway.token_file)\n")
            return None
        given = parse_qs(urlsplit(request.path).query).get("token", [""])[0]
        auth = request.headers.get("Authorization", "")
        if auth.lower().startswith("bearer "):
            given = given or auth[7:].strip()
        if not hmac.compare_digest(given.encode(), self.token.encode()):
            self.stats["refused_token"] += 1
            return connection.respond(HTTPStatus.UNAUTHORIZED,
                                      "hapticalign gateway: wrong or missing token (send ?token=... or Authorization: Bearer ...)\n")
        return None

    def _hello(self) -> str:
        g = self.gw
        return json.dumps({
            "op": "hello", "station": self.cfg.station, "prefix": self.prefix, "convention": self.convention,
            "daemon_alive": self.daemon_alive,
            "put": list(protocol.PUT_KEYS), "sub": list(protocol.SUB_KEYS), "get": list(protocol.GET_KEYS),
            "limits": {"max_payload_bytes": self.max_payload, "max_frame_bytes": self.max_frame, "rate_hz": g.rate_hz,
                       "burst": g.burst, "max_queue_bytes": g.max_queue_bytes, "max_queries": g.max_queries},
        })

    async def _handle(self, ws) -> None:
        sock = ws.transport.get_extra_info("socket")
        if sock is not None:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, self.gw.send_buffer_bytes)
        conn = Connection(ws, self.gw, str(ws.remote_address))
        self.conns.add(conn)
        self.stats["connections"] += 1
        conn.enqueue(self._hello())
        writer = asyncio.get_running_loop().create_task(conn.writer())
        try:
            async for frame in ws:
                if conn.closing:
                    break
                self._on_frame(conn, frame)
        except Exception as exc:   # websockets' ConnectionClosed* and anything the socket raised
            log.info("gateway: %s gone: %s", conn.peer, exc)
        finally:
            conn.closing = True
            self.conns.discard(conn)
            writer.cancel()
            self.stats.update(conn.counts)
        if conn.close_task is not None:
            # returning first would let websockets close with 1000 and lose the code and reason
            await asyncio.shield(conn.close_task)

    def _on_frame(self, conn: Connection, frame) -> None:
        if not conn.bucket.take():
            conn.counts["rate_limited"] += 1
            if conn.bucket.refused >= self.gw.flood_close_after:
                conn.close(POLICY_VIOLATION, f"flood: {conn.bucket.refused} frames over the rate limit of "
                                             f"{self.gw.rate_hz:g}/s (burst {self.gw.burst})", flush=True)
            elif time.monotonic() - conn.last_rate_error >= 1.0:     # one error a second, not one per frame
                conn.last_rate_error = time.monotonic()
                conn.enqueue(protocol.error_frame(
                    "rate_limited", f"over {self.gw.rate_hz:g} frames/s (burst {self.gw.burst}): "
                                    f"{conn.bucket.refused} dropped so far; {self.gw.flood_close_after} and the connection is closed"))
            return
        try:
            msg = protocol.parse_frame(frame, convention=self.convention, max_payload_bytes=self.max_payload,
                                       host_time_ns=time.monotonic_ns())
        except protocol.FrameError as exc:
            conn.counts["bad_" + exc.reason] += 1
            conn.enqueue(protocol.error_frame(exc.reason, str(exc)))
            return
        if isinstance(msg, protocol.Put):
            try:
                self._pubs[msg.key].put(msg.payload)
                conn.counts["put"] += 1
            except Exception as exc:
                conn.enqueue(protocol.error_frame("zenoh", f"put {msg.key}: {exc}", key=msg.key))
        elif isinstance(msg, protocol.Sub):
            conn.subs.update(msg.keys)
        else:
            if conn.inflight >= self.gw.max_queries:
                conn.enqueue(protocol.error_frame("busy", f"get {msg.key}: {conn.inflight} queries already in flight "
                                                  f"(gateway.max_queries)", key=msg.key, request_id=msg.id))
                return
            conn.inflight += 1
            asyncio.get_running_loop().create_task(self._answer(conn, msg))

    async def _answer(self, conn: Connection, msg: protocol.Get) -> None:
        try:
            got = await asyncio.get_running_loop().run_in_executor(None, self._query, msg.key, msg.payload)
        except Exception as exc:
            got = exc
        finally:
            conn.inflight -= 1
        if got is None and not self.daemon_alive:
            conn.enqueue(protocol.error_frame("daemon_gone", f"get {msg.key}: the daemon of station {self.cfg.station} "
                                              f"is gone (since {self.daemon_gone_at})", key=msg.key, request_id=msg.id))
        elif got is None:
            conn.enqueue(protocol.error_frame("zenoh", f"get {msg.key}: no reply from the daemon of station "
                                              f"{self.cfg.station} within {QUERY_TIMEOUT_S:g} s (it is up, but busy)",
                                              key=msg.key, request_id=msg.id))
        elif isinstance(got, Exception):
            conn.enqueue(protocol.error_frame("zenoh", f"get {msg.key}: {got}", key=msg.key, request_id=msg.id))
        else:
            kind, body = got
            conn.enqueue(protocol.reply_frame(msg.key, msg.id, **{kind: body}))

    async def serve(self, stop: asyncio.Event, on_ready=None) -> None:
        from websockets.asyncio.server import serve

        self._loop = asyncio.get_running_loop()
        self._open_zenoh()
        try:
            async with serve(self._handle, self.host, self.port, max_size=self.max_frame,
                             process_request=self._process_request, close_timeout=CLOSE_TIMEOUT_S,
                             max_queue=16) as server:
                self.bound_port = next(iter(server.sockets)).getsockname()[1]
                if on_ready is not None:
                    on_ready(self)
                await stop.wait()
        finally:
            for sub in self._subs:
                sub.undeclare()
            for pub in self._pubs.values():
                pub.undeclare()
