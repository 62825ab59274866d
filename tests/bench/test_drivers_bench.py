"""`hapticalign bench drivers` parts run and report the figures they promise (tiny sizes here;
the targets themselves are measured by the benchmark, never asserted on timing)."""
import shutil

import pytest

from hapticalign.bench import drivers as bench
from hapticalign.bench.bridge_links import LINKS, bench_bridge_links


def test_random_bytes_part_reports_exceptions_and_false_frames():
    r = bench.bench_random(0.3, seed=1)
    assert r["bytes"] == 300_000 and r["exceptions"] == 0 and r["false_frames"] == 0 and r["MB_per_s"] > 0


def test_interleaved_part_decodes_every_intact_frame():
    r = bench.bench_interleaved(300, seed=2)
    assert r["intact_frames"] == 300 and r["decoded"] == 300 and r["in_order_and_equal"] and r["missing"] == 0


def test_replug_part_measures_a_resume_time():
    r = bench.bench_replug(1, seed=3)
    # a state arrived after the replug (not the bench's 5 s give-up value), within the 1 s the
    # driver promises (docs/drivers.md; measured there 15.5 ms median, 19.8 ms max: 50x headroom)
    assert r["cycles"] == 1 and r["reconnects"] == 1 and r["resumed"] == 1
    assert 0 < r["resume_ms_max"] < 1000


@pytest.mark.skipif(shutil.which("cc") is None or shutil.which("make") is None, reason="no C compiler or make on this machine")
def test_bridge_links_part_reads_every_link_of_the_real_bridge():
    r = bench_bridge_links(1.0)
    assert "skipped" not in r, r
    for link in LINKS:
        f = r[link]
        # the stub's servo loop runs at 1 kHz: about a thousand frames a second on every link (wide
        # bounds: a loaded machine), each one's state after its write (causality), nothing forged
        assert 800 <= f["rate_hz"] <= 1200, (link, f)
        assert 0 < f["write_to_state_ms_p50"] <= f["write_to_state_ms_p99"] <= f["write_to_state_ms_max"], (link, f)
        assert f["forged_frames"] == 0 and f["bridge_ring_drops"] is not None
    assert r["keyed"]["url"].startswith("keyed://127.0.0.1:") and r["tcp"]["url"].startswith("socket://127.0.0.1:")
