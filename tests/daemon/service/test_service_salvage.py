"""Cut-short session files (killed daemon, full disk) are trimmed to whole records and finished."""
import resource
from pathlib import Path

import pytest

from hapticalign.recording.writer import SessionRecorder
from hapticalign.recording.reader import read_recording
from hapticalign.recording.salvage import REPAIR_METADATA, repair, repair_dir, whole_prefix


def _session(path, n_flushes=4, per_flush=50):
    rec = SessionRecorder(path, {"station": "t", "session_id": "s1"}, flush_interval_s=60.0)
    k = 0
    for _ in range(n_flushes):
        for _ in range(per_flush):
            rec.write("/status", {"state": "collecting", "k": k}, 1_000 + k, schema={"title": "t.K", "type": "object"})
            k += 1
        rec.flush()
    rec.close()
    return k


def test_complete_file_is_left_alone(tmp_path):
    p = tmp_path / "a.mcap"
    _session(p)
    before = p.read_bytes()
    assert repair(p)["action"] == "complete" and p.read_bytes() == before


@pytest.mark.parametrize("cut", [0.35, 0.6, 0.8, 0.97])
def test_cut_file_is_rebuilt_whole_with_every_whole_message(tmp_path, cut):
    full = tmp_path / "full.mcap"
    n = _session(full)
    data = full.read_bytes()
    p = tmp_path / "cut.mcap"
    p.write_bytes(data[: int(len(data) * cut)])
    expect = read_recording(p).message_count        # what the crash reader recovers
    res = repair(p)
    assert res["action"] == "rebuilt" and res["messages"] == expect
    rec = read_recording(p, allow_truncated=False)  # now complete: summary + index
    assert rec.complete and rec.message_count == expect <= n
    if cut < 0.5:
        assert expect < n
    assert rec.session["session_id"] == "s1" and REPAIR_METADATA in rec.metadata
    ks = [m.message["k"] for m in rec.messages("/status")]
    assert ks == list(range(expect))                # in order, none invented
    assert not list(tmp_path.glob("*.repair"))


def test_too_short_to_hold_a_session_is_removed(tmp_path):
    p = tmp_path / "stub.mcap"
    p.write_bytes(b"\x89MCAP0\r\n\x01\x05")
    assert repair(p, remove_unrecoverable=True)["action"] == "removed" and not p.exists()
    p.write_bytes(b"\x89MCAP0\r\n\x01\x05")
    assert repair(p)["action"] == "unrecoverable" and p.exists()   # only the daemon, for its own files


def test_full_disk_during_rebuild_leaves_the_trimmed_file_readable(tmp_path):
    full = tmp_path / "full.mcap"
    _session(full)
    data = full.read_bytes()
    p = tmp_path / "cut.mcap"
    p.write_bytes(data[: int(len(data) * 0.7)] + b"\x05\xff\xff")   # a short write at the end
    end, complete = whole_prefix(p.read_bytes())
    assert not complete and end < len(data) * 0.7
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (64, hard))   # any new file past 64 bytes fails: EFBIG
    try:
        res = repair(p)
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    assert res["action"] == "trimmed" and "too large" in res["detail"].lower()
    assert p.stat().st_size == end and not list(tmp_path.glob("*.repair"))
    assert read_recording(p).message_count == res["messages"] > 0


def test_repair_dir_skips_the_open_file_and_clears_leftovers(tmp_path):
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    _session(a)
    _session(b)
    a.write_bytes(a.read_bytes()[:-100])
    (tmp_path / "x.mcap.repair").write_bytes(b"junk")
    b_before = b.read_bytes()
    b.write_bytes(b_before[:-50])
    out = repair_dir(tmp_path, exclude=[b])
    assert [r["action"] for r in out] == ["rebuilt"]
    assert read_recording(a).complete and not read_recording(b).complete
    assert not (tmp_path / "x.mcap.repair").exists()
    assert repair_dir(tmp_path / "missing") == []


def _limited(limit):
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, hard))
    return lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))


def test_salvaging_recorder_leaves_a_whole_file_when_the_disk_fills_mid_session(tmp_path):
    from hapticalign.recording.salvage import SalvagingRecorder
    from hapticalign.errors import RecordingError

    p = tmp_path / "s.mcap"
    restore = _limited(30_000)
    errors = []
    try:
        rec = SalvagingRecorder(p, {"station": "t", "session_id": "s2"}, flush_interval_s=60.0)
        rng = __import__("random").Random(1)
        for k in range(4000):
            try:   # incompressible payloads, so the limit is reached for sure
                rec.write("/status", {"k": k, "noise": "%030x" % rng.getrandbits(120)}, 1000 + k,
                          schema={"title": "t.K", "type": "object"})
                if k % 100 == 99:
                    rec.flush()
            except RecordingError as exc:
                errors.append(str(exc))
        with pytest.raises((RecordingError, OSError)):   # the error still reaches the caller
            rec.close()
    finally:
        restore()
    assert errors and "too large" in errors[0].lower()
    data = p.read_bytes()
    assert whole_prefix(data)[0] == len(data) <= 30_000      # no half-written record
    got = read_recording(p)
    ks = [m.message["k"] for m in got.messages("/status")]
    assert ks and ks == list(range(len(ks)))                 # what is there is the start, in order
    assert got.session["session_id"] == "s2"


def test_salvaging_recorder_removes_a_file_the_full_disk_cut_inside_its_header(tmp_path):
    from hapticalign.recording.salvage import SalvagingRecorder
    from hapticalign.errors import RecordingError

    p = tmp_path / "h.mcap"
    restore = _limited(20)
    try:
        with pytest.raises(RecordingError):
            SalvagingRecorder(p, {"station": "t", "session_id": "s3"})
    finally:
        restore()
    assert not p.exists()


def test_salvaging_recorder_is_a_plain_recorder_when_all_goes_well(tmp_path):
    from hapticalign.recording.salvage import SalvagingRecorder

    p = tmp_path / "ok.mcap"
    rec = SalvagingRecorder(p, {"station": "t", "session_id": "s4"}, flush_interval_s=0.1)
    for k in range(100):
        rec.write("/status", {"k": k}, 1000 + k, schema={"title": "t.K", "type": "object"})
    rec.close()
    got = read_recording(p, allow_truncated=False)
    assert got.count("/status") == 100 and "hapticalign.repair" not in got.metadata


def test_repair_dir_never_removes_a_file_the_daemon_could_not_have_written(tmp_path):
    """The daemon's start-up repair: a stray text file or another tool's MCAP in the records
    directory is left as it was; only a stub the daemon itself began goes."""
    text = tmp_path / "notes.mcap"
    text.write_bytes(b"lab notes, not a recording\n" * 50)
    stub = tmp_path / "default-s9.mcap"
    stub.write_bytes(b"\x89MCAP0\r\n\x01\x05")
    out = {Path(r["path"]).name: r["action"] for r in repair_dir(tmp_path)}
    assert out == {"notes.mcap": "unrecoverable", "default-s9.mcap": "removed"}
    assert text.read_bytes() == b"lab notes, not a recording\n" * 50 and not stub.exists()
