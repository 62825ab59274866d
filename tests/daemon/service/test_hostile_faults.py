"""Slow faults against the daemon process (issue 15, defects 5 and 6), with systemd's notify socket
stood in by a real AF_UNIX datagram socket:

- the simulated Touch's writer freezes for 3 s with its pty open: within 1 s status shows
  ``connected: false``, ``state: "stalled"``, and so does the STATUS= line; after the stall the
  device streams again and shows connected;
- a record directory that is a regular file, or that cannot be written: the daemon refuses to
  start, exit status 2, with a message naming the path and the problem.
"""
import os
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from support.service import NotifyReceiver
from support.station_client import StationClient
from support.daemon_process import DaemonProcess
from support.touch_placeholder import PlaceholderScenario
from hapticalign.zenoh_config import loopback_endpoint
from hapticalign.sim_devices.touch import SimTouch

pytestmark = pytest.mark.timeout(90)


def test_a_frozen_writer_on_an_open_port_shows_stalled_within_a_second(tmp_path):
    ep, station = loopback_endpoint(), "s" + uuid.uuid4().hex[:8]
    notify = NotifyReceiver(str(tmp_path / "notify.sock"))
    touch = SimTouch(PlaceholderScenario(), 250.0, link=str(tmp_path / "touch"))
    touch.start()
    daemon = DaemonProcess(tmp_path, device=touch.link, endpoint=ep, station=station,
                    env={"NOTIFY_SOCKET": notify.path})
    client = StationClient(ep, daemon.prefix)
    try:
        st = client.wait_status(lambda s: s["device"]["connected"], 20, daemon.proc)
        assert st["device"]["state"] == "streaming"
        time.sleep(0.5)
        # frozen for 3 s from now, the pty kept open (a hung bridge): the simulator's own stall fault
        stall_at = time.monotonic()
        touch.faults.stall.append(((time.monotonic_ns() - touch.started_ns) / 1e9, 3.0))
        seen = client.wait_status(lambda s: s["device"].get("state") == "stalled", 6, daemon.proc)
        t_seen = time.monotonic()
        assert not seen["device"]["connected"] and "no frame" in seen["device"]["reason"], seen["device"]
        assert t_seen - stall_at < 1.0, t_seen - stall_at
        # the rate no longer shows the last second before the freeze once a second has passed
        client.wait_status(lambda s: s["device"]["stats"]["rate_hz"] == 0 and s["device"]["state"] == "stalled", 2, daemon.proc)
        assert notify.wait(lambda n: any(line.startswith("STATUS=") and "STALLED" in line for line in n.lines()), 2)
        stalled_lines = [t for t, lines in list(notify.msgs) if any("STALLED" in x for x in lines)]
        assert stalled_lines[0] - stall_at < 1.0
        back = client.wait_status(lambda s: s["device"]["connected"], 6, daemon.proc)
        assert back["device"]["state"] == "streaming" and time.monotonic() >= stall_at + 3.0
        assert notify.wait(lambda n: n.lines()[-1:] and "device connected" in [x for x in n.lines() if x.startswith("STATUS=")][-1], 3)
    finally:
        client.close()
        code = daemon.terminate()
        touch.stop()
        notify.close()
    assert code == 0


def run_daemon(tmp_path, record_dir):
    env = {k: v for k, v in os.environ.items() if not k.startswith("HAPTICALIGN_")}
    return subprocess.run([sys.executable, "-m", "hapticalign", "daemon", "--device", str(tmp_path / "nothing"),
                           "--listen", loopback_endpoint(), "--station", "rd", "--record-dir", str(record_dir)],
                          capture_output=True, text=True, timeout=60, env=env)


def test_a_record_dir_that_is_a_regular_file_is_refused_at_start(tmp_path):
    f = tmp_path / "records"
    f.write_text("not a directory")
    r = run_daemon(tmp_path, f)
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert str(f) in r.stderr and "not a directory" in r.stderr and "Traceback" not in r.stderr
    assert f.read_text() == "not a directory"


def test_a_record_dir_under_a_regular_file_is_refused_at_start(tmp_path):
    (tmp_path / "file").write_text("x")
    r = run_daemon(tmp_path, tmp_path / "file" / "records")
    assert r.returncode == 2 and "not a directory" in r.stderr and str(tmp_path / "file") in r.stderr, r.stderr[-2000:]


def test_a_read_only_record_dir_is_refused_at_start(tmp_path):
    if os.geteuid() != 0:
        d = tmp_path / "records"
        d.mkdir()
        d.chmod(0o555)
    else:
        # root writes through mode bits; sysfs refuses new files even to root: a real read-only directory
        d = Path("/sys/kernel")
        if not d.is_dir() or os.access(d, os.W_OK) and _can_create(d):
            pytest.skip("running as root with no directory that refuses root's writes")
    before = sorted(os.listdir(d))
    r = run_daemon(tmp_path, d)
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert str(d) in r.stderr and "not writable" in r.stderr and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert sorted(os.listdir(d)) == before


def _can_create(d: Path) -> bool:
    try:
        (d / ".probe").touch()
    except OSError:
        return False
    (d / ".probe").unlink()
    return True
