"""The calibration's life as ``hapticalign sim scene`` plays it, against ``hapticalign daemon``, both
as their own processes over real zenoh on loopback: a calibration in the app's anchor world, check
presses that refine it, then the Touch knocked 3 cm (``--bump-at-press``): the drift alarm, with the
move it fitted. This is the scenario docs/daemon.md gives for trying the drift watch by hand."""
import json
import subprocess
import sys
import time

import pytest
import zenoh

from hapticalign.zenoh_config import build_config, loopback_endpoint

pytestmark = pytest.mark.timeout(180)
STATION = "lscene"


def _cli(*args):
    return [sys.executable, "-m", "hapticalign", *args]


def _status(session):
    replies = list(session.get(f"hapticalign/{STATION}/status", timeout=2.0))
    if not replies or replies[0].ok is None:
        return {}
    return json.loads(replies[0].ok.payload.to_bytes())


def test_sim_scene_with_a_knock_raises_the_drift_alarm_after_refining(tmp_path):
    ep, link = loopback_endpoint(), tmp_path / "touch"
    (tmp_path / "d.toml").write_text("[session]\nfinish_count = 8\n")
    scene = subprocess.Popen(
        _cli("sim", "scene", "--seed", "5", "--presses", "32", "--noise", "low", "--move-s", "0.6,0.9",
             "--anchor-id", "desk-anchor", "--bump-at-press", "20", "--bump-mm", "0,30,0", "--link", str(link),
             "--station", STATION, "--listen", ep, "--wait-for-daemon", "30", "--settle", "4.0", "--linger", "5"),
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    daemon = None
    try:
        ready = json.loads(scene.stdout.readline())
        assert ready["event"] == "ready" and ready["world_id"] == "desk-anchor"
        assert ready["bump"]["shift_m"] == [0.0, 0.03, 0.0]
        # the scene holds still until the daemon is up, then 4 s more: the daemon reads the Touch by then
        daemon = subprocess.Popen(_cli("daemon", "--config", str(tmp_path / "d.toml"), "--device", str(link),
                                       "--station", STATION, "--connect", ep, "--record-dir", str(tmp_path / "rec"), "--insecure"),
                                  stdout=open(tmp_path / "daemon.log", "w"), stderr=subprocess.STDOUT)
        seen_refined = quiet_checks = 0
        with zenoh.open(build_config(connect=[ep], listen=[])) as session:
            end = time.monotonic() + 120
            st = {}
            scene_done = None
            while time.monotonic() < end and (scene_done is None or time.monotonic() < scene_done + 10):
                if scene_done is None and scene.poll() is not None:
                    scene_done = time.monotonic()     # its last presses may still be judged
                st = _status(session) or st
                seen_refined = max(seen_refined, (st.get("calibration") or {}).get("refined_by_checks") or 0)
                if st.get("drift") and not st["drift"]["alarm"]:
                    quiet_checks = max(quiet_checks, st["drift"]["checks"])
                if (st.get("drift") or {}).get("alarm"):
                    break
                time.sleep(0.3)
        d = st.get("drift") or {}
        log = (tmp_path / "daemon.log").read_text()[-3000:]
        assert d.get("alarm"), (st.get("presses"), d, log)
        # presses 8…19 are check presses in place (fewer where the machine was too busy to capture one),
        # then the knock before press 20: the alarm, fitting the 3 cm, after the in-place checks passed
        assert st["calibration"]["world"] == "valid" and st["calibration"]["world_id"] == "desk-anchor"
        assert quiet_checks >= 3, (quiet_checks, d)
        assert 20.0 < d["move"]["translation_mm"] < 40.0, d
        assert seen_refined >= 2, (seen_refined, quiet_checks, d, log)
    finally:
        for proc in (daemon, scene):
            if proc is not None and proc.poll() is None:
                proc.terminate()
                proc.wait(10)
