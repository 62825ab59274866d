"""Issue 28: recordings on a long-running station. With `[recording] keep_days` / `keep_max_bytes`
the daemon removes its own oldest recordings, never the live calibration's session or its check
recordings, never a file it did not write; status warns before the records filesystem is full.
The stored calibration is written by hand from its documented format; a real daemon process."""
import json
import os
import tempfile
import time
from pathlib import Path

import pytest

from hapticalign.zenoh_config import loopback_endpoint
from support.service import NotifyReceiver, status_text, stored_calibration
from support.daemon_process import DaemonProcess

pytestmark = pytest.mark.timeout(120)
STATION = "r28"
DAY = 86400.0


def _file(path, size, age_s):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"recorded bytes " * (size // 15) + b"x" * (size % 15))
    t = time.time() - age_s
    os.utime(path, (t, t))


def test_retention_keeps_the_live_calibration_and_foreign_files(tmp_path):
    rec, state = tmp_path / "records", tmp_path / "state"
    state.mkdir()
    (state / "calibration.json").write_text(json.dumps({**stored_calibration(STATION)}))
    live = json.loads((state / "calibration.json").read_text())["session_id"]
    files = {
        f"{STATION}-old1.mcap": (1000, 10 * DAY), f"{STATION}-old2.mcap": (1000, 9 * DAY),
        f"{STATION}-{live}.mcap": (1000, 20 * DAY), f"checks/{STATION}-{live}-check-a.mcap": (1000, 20 * DAY),
        f"checks/{STATION}-old1-check-b.mcap": (1000, 10 * DAY),
        f"{STATION}-new.mcap": (5000, 3600), f"{STATION}-new2.mcap": (5000, 7200), "notes.mcap": (1000, 30 * DAY),
    }
    for name, (size, age) in files.items():
        _file(rec / name, size, age)
    ep = loopback_endpoint()
    sock = Path(tempfile.mkdtemp(prefix="ha28-")) / "notify"   # AF_UNIX paths are short; tmp_path may not be
    notify = NotifyReceiver(str(sock))
    d = DaemonProcess(tmp_path, device=str(tmp_path / "no-touch"), endpoint=ep, station=STATION, record_dir=rec,
               toml="[recording]\nkeep_days = 7\nkeep_max_bytes = 8000\nwarn_free_mb = 1000000000\n",
               env={"HAPTICALIGN_SESSION_STATE_DIR": str(state), "NOTIFY_SOCKET": str(sock)})
    try:
        text = status_text(ep, STATION, d.proc)
        kept = {f"{STATION}-{live}.mcap", f"checks/{STATION}-{live}-check-a.mcap", f"{STATION}-new.mcap", "notes.mcap"}
        end = time.monotonic() + 20
        while time.monotonic() < end:
            left = {str(p.relative_to(rec)) for p in rec.rglob("*.mcap")}
            if left == kept:
                break
            time.sleep(0.2)
        assert left == kept, (left, d.log_text()[-2000:])
        assert "retention: removed" in d.log_text()
        # the filesystem has less than the (absurd) 10^9 MB asked for: status warns, calibration state untouched
        assert "RECORDING SPACE LOW: only" in text and "MB free for recordings in" in text, text
        assert "calibrated" in text.splitlines()[0]
        assert notify.wait(lambda n: any(ln.startswith("STATUS=") and "RECORDING SPACE LOW:" in ln for ln in n.lines()), 10)
    finally:
        d.terminate()
        notify.close()
