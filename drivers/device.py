"""The device object every transport returns (python-can ``Bus`` style).

A backend implements ``_recv_internal(timeout)`` (one StylusState or None) and, if it can,
``_send_internal(data)``; byte-stream backends subclass ``StreamDevice`` and implement ``_read``
instead. ``recv`` never raises for a bad frame (it is counted); it raises ``DeviceError`` only when
the transport itself has gone (unplugged, closed). ``shutdown`` is safe to call twice.
"""
from __future__ import annotations

import collections
import time

from hapticalign.core import StylusState
from hapticalign.drivers.protocol import StreamDecoder
from hapticalign.errors import DeviceError

SEQ_MOD = 1 << 32


class StylusDevice:
    """One open stylus device: ``recv`` states, read ``stats``, ``shutdown`` once or more."""

    def __init__(self, url: str, timeout: float = 0.1) -> None:
        self.url = url
        self.timeout = timeout
        self._closed = False
        self._last_seq: int | None = None
        self.gaps = 0
        self.lost_frames = 0

    # -- backend interface -------------------------------------------------------------------
    def _recv_internal(self, timeout: float) -> StylusState | None:
        raise NotImplementedError

    def _send_internal(self, data: bytes) -> None:
        raise DeviceError(f"{self.url}: this transport is read-only")

    def _shutdown_internal(self) -> None:
        pass

    def _backend_counters(self) -> dict:
        return {}

    # -- public ------------------------------------------------------------------------------
    def recv(self, timeout: float | None = None) -> StylusState | None:
        """Next stylus state (SI, {D}) or None after ``timeout`` s; DeviceError if the device is gone."""
        if self._closed:
            raise DeviceError(f"{self.url}: device is shut down")
        timeout = self.timeout if timeout is None else timeout
        state = self._recv_internal(timeout)  # the common case: one read, one state
        if state is not None:
            self._track_sequence(state.sequence)
            return state
        deadline = time.monotonic() + timeout
        while True:
            remaining = max(0.0, deadline - time.monotonic())
            state = self._recv_internal(remaining)
            if state is not None:
                self._track_sequence(state.sequence)
                return state
            if remaining <= 0.0:
                return None

    def send(self, data: bytes) -> None:
        """Write raw bytes to the transport (loop:// and tests; a real Touch ignores them)."""
        if self._closed:
            raise DeviceError(f"{self.url}: device is shut down")
        self._send_internal(bytes(data))

    def shutdown(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._shutdown_internal()

    @property
    def closed(self) -> bool:
        return self._closed

    def stats(self) -> dict:
        """Counters since open: frames, gaps, lost_frames, crc_failures, resyncs, invalid_frames, ..."""
        out = {"frames": 0, "crc_failures": 0, "resyncs": 0, "bytes_skipped": 0, "invalid_frames": 0,
               "unsupported_version": 0}
        out.update(self._backend_counters())
        out["gaps"] = self.gaps
        out["lost_frames"] = self.lost_frames
        return out

    def _track_sequence(self, seq: int) -> None:
        last = self._last_seq
        self._last_seq = seq
        if last is not None and seq != last + 1:
            step = (seq - last) % SEQ_MOD
            if step != 1:
                self.gaps += 1
                # a step "backwards" is a device restart, not 4 billion lost frames
                if step < SEQ_MOD // 2:
                    self.lost_frames += step - 1

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.shutdown()

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.url!r}{' closed' if self._closed else ''}>"


class StreamDevice(StylusDevice):
    """A byte-stream backend (serial, pty, socket, loop, sim): implements ``_read(timeout) -> bytes``."""

    def __init__(self, url: str, timeout: float = 0.1) -> None:
        super().__init__(url, timeout)
        self.decoder = StreamDecoder()
        self._pending: collections.deque = collections.deque()

    def _read(self, timeout: float) -> bytes:
        raise NotImplementedError

    def _recv_internal(self, timeout: float) -> StylusState | None:
        if self._pending:
            return self._pending.popleft()
        data = self._read(timeout)
        if not data:
            return None
        host_ns = time.monotonic_ns()
        frames = self.decoder.feed(data)
        if not frames:
            return None
        states = [f.to_state(host_ns) for f in frames]
        self._pending.extend(states[1:])
        return states[0]

    def _backend_counters(self) -> dict:
        return self.decoder.counters()
