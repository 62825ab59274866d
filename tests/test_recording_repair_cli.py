"""``hapticalign recording repair`` on a file cut by SIGKILL of a real writer process (issue 15,
defect 7). The cut file reads as empty with mcap's default reader (log-time order needs a summary)
and in full with ``log_time_order=False``; the repaired copy reads in full with the default reader,
every message the cut file held, and the original is left byte for byte as it was."""
import hashlib
import json
import signal
import subprocess
import sys
import time

import pytest
from mcap.reader import NonSeekingReader, make_reader

from test_recorder_crash import _start

pytestmark = pytest.mark.timeout(60)


def count(path, reader=make_reader, **kw):
    n, err = 0, None
    with open(path, "rb") as f:
        try:
            for _ in reader(f).iter_messages(**kw):
                n += 1
        except Exception as exc:
            err = exc
    return n, err


def cli(*args):
    return subprocess.run([sys.executable, "-m", "hapticalign", "recording", "repair", *map(str, args)],
                          capture_output=True, text=True, timeout=60)


def test_a_sigkilled_file_is_repaired_to_a_copy_and_reports_what_was_recovered(tmp_path):
    cut = tmp_path / "killed.mcap"
    proc = _start(cut, True, 0.2, 1000)
    time.sleep(1.5)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    default_n, default_err = count(cut)
    assert default_n == 0 and default_err is not None          # the defect the docs now warn of
    assert count(cut, log_time_order=False)[0] == 0            # the seeking reader looks for a footer first
    assert count(cut, NonSeekingReader)[0] == 0                # in log-time order it buffers to the end
    raw_n, raw_err = count(cut, NonSeekingReader, log_time_order=False)   # as docs/recording.md says
    assert raw_n > 500 and type(raw_err).__name__ == "EndOfFile"           # read as is, up to the cut
    digest = hashlib.sha256(cut.read_bytes()).hexdigest()
    copy = tmp_path / "repaired.mcap"
    r = cli(cut, "--out", copy, "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["action"] == "rebuilt" and rep["whole"] and rep["written"] == str(copy)
    assert hashlib.sha256(cut.read_bytes()).hexdigest() == digest     # the original untouched
    n, err = count(copy)
    assert err is None and n == raw_n == rep["messages"]
    assert set(rep["topics"]) == {"/stylus", "/status"} and rep["topics"]["/stylus"] > 9 * rep["topics"]["/status"] > 0   # 1 in 10, cut anywhere
    # in place, and a second run finds it complete
    r = cli(cut)
    assert r.returncode == 0 and f"{raw_n} messages recovered" in r.stdout, r.stdout + r.stderr
    assert count(cut) == (raw_n, None)
    r = cli(cut, "--json")
    assert r.returncode == 0 and json.loads(r.stdout)["action"] == "complete"
    # a copy never overwrites
    r = cli(cut, "--out", copy)
    assert r.returncode == 2 and "already exists" in r.stderr
