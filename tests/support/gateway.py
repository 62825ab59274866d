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

import numpy as np

from support.daemon_process import DaemonProcess, LoggedProcess
from hapticalign.sim_devices import xr_frames
from hapticalign.zenoh_config import loopback_endpoint
from hapticalign.sim_devices.timeline import Timeline, TimelineScenario
from hapticalign.sim_devices.touch import SimTouch

TOUCH_HZ = 250.0   # as in test_daemon_integration: honest on a loaded 2-core machine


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


class WsFeeder:
    """The scenario's HMD and fingertip over the gateway (openxr convention, t_ns on host monotonic),
    at the scenario time of ``timeline``: the zenoh-free twin of daemon_scene.XrFeeder."""

    def __init__(self, scenario, url: str, *, timeline, convention: str = "openxr", seed: int = 1):
        self.sc = scenario
        self.timeline = timeline
        self.conv = convention
        self.rng = np.random.default_rng(seed)
        self.client = WsClient(url)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.sent = {"hmd": 0, "fingertip": 0}

    def start(self):
        self._thread.start()
        return self

    def stop(self):
        self._stop.set()
        self._thread.join(timeout=2)
        self.client.close()

    def _pose(self, pose, now):
        position, quat = xr_frames.app_pose(pose, self.conv)     # as an XR runtime writes the scene
        return {"t_ns": now, "position": position, "orientation": quat}

    def _run(self):
        hmd_dt = int(1e9 / self.sc.noise.hmd_rate_hz)
        hand_dt = int(1e9 / self.sc.noise.hand_rate_hz)
        next_h = next_f = time.monotonic_ns()
        while not self._stop.is_set():
            now = time.monotonic_ns()
            if self.timeline.finished(now - 1_000_000_000):
                break
            t = self.timeline.scenario_time_s(now)
            if now >= next_h:
                next_h = max(next_h + hmd_dt, now - hmd_dt)
                msg = self._pose(self.sc.measure_hmd(t, self.rng), now)
                msg["seq"] = self.sent["hmd"]
                self.client.send({"op": "put", "key": "xr/hmd", "payload": msg})
                self.sent["hmd"] += 1
            if now >= next_f:
                next_f = max(next_f + hand_dt, now - hand_dt)
                pose, tracked = self.sc.measure_fingertip(t, self.rng)
                if tracked:
                    msg = {**self._pose(pose, now), "tracked": True, "confidence": 0.9}
                else:
                    msg = {"t_ns": now, "tracked": False, "confidence": 0.0}
                msg["seq"] = self.sent["fingertip"]
                self.client.send({"op": "put", "key": "xr/fingertip", "payload": msg})
                self.sent["fingertip"] += 1
            self._stop.wait(0.002)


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
