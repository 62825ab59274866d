"""Hostile stamps and numbers, piece by piece (issue 15, defects 1 and 2). The expected verdicts come
from the rules as docs/zenoh-api.md states them, worked by hand here: a stream at 90 Hz whose
transport delay is 5 ms; the offset estimate is its smallest arrival - t_ns."""
import json

import numpy as np
import pytest

from hapticalign.daemon.wire import payloads
from hapticalign.daemon.wire.payloads import PayloadError, WorldSample
from hapticalign.daemon.wire.plausible import check_sample
from hapticalign.daemon.core.clock_guard import ClockRules
from hapticalign.daemon.core.streams import ClockOffset, SampleBuffer

MS = 1_000_000
S = 1_000_000_000
PERIOD = 11_111_111            # 90 Hz
SOURCE_EPOCH = 7 * S          # the app's clock reads 7 s when the host's reads 1000 s
HOST0 = 1000 * S


def sample(k: int, *, stamp_shift_ns: int = 0, delay_ns: int = 5 * MS, arrival_ns: int | None = None) -> WorldSample:
    """Sample k of the stream: stamped SOURCE_EPOCH + k periods (+ shift), arriving delay later."""
    t_src = SOURCE_EPOCH + k * PERIOD + stamp_shift_ns
    arrival = HOST0 + k * PERIOD + delay_ns if arrival_ns is None else arrival_ns
    return WorldSample(t_src, arrival, np.array([0.3, 0.0, 1.2]), None)


def stream(n: int = 90) -> SampleBuffer:
    buf = SampleBuffer("fingertip", clock=ClockOffset(rules=ClockRules()))
    for k in range(n):
        assert buf.add(sample(k)) is None
    return buf


OFFSET = HOST0 + 5 * MS - SOURCE_EPOCH    # host = source + offset, by hand


def test_one_future_stamp_is_an_outlier_and_moves_nothing():
    buf = stream()
    assert buf.clock.offset_ns == OFFSET
    err = buf.add(sample(90, stamp_shift_ns=3 * S))     # stamped 3 s ahead, arriving on time
    assert isinstance(err, PayloadError) and err.reason == "clock"
    assert "3.000 s ahead" in str(err) and "fingertip" in str(err)
    assert buf.clock.offset_ns == OFFSET and buf.clock.resets == 0
    assert buf.received == 90 and buf.stats(HOST0)["clock_outliers"] == 1
    # the next ordinary sample is filed and mapped as before: 5 ms before its arrival
    assert buf.add(sample(91)) is None
    assert buf.newest_host_ns() == HOST0 + 91 * PERIOD + 5 * MS


@pytest.mark.parametrize("shift_ns, words", [(-2 * S, "behind"), (int(1e15), "ahead"), (-int(1e15), "behind"),
                                             (-SOURCE_EPOCH - 90 * PERIOD + 1, "behind")])
def test_absurd_but_valid_stamps_are_outliers(shift_ns, words):
    buf = stream()
    err = buf.add(sample(90, stamp_shift_ns=shift_ns))
    assert err is not None and err.reason == ("clock" if words == "ahead" else "late") and words in str(err)
    assert buf.clock.offset_ns == OFFSET and buf.clock.resets == 0


def test_jitter_of_two_seconds_never_resets_and_the_stream_goes_on():
    buf = stream()
    rng = np.random.default_rng(4)
    outliers = expected = 0
    for k in range(90, 1590):           # 1,500 junk samples, stamps off by up to +-2 s, among the live stream
        shift = int(rng.uniform(-2.0, 2.0) * S)
        # by the rule: more than 20 ms ahead, or more than 1 s behind (a delay no capture waits for)
        expected += shift > 0.02 * S or shift < -1.0 * S
        outliers += buf.add(sample(k, stamp_shift_ns=shift)) is not None
        assert buf.add(sample(k)) is None
    # a stamp up to 20 ms ahead is ordinary and may lower the estimate by 2 ms (the slew): a few do
    assert abs(outliers - expected) <= 10 and expected > 1000 and buf.clock.resets == 0
    assert OFFSET - 30 * MS <= buf.clock.offset_ns <= OFFSET   # 2 ms each, a band of 20 ms in 4 s of junk


