"""The soak's hostile-input and slow faults (issue 15), one calibration each, on the real topology
(router, daemon process, simulated Touch on a pty, headset and hostile peers on zenoh): every
fault survived as bench/soak_faults.py defines it, no internal error anywhere, the counts in the
summary. Whether a flood costs stylus frames is a performance figure: `hapticalign bench soak
--schedule none,big_flood,big_flood,big_flood --touch-hz 1000` measures it (docs/service.md)."""
import json

import pytest

from hapticalign.bench.soak import Soak

pytestmark = pytest.mark.timeout(300)


def test_hostile_faults_are_survived_and_counted(tmp_path):
    soak = Soak(tmp_path, seed=5, touch_hz=250.0, log=lambda *a: None)
    results = []
    try:
        for fault in ("stamps", "huge_ints", "frozen", "record_dir", "big_flood"):
            results.append(soak.calibration(fault))
    finally:
        res = soak.finish()
    by = {r["fault"]: r for r in results}
    log = soak.daemon.log_text()
    # big_flood's "survived" is 0 frames and 0 presses lost: a performance figure, the bench's (module doc)
    failed = [{k: v for k, v in r.items() if k not in ("flood_by_kind",)} for r in results
              if not r["survived"] and r["fault"] != "big_flood"]
    assert not failed, json.dumps(failed) + log[-1500:]
    # each bad stamp refused with its reason, no press lost to it
    assert by["stamps"]["malformed"]["clock"] >= 2 and by["stamps"]["malformed"]["late"] >= 1 and by["stamps"]["malformed"]["range"] >= 1
    assert by["stamps"]["presses_lost"] == 0 and by["huge_ints"]["presses_lost"] == 0
    # the cmd/start query with a 5,000-digit integer was answered with an error
    assert by["huge_ints"]["reply"]["ok"] is False and "digits" in by["huge_ints"]["reply"]["error"]
    # the frozen device showed stalled, connected false, within a second, then streamed again
    assert by["frozen"]["stalled_after_s"] <= 1.0 and by["frozen"]["stalled_connected"] is False
    # the second daemon refused its record dir (a regular file) at start, naming it
    assert by["record_dir"]["exit_status"] == 2 and "not a directory" in by["record_dir"]["message"]
    # the flood peer's 10,000 payloads were all sent and refused, each kind with its reason, none an internal error
    fl = by["big_flood"]
    assert fl["flood_sent"] == 10_000 and fl["internal_errors"] == 0
    # (which ones reach the parser depends on the per-key budget, the rest count as rate)
    assert fl["malformed"]["not_json"] > 0 and fl["malformed"]["range"] > 0 and fl["malformed"]["clock"] > 0
    # zenoh may drop a few of a best-effort flood in transit on a loaded machine (seen: 3 of 10,000)
    assert res["messages_rejected"] >= 9_900
    assert res["internal_errors"] == 0 and all(r["internal_errors"] == 0 for r in results)
    assert "Traceback" not in log
    assert res["mcap_whole"] == res["mcap_files"] >= 5
    start, peak, end = res["rss_start_max_end_kb"]
    assert 0 < start <= peak and 0 < end <= peak
    assert set(res) >= {"frames_lost", "presses_lost", "internal_errors"}
