"""Hostile input against the daemon process end to end (issue 15): the simulated Touch on a real pty,
the simulated headset and a hostile peer over real zenoh on loopback.

- One schema-valid fingertip sample stamped 3 s ahead of the headset's clock, 0.3 s before a press,
  and absurd-but-valid samples (t_ns 1e15, -1e18, 99 m) cost no press: every press is accepted,
  each bad sample is refused with its reason, nothing counts as an internal error.
- A 5,000-digit integer on a stream and in a cmd/start query: refused as not_json; the query
  gets a reply that says so.
Physical invariant: the final estimate lies within 2 cm of the simulated truth.
"""
import json
import threading
import time

import numpy as np
import pytest

from support.daemon_scene import XrFeeder
from support.daemon_scene import TOUCH_HZ, start_daemon, wait_ready
from support.station_client import StationClient
from hapticalign.core import pose_error
from hapticalign.daemon.wire.payloads import pose_from_message
from hapticalign.zenoh_config import loopback_endpoint
from hapticalign.sim_devices.physical import NoiseProfile
from hapticalign.sim_devices.physical.scenario import Scenario
from hapticalign.sim_devices.timeline import Timeline, TimelineScenario
from hapticalign.sim_devices.touch import SimTouch

pytestmark = pytest.mark.timeout(120)
HUGE = "9" * 5000


def test_one_future_stamp_and_absurd_values_cost_no_press(tmp_path):
    sc = Scenario(11, n_presses=7, noise=NoiseProfile.low(), move_s=(0.5, 0.7), hold_s=0.4, lead_in_s=0.5)
    ep, link = loopback_endpoint(), tmp_path / "touch"
    timeline = Timeline(sc.duration_s)
    view = TimelineScenario(sc, timeline, 0)
    touch = SimTouch(view, rate_hz=TOUCH_HZ, clock="monotonic", loop=False, link=str(link))
    daemon, prefix = start_daemon(tmp_path, link, ep, "[session]\nfinish_count = 7\n")
    client = StationClient(ep, prefix)
    feeder = None
    sent = {"clock": 0, "late": 0, "range": 0, "schema": 0, "not_json": 0}

    def tip(t_ns, pos=(0.1, 1.0, -0.4)):
        return json.dumps({"t_ns": int(t_ns), "tracked": True, "position": list(pos), "confidence": 0.9}).encode()

    def hostile():
        # 0.3 s before press 2 (index 1): one fingertip sample stamped 3 s ahead of the headset clock
        # (the feeder stamps host CLOCK_MONOTONIC), then more absurd ones before presses 4 and 6
        now = time.monotonic_ns
        plan = [(1, [("clock", lambda: tip(now() + 3_000_000_000))]),
                (3, [("clock", lambda: tip(1e15)), ("schema", lambda: tip(-1e18)),
                     ("range", lambda: tip(now(), (0.0, 99.0, 0.0)))]),
                (5, [("not_json", lambda: ('{"t_ns": %s, "tracked": true, "position": [0, 0, 0]}' % HUGE).encode()),
                     ("late", lambda: tip(now() - 2_500_000_000))])]
        for press, payloads in plan:
            due = timeline.host_ns(sc.press_times_s[press] - 0.3)
            while time.monotonic_ns() < due:
                time.sleep(0.002)
            for reason, make in payloads:
                feeder.put_raw("xr/fingertip", make())
                sent[reason] += 1

    try:
        touch.start()
        view.origin_ns = touch.started_ns
        feeder = XrFeeder(sc, prefix, ep, timeline=timeline).start()
        wait_ready(client, daemon)
        ok, reply = client.get("cmd/start", payload=('{"reason": %s}' % HUGE).encode())
        assert ok and reply["ok"] is False and "not JSON" in reply["error"] and "digits" in reply["error"], reply
        timeline.release()
        bad = threading.Thread(target=hostile, daemon=True)
        bad.start()
        done = client.wait(lambda: any(s["state"] == "finished" for _, s in client.msgs["status"]), sc.duration_s + 10)
        bad.join(5)
        time.sleep(0.3)
        ok, status = client.get("status")
        assert ok and done, {k: status[k] for k in ("state", "presses", "rejections", "malformed", "last_error")}
    finally:
        if feeder is not None:
            feeder.stop()
        touch.stop()
        client.close()
        assert daemon.terminate() == 0, daemon.log_text()[-3000:]
    assert status["rejections"] == [] and status["presses"]["accepted"] == 7, status["rejections"]
    m = status["malformed"]
    assert sent == {"clock": 2, "late": 1, "range": 1, "schema": 1, "not_json": 1}
    # the cmd/start payload with the huge integer counts once more as not_json (on its cmd key)
    # good samples delivered over 1 s late on a loaded machine count as "late" too: those are extra
    extra_late = m["by_reason"]["late"] - sent["late"]
    assert extra_late >= 0 and {k: m["by_reason"][k] for k in sent} == {**sent, "not_json": 2, "late": 1 + extra_late}, m
    assert m["total"] == 7 + extra_late and status["internal_errors"] == 0, (m, status["last_error"])
    streams = status["streams"]
    assert streams["fingertip"]["clock_outliers"] + streams["hmd"]["clock_outliers"] == 3 + extra_late
    assert status["streams"]["fingertip"]["clock_resets"] == 0
    assert "Traceback" not in daemon.log_text()
    est = pose_from_message(status["estimate"], convention="openxr")
    assert status["estimate"]["final"] and np.linalg.norm(pose_error(est, sc.truth)[0]) < 0.02
