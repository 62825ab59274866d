"""The short soak: one calibration per fault (10,000 malformed payloads mid-session, stylus unplug
mid-session, zenoh router SIGKILLed and restarted before a calibration, daemon SIGKILLed mid-session
and restarted, judged by the calibration after it; the XR app restarted with a new clock epoch and
a new world_id);
every fault survived, every MCAP file whole at
the end, SIGTERM < 2 s.
The long run is `hapticalign bench soak --minutes 30`."""
import pytest

from hapticalign.bench.soak import Soak
from hapticalign.bench.soak_procs import FLOOD_N

pytestmark = pytest.mark.timeout(240)


def test_short_soak_survives_every_fault(tmp_path):
    lines = []
    soak = Soak(tmp_path, seed=3, touch_hz=250.0, log=lines.append)
    results = []
    try:
        for fault in ("flood", "unplug", "sigkill", "zenoh", "xr_restart"):
            results.append(soak.calibration(fault))
    finally:
        res = soak.finish()
    log = soak.daemon.log_text()[-3000:]
    assert res["failures"] == [], (res["failures"], log)
    by_fault = {r["fault"]: r for r in results}
    # unplugged mid-session: status said so, the same session went on and finished
    u = by_fault["unplug"]
    assert u["saw_gone"] and u["same_session"] and u["reconnected"] and u["completed"], u
    # the headset's world did not change: the calibration made before stayed valid, its drift watch on
    assert u["pose_valid_after_replug"] is True and u["drift_kept"] is True, u
    # the router came back and the same daemon process calibrated again
    assert by_fault["zenoh"]["completed"] and res["router_restarts"] == 1 and res["daemon_starts"] == 2
    # the headset's clock jumped by minutes: the daemon started its offset afresh, nothing went stale
    x = by_fault["xr_restart"]
    assert x["completed"] and x["clock_resets"] > 0 and x["stale_rejections"] == 0, x
    # ... and said a new world: the pose made in the old one turned stale (status and a base_pose
    # with stale: true), and the calibration after it is bound to the new one
    assert x["stale_seen"] is True and x["world_before"] != x["world_after"] and x["new_world_bound"], x
    assert res["stale_after_xr_restart"] == 1
    # every malformed payload was refused and counted, and the calibration still finished
    # (beyond them: good samples of the same keys dropped over the per-key budget while the flood
    # lasted, each of which shows as a sequence gap of its stream)
    fl = by_fault["flood"]
    assert fl["completed"] and FLOOD_N <= fl["rejected"] <= FLOOD_N + fl["xr_seq_gaps"], fl
    assert res["messages_rejected"] >= FLOOD_N
    # killed mid-session, restarted, and the next calibration finished
    assert by_fault["zenoh"]["completed"] and res["faults_survived"]["sigkill"] == 1
    assert res["sessions_completed"] == 4 and res["sessions_killed"] == 1
    # the calibration made before the kill came back from the state directory (restored: true)
    assert res["restored_after_sigkill"] == 1 and res["restored_valid_after_sigkill"] == 1
    assert res["faults_survived"] == res["faults_injected"] == {"unplug": 1, "zenoh": 1, "flood": 1, "sigkill": 1,
                                                                "xr_restart": 1, "stamps": 0, "huge_ints": 0,
                                                                "big_flood": 0, "frozen": 0, "record_dir": 0}
    # every file reads back whole, the killed session's one repaired at restart
    assert res["mcap_files"] >= 4 and res["mcap_whole"] == res["mcap_files"], res["mcap_not_whole"]
    assert res["mcap_repaired"] >= 1
    assert res["sigterm_exit_status"] == 0 and res["sigterm_stop_s"] <= 2.0
    assert all(r["start_kb"] and r["end_kb"] for r in res["rss_kb"])
    # RSS after the flood is sampled, split: the oversize payloads came from a local SHM-enabled
    # sender, and the daemon maps none of its pool (before: 16-35 MB of shmem in its RSS)
    floods = [f for r in res["rss_kb"] for f in r["floods"]]
    assert len(floods) == 1 and floods[0]["anon"] > 0, res["rss_kb"]
    assert all(f["shmem"] < 1024 for f in floods), floods
    assert res["rss_summary"]["most_floods"]["after_each_flood"] == floods


def test_daemon_zenoh_config_has_no_shared_memory():
    """The daemon's built-in zenoh config turns SHM off; other processes keep zenoh's default."""
    from hapticalign.zenoh_config import build_config

    assert build_config(shared_memory=False).get_json("transport/shared_memory/enabled") == "false"
    assert build_config().get_json("transport/shared_memory/enabled") == "true"
