"""`hapticalign bench drivers` parts run and report the figures they promise (tiny sizes here;
the targets themselves are measured by the benchmark, never asserted on timing)."""
from hapticalign.bench import drivers as bench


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
