"""`hapticalign daemon` as systemd runs it: a real process, a notify socket standing in for systemd's,
the simulated Touch on a pty appearing late, zenoh on loopback."""
import shutil
import signal
import time
import uuid

import pytest

from hapticalign.recording.writer import SessionRecorder
from hapticalign.recording.reader import read_recording
from hapticalign.recording.salvage import whole_prefix
from hapticalign.zenoh_config import loopback_endpoint
from hapticalign.sim_devices.physical import NoiseProfile
from hapticalign.sim_devices.physical.scenario import Scenario
from hapticalign.sim_devices.touch import SimTouch
from support.service import NotifyReceiver, preexec
from support.station_client import StationClient
from support.daemon_process import DaemonProcess

pytestmark = pytest.mark.timeout(120)
# The looping simulated Touch presses its button now and then: sessions start only when told here.
NO_AUTO_START = "[session]\nauto_start = false\n"


def _station():
    return "s" + uuid.uuid4().hex[:8]


def _cut_file(path):
    rec = SessionRecorder(path, {"station": "old", "session_id": "old"}, flush_interval_s=60.0)
    for k in range(200):
        rec.write("/status", {"k": k}, 1000 + k, schema={"title": "t.K", "type": "object"})
        if k % 50 == 49:
            rec.flush()
    rec.close()
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * 0.6)])


def test_ready_waits_for_the_device_then_watchdog_stopping_and_a_clean_stop_under_2_s(tmp_path):
    n = NotifyReceiver(str(tmp_path / "notify"))
    link, ep, station = tmp_path / "touch", loopback_endpoint(), _station()
    records = tmp_path / "records"
    records.mkdir()
    _cut_file(records / "old-session.mcap")          # left by a killed daemon
    d = DaemonProcess(tmp_path, device=str(link), endpoint=ep, station=station, record_dir=records, toml=NO_AUTO_START,
               env={"NOTIFY_SOCKET": n.path, "WATCHDOG_USEC": "2000000"})
    client = StationClient(ep, d.prefix)
    touch = None
    try:
        # no device yet: alive (pings, start timeout extended), says why, not READY
        assert n.wait(lambda r: any(l.startswith("STATUS=starting:") and "waiting for it" in l for l in r.lines()), 30), \
            n.lines() + [d.log_text()[-2000:]]
        assert n.wait(lambda r: len(r.times("WATCHDOG=1")) >= 2, 5), n.lines()
        assert any(l.startswith("EXTEND_TIMEOUT_USEC=") for l in n.lines())
        assert "READY=1" not in n.lines()
        st = client.wait_status(lambda s: True, 10, d.proc)
        assert not st["device"]["connected"] and st["state"] == "idle"
        # the leftover file was finished at start-up
        assert read_recording(records / "old-session.mcap", allow_truncated=False).complete
        # the Touch appears: READY
        touch = SimTouch(Scenario(2, n_presses=6), rate_hz=250.0, link=str(link), loop=True).start()
        assert n.wait(lambda r: "READY=1" in r.lines(), 15), n.lines()[-10:] + [d.log_text()[-2000:]]
        t_ready = n.times("READY=1")[0]
        ready_line = next(lines for _, lines in n.msgs if "READY=1" in lines)
        assert any(l.startswith("STATUS=") and "device connected" in l for l in ready_line)
        # pings every quarter of WatchdogSec, from the main loop
        time.sleep(2.0)
        pings = [t for t in n.times("WATCHDOG=1") if t > t_ready]
        assert len(pings) >= 3, pings
        assert max(b - a for a, b in zip(pings, pings[1:])) < 1.0
        # a session with its file open, then SIGTERM: out within 2 s, file finished
        reply = client.command("start")
        assert reply and reply["ok"], reply
        st = client.wait_status(lambda s: s["state"] == "collecting" and s["recording"]["path"], 10, d.proc)
        time.sleep(1.5)
        code, took = d.terminate_timed()
        assert code == 0 and took <= 2.0, (code, took, d.log_text()[-2000:])
        assert n.wait(lambda r: "STOPPING=1" in r.lines(), 2)
        rec = read_recording(st["recording"]["path"], allow_truncated=False)
        assert rec.complete and rec.count("/stylus/state") > 100 and rec.count("/status") > 0
    finally:
        if touch:
            touch.stop()
        client.close()
        if d.proc.poll() is None:
            d.terminate()
        n.close()


def test_sighup_applies_safe_settings_and_keeps_running_on_a_bad_file(tmp_path):
    n = NotifyReceiver(str(tmp_path / "notify"))
    link, ep, station = tmp_path / "touch", loopback_endpoint(), _station()
    touch = SimTouch(Scenario(2, n_presses=6), rate_hz=250.0, link=str(link), loop=True).start()
    d = DaemonProcess(tmp_path, device=str(link), endpoint=ep, station=station, toml="[capture]\nwindow_ms = 100.0\n",
               env={"NOTIFY_SOCKET": n.path})
    try:
        assert n.wait(lambda r: "READY=1" in r.lines(), 30), d.log_text()[-2000:]
        d.config.write_text("[capture]\nwindow_ms = 80.0\n[session]\nmethod = \"network\"\n")
        d.signal(signal.SIGHUP)
        assert n.wait(lambda r: any("STATUS=reloaded:" in l for l in r.lines()), 10), n.lines()[-5:]
        line = next(l for l in n.lines() if "STATUS=reloaded:" in l)
        assert "capture.window_ms=80.0" in line and "needs a restart (not applied): session.method" in line
        # READY=1 closes the reload (sd_notify(3)); it may arrive just after the STATUS datagram
        assert n.wait(lambda r: r.lines().count("READY=1") >= 2, 5), n.lines()[-5:]
        assert "RELOADING=1" in n.lines()
        d.config.write_text("[capture]\nwindow_ms = -1.0\n")
        d.signal(signal.SIGHUP)
        assert n.wait(lambda r: any("reload refused" in l and "capture.window_ms" in l for l in r.lines()), 10)
        time.sleep(0.5)
        assert d.proc.poll() is None
        log = d.log_text()
        assert "configuration reloaded: applied capture.window_ms=80.0" in log
        assert "configuration reload refused" in log
    finally:
        code = d.terminate()
        touch.stop()
        n.close()
    assert code == 0


