"""The suite's one zenoh client of a station's daemon, as an independent XR app is: ``base_pose``,
``status`` and ``stylus`` by subscription (each with its arrival time), status and commands by query."""
from __future__ import annotations

import json
import time

from support.wait import until


class StationClient:
    def __init__(self, endpoint: str, prefix: str):
        import zenoh

        from hapticalign.zenoh_config import build_config

        self.session = zenoh.open(build_config(connect=[endpoint]))
        self.prefix = prefix
        self.msgs: dict[str, list] = {"base_pose": [], "status": [], "stylus": []}   # (arrival ns, message)
        self.encodings: set[str] = set()
        self._subs = [self.session.declare_subscriber(f"{prefix}/{k}", self._on(k)) for k in self.msgs]

    def _on(self, kind):
        def cb(sample):
            self.encodings.add(str(sample.encoding))
            self.msgs[kind].append((time.monotonic_ns(), json.loads(sample.payload.to_bytes())))
        return cb

    @property
    def base_poses(self) -> list[dict]:
        """The base_pose messages received, in order."""
        return [m for _, m in self.msgs["base_pose"]]

    def get(self, suffix: str, payload=None, timeout: float = 5.0):
        """Query ``<prefix>/<suffix>``: (True, reply) or (False, error reply); AssertionError without one."""
        replies = list(self.session.get(f"{self.prefix}/{suffix}", payload=payload, timeout=timeout))
        assert replies, f"no reply from {suffix}"
        r = replies[0]
        return (True, json.loads(r.ok.payload.to_bytes())) if r.ok is not None else (False, json.loads(r.err.payload.to_bytes()))

    def _ok(self, suffix: str, timeout: float):
        """The OK reply to a query, or None (no daemon answering yet, or an error reply)."""
        try:
            ok, reply = self.get(suffix, timeout=timeout)
        except Exception:
            return None
        return reply if ok else None

    def status(self):
        """The daemon's status by query; None while it does not answer (starting)."""
        return self._ok("status", 1.0)

    def command(self, name: str):
        """``cmd/<name>``'s OK reply, or None."""
        return self._ok(f"cmd/{name}", 6.0)

    def wait(self, pred, timeout: float) -> bool:
        """Until ``pred()`` holds (True) or ``timeout`` s pass (False)."""
        return bool(until(pred, timeout))

    def wait_status(self, pred, timeout: float, proc=None) -> dict:
        """Until a queried status satisfies ``pred``; that status. AssertionError on timeout or if ``proc`` exits."""
        last = {}

        def matched():
            st = self.status()
            if st is not None:
                last["st"] = st
            return st if st is not None and pred(st) else None

        try:
            return until(matched, timeout, "a status to match", every=0.1, proc=proc)
        except AssertionError as exc:
            st = last.get("st")
            raise AssertionError(f"{exc}; last: {st and {k: st.get(k) for k in ('state', 'device', 'recording', 'last_error')}}") from None

    def close(self) -> None:
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:
                pass
        self.session.close()


def open_as_client(zenoh_config, daemon, timeout: float = 30.0):
    """A zenoh session from ``zenoh_config`` (a station's ``client.json5``: its credentials), tried
    until ``daemon`` (a ``DaemonProcess``) listens; AssertionError with its log if it exits first or
    ``timeout`` s pass."""
    import zenoh

    from hapticalign.zenoh_config import build_config

    def opened():
        try:
            return zenoh.open(build_config(zenoh_config))
        except Exception:
            assert daemon.proc.poll() is None, daemon.log_text()[-2000:]
            return None

    try:
        return until(opened, timeout, f"a zenoh session with {zenoh_config}", every=0.2)
    except AssertionError as exc:
        raise AssertionError(f"{exc}\n{daemon.log_text()[-2000:]}") from None
