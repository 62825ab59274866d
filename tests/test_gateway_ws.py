"""The WebSocket gateway end to end: the simulated Touch on a real pty, the daemon and the gateway as
their own processes over real zenoh on loopback, and XR apps that speak only WebSocket (the
``websockets`` library's client), publishing and subscribing with the zenoh API's keys and payloads."""
import json
import socket
import subprocess
import sys
import time
import uuid

import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from daemon_scene import DaemonProcess
from gateway_support import GatewayProcess, WsClient, WsFeeder
from hapticalign.core import pose_error
from hapticalign.daemon.payloads import pose_from_message
from hapticalign.daemon.zenoh_config import loopback_endpoint
from hapticalign.sim_devices.physical import NoiseProfile
from hapticalign.sim_devices.physical.scenario import Scenario
from hapticalign.sim_devices.timeline import Timeline, TimelineScenario
from hapticalign.sim_devices.touch import SimTouch

pytestmark = pytest.mark.timeout(120)
TOUCH_HZ = 250.0   # as in test_daemon_integration: honest on a loaded 2-core machine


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


def test_whole_calibration_through_the_gateway(tmp_path):
    """Headset and app over WebSocket only: 8 presses -> base pose within 5 mm / 1 deg of the truth,
    the stylus drawn where the simulated stylus truly is, and the commands answered."""
    sc = Scenario(9, n_presses=8, noise=NoiseProfile.low(), move_s=(0.5, 0.8))
    st = Station(tmp_path, sc, "[session]\nfinish_count = 8\n")
    app = feeder = None
    try:
        app = WsClient(st.gateway.url)
        assert app.wait(lambda: app.of("hello"), 5)
        hello = app.of("hello")[0]
        assert hello["prefix"] == f"hapticalign/{st.station}" and hello["convention"] == "openxr"
        app.send({"op": "sub", "keys": ["base_pose", "status", "stylus"]})
        feeder = WsFeeder(sc, st.gateway.url, timeline=st.timeline).start()
        wait_ready(app, st)
        kind, err = app.get("base_pose")
        assert kind == "err" and "not calibrated" in err["error"]
        st.timeline.release()
        got_final = app.wait(lambda: any(f["payload"]["final"] for f in app.of("sample", "base_pose")), sc.duration_s + 15)
        kind, status = app.get("status")
        assert got_final, {k: status[k] for k in ("state", "presses", "rejections", "streams", "last_error")}
        assert status["presses"]["accepted"] == 8 and status["state"] == "finished"
        # nothing the headset sent over the gateway was refused, by it or by the daemon
        assert status["malformed"]["total"] == 0 and not feeder.client.of("error"), feeder.client.of("error")[:3]
        assert status["streams"]["hmd"]["seq_gaps"] == 0 and status["streams"]["fingertip"]["seq_gaps"] == 0
        assert status["streams"]["hmd"]["received"] > 100
        final = next(f["payload"] for f in app.of("sample", "base_pose") if f["payload"]["final"])
        est = pose_from_message(final, convention="openxr")
        dpos, ang = pose_error(est, sc.truth)
        assert np.linalg.norm(dpos) < 0.005, f"{np.linalg.norm(dpos) * 1000:.2f} mm from the truth"
        assert ang < 1.0
        assert [f["payload"]["n_presses"] for f in app.of("sample", "base_pose")] == [6, 7, 8]
        # physical invariant: the stylus the app is sent sits where the simulated stylus is in the world
        assert app.wait(lambda: len(app.of("sample", "stylus")) >= 30, 3.0)
        stylus = app.of("sample", "stylus")[-1]["payload"]
        w = pose_from_message(stylus, convention="openxr")
        truth_w = sc.truth @ sc.stylus_pose(st.timeline.scenario_time_s(stylus["t_ns"]))
        assert np.linalg.norm(w.translation - truth_w.translation) < 0.01
        # guidance reached the app while collecting
        assert any(f["payload"]["guidance"]["next"] for f in app.of("sample", "status")
                   if f["payload"]["state"] == "collecting")
        # commands are zenoh queries on cmd/<name>: reset forgets the calibration
        kind, reply = app.get("cmd/reset", {"reason": "test"})
        assert kind == "ok" and reply["ok"] and reply["command"] == "reset" and reply["state"] == "idle", reply
        kind, err = app.get("base_pose")
        assert kind == "err" and "not calibrated" in err["error"]
        kind, reply = app.get("cmd/finish")
        assert kind == "ok" and not reply["ok"] and reply["error"], reply
    finally:
        for c in (feeder, app):
            if c is not None:
                c.stop() if c is feeder else c.close()
        st.stop()
