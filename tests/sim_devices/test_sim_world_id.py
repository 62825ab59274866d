"""The simulated headset says its world on real zenoh (loopback): every HMD sample carries one
``world_id`` per launch of the app, a new one after ``restart_app()`` (with its clock a new epoch),
the anchor's id at every launch when the app keeps one, none when told so; fingertip samples never
carry one (the schema's own rule). ``sim scene`` describes the world it sends."""
import json
import re
import time

import zenoh

from hapticalign.daemon.wire import payloads
from hapticalign.zenoh_config import build_config, loopback_endpoint
from hapticalign.sim_devices.physical.noise import NoiseProfile
from hapticalign.sim_devices.physical.scenario import Scenario
from hapticalign.sim_devices.xr import SimHeadset
from support.headset import PREFIX, Collector, wait_connected

JUMP_NS = 600 * 1_000_000_000   # the app's clock starts again 10 minutes later


def _publish(restart: bool, **kw):
    """HMD samples of one headset for 0.6 s, restarted (with a 10 min clock jump) half way when asked;
    returns (samples before, samples after, what the headset said its world was before and after)."""
    ep = loopback_endpoint()
    with zenoh.open(build_config(listen=[ep])) as pub, zenoh.open(build_config(connect=[ep])) as sub:
        col = Collector(sub, f"{PREFIX}/**")
        wait_connected(col, pub)
        headset = SimHeadset(Scenario(3, noise=NoiseProfile.low()), pub, prefix=PREFIX, **kw).start()
        try:
            time.sleep(0.3)
            w0 = headset.world_id
            n0 = len(col.on("/xr/hmd"))
            if restart:
                headset.restart_app(JUMP_NS)
            time.sleep(0.3)
            w1 = headset.world_id
        finally:
            headset.stop()
        time.sleep(0.1)
        hmd = col.on("/xr/hmd")
        tips = col.on("/xr/fingertip")
    assert tips and all("world_id" not in m for _, m, _ in tips)
    for _, m, _ in hmd:
        payloads.decode(json.dumps(m).encode(), "hmd", max_bytes=4096)
    # a sample put just before the restart may arrive after the count: split by what it says
    return hmd[:max(0, n0 - 2)], hmd[n0 + 2:], w0, w1


def test_one_world_id_per_launch_and_a_new_one_when_the_app_restarts():
    before, after, w0, w1 = _publish(True)
    assert re.fullmatch(r"sim-xr-[0-9a-f]{12}", w0) and re.fullmatch(r"sim-xr-[0-9a-f]{12}", w1) and w0 != w1
    assert before and after
    assert {m["world_id"] for _, m, _ in before} == {w0}
    assert {m["world_id"] for _, m, _ in after} == {w1}
    # the new launch's clock: its stamps jumped by the 10 minutes (give or take the 0.3 s between)
    jump = after[0][1]["t_ns"] - before[-1][1]["t_ns"]
    assert JUMP_NS < jump < JUMP_NS + 2_000_000_000, jump


def test_an_app_with_a_persisted_anchor_says_the_anchor_at_every_launch():
    before, after, w0, w1 = _publish(True, anchor_id="3f2a9c1e-lab-anchor")
    assert w0 == w1 == "3f2a9c1e-lab-anchor"
    assert {m["world_id"] for _, m, _ in before + after} == {"3f2a9c1e-lab-anchor"}


def test_an_app_that_says_no_world_sends_none():
    before, after, w0, _ = _publish(False, send_world_id=False)
    assert w0 is None and before and all("world_id" not in m for _, m, _ in before + after)


def test_sim_scene_describes_the_world_it_sends(tmp_path):
    from hapticalign.sim_devices.scene import Scene

    with zenoh.open(build_config(listen=[loopback_endpoint()])) as s:
        scene = Scene(Scenario(3, noise=NoiseProfile.low()), s, prefix=PREFIX, link=str(tmp_path / "touch"),
                      anchor_id="desk-anchor", publish_truth=False)
        assert scene.describe()["world_id"] == "desk-anchor"
        plain = Scene(Scenario(3, noise=NoiseProfile.low()), s, prefix=PREFIX, link=str(tmp_path / "touch2"),
                      publish_truth=False)
        assert plain.describe()["world_id"].startswith("sim-xr-")