def test_records_dir_broken_while_running_is_reported_and_the_daemon_goes_on(tmp_path):
    """At start an unwritable records dir is refused (tests/daemon/service/test_hostile_faults.py); one that breaks
    while the daemon runs (here: replaced by a regular file) turns into a loud status instead."""
    link, ep, station = tmp_path / "touch", loopback_endpoint(), _station()
    blocker = tmp_path / "not-a-dir"
    blocker.mkdir()
    touch = SimTouch(Scenario(2, n_presses=6), rate_hz=250.0, link=str(link), loop=True).start()
    d = DaemonProcess(tmp_path, device=str(link), endpoint=ep, station=station, record_dir=blocker / "records",
               preexec_fn=preexec(), toml=NO_AUTO_START)
    c = StationClient(ep, d.prefix)
    try:
        c.wait_status(lambda s: s["device"]["connected"], 30, d.proc)
        (blocker / "records").rmdir()
        blocker.rmdir()
        blocker.write_text("a file where the records directory's parent should be")
        assert c.command("start")["ok"]
        st = c.wait_status(lambda s: s["recording"]["ok"] is False, 10, d.proc)
        assert st["state"] == "collecting" and "not a directory" in st["recording"]["error"].lower(), st["recording"]
        assert c.command("cancel")["ok"] and c.command("start")["ok"]
    finally:
        c.close()
        code, took = d.terminate_timed()
        touch.stop()
    assert code == 0 and took <= 2.0
    assert "recording" in d.log_text().lower() and "not a directory" in d.log_text().lower()


# The disk's room in the full-disk test: the session's first chunks fit, its later ones do not. A
# chunk holds what came in a flush interval (0.2 s) and more when the writer is late on a busy
# box: at 40 KB the first chunk alone overflowed under load 6 (fresh-clone CI, 15:14 UTC).
FULL_DISK_BYTES = 150_000


def test_full_disk_mid_session_calibration_goes_on_and_no_half_written_file(tmp_path):
    """The disk fills up mid-session (RLIMIT_FSIZE makes every write past the limit fail with EFBIG,
    as ENOSPC would): status and log say so, the base pose is still published, and no file is left
    with a half-written record. The daemon runs with write+execute memory denied (PR_SET_MDWE, as
    the unit's MemoryDenyWriteExecute=yes), a whole calibration through."""
    import zenoh

    from hapticalign.zenoh_config import build_config
    from hapticalign.sim_devices.scene import Scene

    sc = Scenario(9, n_presses=6, noise=NoiseProfile.low(), move_s=(0.5, 0.7), hold_s=0.4, lead_in_s=0.5)
    link, ep, station = tmp_path / "touch", loopback_endpoint(), _station()
    records = tmp_path / "records"
    d = DaemonProcess(tmp_path, device=str(link), endpoint=ep, station=station, record_dir=records,
               preexec_fn=preexec(file_size_limit=FULL_DISK_BYTES),
               toml="[session]\nfinish_count = 6\n[recording]\nflush_interval_s = 0.2\npre_roll_s = 0.5\n")
    xr = zenoh.open(build_config(connect=[ep]))
    client = StationClient(ep, d.prefix)
    scene = Scene(sc, xr, prefix=d.prefix, link=str(link), publish_truth=False, touch_rate_hz=250.0).start()
    try:
        client.wait_status(lambda s: s["device"]["connected"] and s["streams"]["fingertip"]["received"] > 5, 30, d.proc)
        scene.release()
        st = client.wait_status(lambda s: s["state"] == "finished", sc.duration_s + 15, d.proc)
        assert st["presses"]["accepted"] == 6, st["rejections"]
        end = time.monotonic() + 3.0   # the subscriber may see the base pose a moment after the status reply
        while not any(m["final"] for m in client.base_poses) and time.monotonic() < end:
            time.sleep(0.05)
        assert any(m["final"] for m in client.base_poses), client.base_poses
        assert st["recording"]["ok"] is False and "too large" in st["recording"]["error"].lower(), st["recording"]
    finally:
        scene.stop()
        client.close()
        xr.close()
        code, took = d.terminate_timed()
    assert code == 0 and took <= 2.0
    assert "too large" in d.log_text().lower()
    files = list(records.glob("*.mcap"))
    assert files, "the session file should exist (cut short by the full disk)"
    for f in files:
        data = f.read_bytes()
        assert whole_prefix(data)[0] == len(data), f"{f.name}: a half-written record was left"
        assert read_recording(f).message_count > 0
    assert not list(records.glob("*.repair"))
