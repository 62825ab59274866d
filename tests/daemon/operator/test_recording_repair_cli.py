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

from support.recorder_writer import start_writer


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
    proc = start_writer(cut, True, 0.2, 1000)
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


def _foreign_truncated_mcap(path):
    """An MCAP another tool wrote (mcap's own writer, its own library name, no session metadata),
    cut short the way a killed writer leaves it: no summary, no footer."""
    import io
    from mcap.writer import Writer

    buf = io.BytesIO()
    w = Writer(buf)
    w.start(profile="", library="some-other-tool 1.0")
    sid = w.register_schema("s", "jsonschema", b"{}")
    cid = w.register_channel("/x", "json", sid)
    for i in range(200):
        w.add_message(cid, i, b'{"i": %d}' % i, i)
    w.finish()
    data = buf.getvalue()
    path.write_bytes(data[: len(data) // 2])


@pytest.mark.parametrize("kind", ["text.mcap", "text.txt", "foreign.mcap", "empty.mcap"])
@pytest.mark.parametrize("with_out", [False, True])
def test_a_file_it_did_not_write_is_left_as_it_was(tmp_path, kind, with_out):
    """Issue 28: repair once printed 'nothing to recover, removed' and deleted a copy of README.md."""
    src = tmp_path / kind
    if kind.startswith("text"):
        src.write_bytes(b"# hapticalign\n\nMarkerless alignment of a haptic device.\n" * 300)
        found = "not an MCAP file"
    elif kind.startswith("foreign"):
        _foreign_truncated_mcap(src)
        found = "written by some-other-tool 1.0"
    else:
        src.write_bytes(b"")
        found = "empty file"
    before = src.read_bytes()
    out = tmp_path / "copy.mcap"
    r = cli(src, *(["--out", out] if with_out else []))
    assert r.returncode == 2, r.stdout + r.stderr
    assert src.exists() and src.read_bytes() == before          # byte for byte
    said = r.stdout + r.stderr
    assert found in said and "left as it was" in said.lower() and "removed" not in said.lower(), said
    if with_out:
        assert not out.exists() and f"no copy written to {out}" in said
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([kind])   # nothing else left behind
    rj = cli(src, "--json", *(["--out", out] if with_out else []))
    assert rj.returncode == 2 and json.loads(rj.stdout)["action"] == "unrecoverable" and src.read_bytes() == before


def test_a_directory_is_refused_and_left_alone(tmp_path):
    d = tmp_path / "records.mcap"
    d.mkdir()
    (d / "inside.mcap").write_bytes(b"keep me")
    r = cli(d)
    assert r.returncode == 2 and "is a directory" in r.stderr and "removed" not in r.stderr.lower(), r.stderr
    assert (d / "inside.mcap").read_bytes() == b"keep me"
