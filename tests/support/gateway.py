"""Test support for the WebSocket gateway (not a test module): the gateway as its own process, and a
headset that speaks only WebSocket (the ``websockets`` library's client), publishing what
``daemon_scene.XrFeeder`` publishes over zenoh."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

import uuid

from support.daemon_process import DaemonProcess, LoggedProcess
from support.daemon_scene import TOUCH_HZ, HeadsetFeeder
from hapticalign.zenoh_config import loopback_endpoint
from hapticalign.sim_devices.timeline import Timeline, TimelineScenario
from hapticalign.sim_devices.touch import SimTouch


class GatewayProcess(LoggedProcess):
    """``hapticalign gateway ws`` on a free loopback port, its stdout's ready line read for the URL."""

    what = "gateway"

    def __init__(self, tmp_path, *, config, endpoint: str, station: str, extra=(), env=None, timeout=20.0):
        self.log = open(tmp_path / f"gateway-{station}.log", "w+")
        base = {k: v for k, v in os.environ.items() if not k.startswith("HAPTICALIGN_")}
        base.update(env or {})
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "hapticalign", "gateway", "ws", "--config", str(config), "--station", station,
             "--listen", "127.0.0.1:0", "--connect", endpoint, *extra],
            stdout=subprocess.PIPE, stderr=self.log, env=base, text=True)
        self.ready = self._ready(timeout)
        self.url = self.ready["url"]

    def _ready(self, timeout):
        got = {}

        def read():
            line = self.proc.stdout.readline()
            if line:
                got.update(json.loads(line))

        t = threading.Thread(target=read, daemon=True)
        t.start()
        t.join(timeout)
        if not got:
            self.terminate()
            raise AssertionError("gateway never said ready:\n" + self.log_text()[-3000:])
        return got

    def terminate(self, timeout: float = 10.0) -> int:
        return super().terminate(timeout)


class WsClient:
    """A ``websockets`` sync client of the gateway: a reader thread files every frame by op and key."""

    def __init__(self, url: str, **connect_kwargs):
        from websockets.sync.client import connect

        # entered as a context manager: websockets >= 17.1 warns about a bare connect()
        self.ws = connect(url, **connect_kwargs).__enter__()
        self.frames: list[dict] = []
        self.closed_with = None
        self._lock = threading.Lock()
        self._next_id = 0
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self):
        from websockets.exceptions import ConnectionClosed

        try:
            for text in self.ws:
                with self._lock:
                    self.frames.append(json.loads(text))
        except ConnectionClosed as exc:
            self.closed_with = exc
        if self.closed_with is None:
            self.closed_with = self.ws.protocol.close_exc

    def send(self, obj) -> None:
        self.ws.send(json.dumps(obj))

    def of(self, op: str, key: str | None = None) -> list[dict]:
        with self._lock:
            return [f for f in self.frames if f["op"] == op and (key is None or f.get("key") == key)]

    def wait(self, pred, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return True
            time.sleep(0.02)
        return False

    def get(self, key: str, payload=None, timeout: float = 8.0):
        """A query through the gateway: ("ok" | "err", body); AssertionError on an error frame or none."""
        with self._lock:
            self._next_id += 1
            rid = self._next_id
        frame = {"op": "get", "key": key, "id": rid}
        if payload is not None:
            frame["payload"] = payload
        self.send(frame)
        answer = []

        def found():
            with self._lock:
                answer.extend(f for f in self.frames if f.get("id") == rid and f["op"] in ("reply", "error"))
            return bool(answer)

        assert self.wait(found, timeout), f"no answer to get {key}"
        a = answer[0]
        assert a["op"] == "reply", a
        return ("ok", a["ok"]) if "ok" in a else ("err", a["err"])

    def close(self):
        self.ws.close()
        self._thread.join(timeout=2)


class WsFeeder(HeadsetFeeder):
    """``HeadsetFeeder`` over the gateway's WebSocket (the zenoh-free twin of ``XrFeeder``); an
    untracked fingertip sample carries no position."""

    untracked_position = None

    def __init__(self, scenario, url: str, *, timeline, convention: str = "openxr", seed: int = 1):
        super().__init__(scenario, timeline=timeline, convention=convention, seed=seed)
        self.client = WsClient(url)

    def _send(self, kind: str, msg: dict) -> None:
        self.client.send({"op": "put", "key": f"xr/{kind}", "payload": msg})

    def _close(self) -> None:
        self.client.close()


class Station:
    """Touch on a pty (world frozen until ``release``) + daemon + gateway, torn down in reverse."""

    def __init__(self, tmp_path, sc, toml="", gateway_extra=(), gateway_env=None):
        self.sc = sc
        self.station = "g" + uuid.uuid4().hex[:8]
        ep, link = loopback_endpoint(), tmp_path / "touch"
        self.timeline = Timeline(sc.duration_s)
        view = TimelineScenario(sc, self.timeline, 0)
        self.touch = SimTouch(view, rate_hz=TOUCH_HZ, clock="monotonic", loop=False, link=str(link))
        self.touch.start()
        view.origin_ns = self.touch.started_ns
        self.daemon = DaemonProcess(tmp_path, device=str(link), endpoint=ep, station=self.station, toml=toml)
        self.gateway = None
        try:
            self.gateway = GatewayProcess(tmp_path, config=self.daemon.config, endpoint=ep, station=self.station,
                                          extra=gateway_extra, env=gateway_env)
        except BaseException:
            self.stop()
            raise

    def stop(self):
        self.touch.stop()
        gw_code = self.gateway.terminate() if self.gateway is not None else 0
        d_code = self.daemon.terminate()
        assert d_code == 0, self.daemon.log_text()[-3000:]
        assert gw_code == 0, self.gateway.log_text()[-3000:]


def wait_ready(client, station, timeout=20.0):
    """Until the daemon answers through the gateway and reads the simulated Touch."""
    end = time.monotonic() + timeout
    st = None
    while time.monotonic() < end:
        assert station.daemon.proc.poll() is None, station.daemon.log_text()[-3000:]
        try:
            kind, st = client.get("status", timeout=2.0)
        except AssertionError:
            continue
        if kind == "ok" and st["device"]["connected"] and st["streams"]["stylus"]["received"] > 10:
            return st
        time.sleep(0.1)
    raise AssertionError(f"daemon never came up: {st}\n" + station.daemon.log_text()[-3000:])