def test_a_new_clock_epoch_is_taken_after_five_agreeing_samples_over_100_ms():
    buf = stream()
    jump = 60 * S                      # the app restarted: its clock now reads 60 s more
    verdicts = [buf.add(sample(k, stamp_shift_ns=jump)) for k in range(90, 101)]
    # samples 90..99 arrive within 9 periods = 99.99 ms < 100 ms: outliers; sample 100 (111 ms) confirms
    assert [v is None for v in verdicts] == [False] * 10 + [True]
    assert buf.clock.resets == 1 and buf.clock.offset_ns == OFFSET - jump
    assert len(buf.window(-2**62, 2**62)) == 1 and buf.add(sample(101, stamp_shift_ns=jump)) is None   # the old epoch dropped


def test_a_faster_path_for_good_shifts_the_estimate_and_keeps_the_history():
    buf = stream()
    got = [buf.add(sample(k, delay_ns=5 * MS - 40 * MS // 10)) for k in range(90, 92)]   # 4 ms faster: ordinary
    assert got == [None, None] and buf.clock.offset_ns == OFFSET - 4 * MS    # 2 ms per arrival at most
    got = [buf.add(sample(k, delay_ns=-60 * MS)) for k in range(92, 103)]   # 65 ms faster than before, for good
    assert [g is None for g in got] == [False] * 10 + [True] and buf.clock.resets == 1
    assert buf.clock.offset_ns == OFFSET - 65 * MS and len(buf.window(-2**62, 2**62)) == 93    # none of the history dropped


def test_a_burst_held_up_in_transport_is_late_but_no_new_epoch():
    buf = stream()
    # 20 samples stamped as usual arrive together 1.5 s after the first of them was due: their
    # delays spread over 20 periods (211 ms), more than the 50 ms agreement, and they arrive in 1 ms
    arrive = HOST0 + 90 * PERIOD + int(1.5 * S)
    got = [buf.add(sample(k, arrival_ns=arrive + (k - 90) * 50_000)) for k in range(90, 110)]
    late = [g for g in got if g is not None]
    assert late and all("behind" in str(g) for g in late)
    assert buf.clock.resets == 0 and buf.clock.offset_ns == OFFSET


def test_fixed_clock_refuses_future_stamps_and_never_resets():
    buf = SampleBuffer("hmd", clock=ClockOffset(fixed_ns=0, rules=ClockRules()))
    now = HOST0
    assert buf.add(WorldSample(now - 3 * MS, now, np.zeros(3), None)) is None
    err = buf.add(WorldSample(now + 3 * S, now + MS, np.zeros(3), None))
    assert err is not None and "ahead" in str(err)
    for k in range(20):
        assert buf.add(WorldSample(now + 3 * S + k * PERIOD, now + k * PERIOD, np.zeros(3), None)) is not None
    assert buf.clock.resets == 0 and buf.clock.offset_ns == 0


def test_a_position_99_m_away_is_out_of_range_and_untracked_is_not_judged():
    far = WorldSample(1, 2, np.array([0.0, 99.0, 0.0]), None)
    err = check_sample(far)
    assert err is not None and err.reason == "range" and "99.0 m" in str(err)
    assert check_sample(WorldSample(1, 2, np.array([0.0, 99.0, 0.0]), None, tracked=False)) is None
    assert check_sample(WorldSample(1, 2, np.array([3.0, -4.0, 1.5]), None)) is None


HUGE = "9" * 5000


@pytest.mark.parametrize("text, schema", [
    ('{"t_ns": %s, "position": [0, 0, 0], "orientation": [0, 0, 0, 1]}' % HUGE, "hmd"),
    ('{"t_ns": 1, "position": [%s, 0, 0], "orientation": [0, 0, 0, 1]}' % HUGE, "hmd"),
    ('{"t_ns": 1, "tracked": true, "position": [0, 0, 0], "seq": -%s}' % HUGE, "fingertip"),
    ('{"reason": %s}' % HUGE, "command"),
])
def test_a_5000_digit_integer_is_a_clean_not_json_refusal(text, schema):
    with pytest.raises(PayloadError) as e:
        payloads.decode(text.encode(), schema, max_bytes=1 << 20)
    assert e.value.reason == "not_json" and "digits" in str(e.value)


@pytest.mark.parametrize("t_ns", [-int(1e18), -1, 2**63, 10**30])
def test_t_ns_outside_int64_or_negative_is_a_schema_error(t_ns):
    text = json.dumps({"t_ns": t_ns, "position": [0, 0, 0], "orientation": [0, 0, 0, 1]}).encode()
    with pytest.raises(PayloadError) as e:
        payloads.parse_hmd(text, convention="openxr", host_time_ns=1, max_bytes=4096)
    assert e.value.reason == "schema" and "t_ns" in str(e.value)


def test_int64_limits_themselves_are_accepted():
    text = json.dumps({"t_ns": 2**63 - 1, "position": [0, 0, 0], "orientation": [0, 0, 0, 1], "seq": 0}).encode()
    assert payloads.parse_hmd(text, convention="openxr", host_time_ns=1, max_bytes=4096).source_time_ns == 2**63 - 1


def test_a_peer_repeating_one_stamp_cannot_grow_a_buffer_without_bound():
    """No estimate yet: the first stamp defines it, and the same stamp again is ordinary; 50,000 of
    them (100 s at the 500/s the buffer is sized for, over keep_s of 10 s) keep at most 5,000."""
    buf = SampleBuffer("fingertip", clock=ClockOffset(rules=ClockRules()))
    for k in range(50_000):
        buf.add(WorldSample(10**15, HOST0 + k * 10_000, np.zeros(3), None))   # 100 kHz arrivals, within 0.5 s
    assert buf.received == 50_000 and len(buf.window(-2**62, 2**62)) <= 5000


def test_a_sample_refused_for_its_stamp_is_no_sequence_gap():
    buf = SampleBuffer("fingertip", clock=ClockOffset(rules=ClockRules()))
    for k in range(10):
        s = sample(k, stamp_shift_ns=3 * S if k == 5 else 0)
        buf.add(WorldSample(s.source_time_ns, s.host_time_ns, s.position, None, seq=k))
    assert buf.clock_outliers == 1 and buf.seq_gaps == 0
    s12 = sample(12)
    buf.add(WorldSample(s12.source_time_ns, s12.host_time_ns, s12.position, None, seq=12))   # 10 and 11 never came
    assert buf.seq_gaps == 2


def test_late_follows_the_longest_capture_wait():
    from hapticalign.daemon.core.capture import Capturer
    from hapticalign.daemon.wire.config import load_config

    cfg = load_config(None, flags={"capture": {"max_wait_ms": 2500.0}})
    assert Capturer.from_config(cfg).fingertip.clock.guard.rules.late_s == 2.5
    assert Capturer.from_config(load_config(None)).hmd.clock.guard.rules.late_s == 1.0


def test_a_young_estimate_takes_honest_samples_that_beat_its_busy_start():
    # A daemon starting under load: its first 10 arrivals each waited 40 ms for the callback
    # (delay 45 ms), then the host frees up and samples come at the true 5 ms: 40 ms faster than
    # the estimate, beyond future_s (20 ms) but within warmup_future_s (250 ms) of a young one.
    buf = SampleBuffer("hmd", clock=ClockOffset(rules=ClockRules()))
    for k in range(10):
        assert buf.add(sample(k, delay_ns=45 * MS)) is None
    got = [buf.add(sample(k)) for k in range(10, 30)]
    assert got == [None] * 20 and buf.clock_outliers == 0
    # each lowered the estimate by the 2 ms slew at most: 20 arrivals, the full 40 ms
    assert buf.clock.offset_ns == OFFSET
    # one stamped 3 s ahead is no warm-up: an outlier, young estimate or not
    err = buf.add(sample(30, stamp_shift_ns=3 * S))
    assert err is not None and err.reason == "clock"


def test_a_mature_estimate_refuses_what_a_young_one_takes():
    buf = stream()                                   # 90 ordinary arrivals: no longer young
    err = buf.add(sample(90, stamp_shift_ns=40 * MS))   # 40 ms ahead: more than future_s
    assert err is not None and err.reason == "clock" and "0.040 s ahead" in str(err)
