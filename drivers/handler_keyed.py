"""Keyed TCP transport: frames from a bridge across a network, each one authenticated
(docs/protocol.md, "Keyed link"; drivers/link_auth.py).

URL format:  keyed://HOST:PORT?key=/ABSOLUTE/PATH/bridge.key | keyed://HOST:PORT?key=NAME
Example:     open_device("keyed://192.0.2.10:7700?key=/etc/hapticalign/keys/lab1/bridge.key")
             open_device("keyed://192.0.2.10:7700?key=bridge.key")   # the service's credential
             # on the Windows PC: hapticalign_bridge.exe --tcp 0.0.0.0:7700 --key C:\\ProgramData\\hapticalign\\bridge.key

A plain NAME is a systemd credential: ``$CREDENTIALS_DIRECTORY/NAME`` (the unit's
``LoadCredential=bridge.key:/etc/hapticalign/keys/<station>/bridge.key``, docs/service.md), as the
unit hands the daemon its zenoh keys.

The daemon connects, answers the bridge's handshake and checks its proof; a bridge that does not
prove the station key (a wrong key, a keyless bridge, an impostor) raises LinkAuthError, which the
reader counts (``auth_failures``) and tries again later, as for an absent device. After that
every record's tag and counter are checked: forged and replayed frames are dropped and counted
(``forged_frames``, ``replayed_frames``), never decoded. A connection refused is a bridge not
running (waited for); an end of stream is a disconnect (connected again).
"""
from __future__ import annotations

import os
import socket
import time
import urllib.parse

from hapticalign.drivers.socket_stream import SocketStreamDevice
from hapticalign.drivers.link_auth import (
    HELLO_SIZE, PROOF_SIZE, Handshake, KeyedStreamDecoder, load_key)
from hapticalign.errors import DeviceError, LinkAuthError

HANDSHAKE_S = 2.0   # the bridge gives up on an answer after 2 s too (bridge_tcp.c)


def parse_keyed_url(url: str) -> tuple[str, int, str]:
    """(host, port, key as given) of ``keyed://HOST:PORT?key=PATH|NAME``; DeviceError naming the problem."""
    parsed = urllib.parse.urlsplit(url)
    query = urllib.parse.parse_qs(parsed.query)
    try:
        port = parsed.port
    except ValueError:
        port = None
    key = query.get("key", [""])[-1]
    if parsed.scheme != "keyed" or not parsed.hostname or not port or parsed.path not in ("", "/"):
        raise DeviceError(f"{url}: expected keyed://HOST:PORT?key=/PATH/bridge.key with a port from 1 to 65535")
    if set(query) - {"key"} or not (key.startswith("/") or (key and "/" not in key)):
        raise DeviceError(f"{url}: give the bridge key as the one option: ?key=/ABSOLUTE/PATH/bridge.key, or "
                          "?key=NAME for the systemd credential NAME")
    return parsed.hostname, port, key


def key_path(url: str, key: str) -> str | None:
    """The key file's path: an absolute path as it is, a NAME under $CREDENTIALS_DIRECTORY; None
    for a NAME outside a unit that has credentials."""
    if key.startswith("/"):
        return key
    folder = os.environ.get("CREDENTIALS_DIRECTORY")
    return os.path.join(folder, key) if folder else None


def check_url(url: str) -> None:
    """DeviceError unless the URL is well formed and its key file holds a usable key (a missing key
    is a configuration error, not a device to wait for). A credential NAME checked outside its
    unit (``hapticalign config check`` by the operator) passes: only the service can read it."""
    _, _, key = parse_keyed_url(url)
    path = key_path(url, key)
    if path is not None:
        load_key(path)


def _recv_exact(sock: socket.socket, n: int, deadline: float, url: str) -> bytes:
    data = b""
    while len(data) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            raise LinkAuthError(f"{url}: no complete handshake from the bridge within {HANDSHAKE_S:g} s")
        sock.settimeout(left)
        try:
            chunk = sock.recv(n - len(data))
        except socket.timeout:
            continue
        except OSError as exc:
            raise DeviceError(f"{url}: device disconnected during the handshake ({exc})") from None
        if not chunk:
            return data
        data += chunk
    return data


class KeyedLinkDevice(SocketStreamDevice):
    """Frames from a keyed TCP link, each checked before it is decoded."""

    def __init__(self, url: str, timeout: float = 0.1) -> None:
        super().__init__(url, timeout)
        host, port, key_name = parse_keyed_url(url)
        path = key_path(url, key_name)
        if path is None:
            raise DeviceError(f"{url}: key={key_name} names a systemd credential, but $CREDENTIALS_DIRECTORY is not set "
                              "(outside the unit give the key file's absolute path)")
        key = load_key(path)
        try:
            self._sock = socket.create_connection((host, port), timeout=HANDSHAKE_S)
        except OSError as exc:
            raise DeviceError(f"{url}: no such device (bridge not reachable: {exc.strerror or exc})") from None
        try:
            self.decoder = KeyedStreamDecoder(self._handshake(key))
        except BaseException:
            self._sock.close()
            raise
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock.setblocking(False)

    def _handshake(self, key: bytes) -> bytes:
        deadline = time.monotonic() + HANDSHAKE_S
        hello = _recv_exact(self._sock, HELLO_SIZE, deadline, self.url)
        if len(hello) < HELLO_SIZE:
            raise DeviceError(f"{self.url}: device disconnected before its handshake")
        hs = Handshake(key)
        try:
            answer = hs.answer(hello)
        except LinkAuthError as exc:
            raise LinkAuthError(f"{self.url}: refused: {exc}") from None
        self._sock.sendall(answer)
        proof = _recv_exact(self._sock, PROOF_SIZE, deadline, self.url)
        if len(proof) < PROOF_SIZE:
            # the bridge closes on an answer made with another key
            raise LinkAuthError(f"{self.url}: refused: the bridge hung up on our answer: it holds another station key")
        try:
            return hs.finish(proof)
        except LinkAuthError as exc:
            raise LinkAuthError(f"{self.url}: refused: {exc}") from None


def open_url(url: str, timeout: float = 0.1, **options) -> KeyedLinkDevice:
    # options (the daemon's read_period_ms for serial ports) do not apply: a socket read wakes per chunk
    return KeyedLinkDevice(url, timeout)
