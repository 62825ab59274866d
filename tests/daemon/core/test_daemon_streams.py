"""Clock offset estimation and time-aligned buffers on the host clock."""
import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import StylusState
from hapticalign.daemon.wire.payloads import WorldSample
from hapticalign.daemon.core.streams import ClockOffset, SampleBuffer
from hapticalign.drivers.history import StylusHistory

MS = 1_000_000


def sample(src, host, x=0.0, tracked=True, seq=None):
    return WorldSample(source_time_ns=src, host_time_ns=host, position=np.array([x, 0, 0]), orientation=None, tracked=tracked, seq=seq)


def test_clock_offset_takes_the_fastest_arrival_in_the_window():
    c = ClockOffset(window_s=1.0)
    assert c.offset_ns is None
    offset = -3_600 * 10**9   # source clock one hour ahead
    delays = [5, 2, 9, 3, 7]
    for k, d in enumerate(delays):
        src = k * 10 * MS
        c.observe(src, src - offset + d * MS)
    assert c.offset_ns == -offset + 2 * MS
    assert c.to_host(0) == -offset + 2 * MS
    # the 2 ms sample leaves the window: the next best takes over
    c.observe(2000 * MS, 2000 * MS - offset + 4 * MS)
    assert c.offset_ns == -offset + 4 * MS
    assert ClockOffset(fixed_ns=0).offset_ns == 0


def test_buffer_window_on_host_clock_and_out_of_order():
    b = SampleBuffer("f", keep_s=10)
    off = 1_000 * MS
    for k in [0, 1, 2, 4, 3, 5]:               # 3 arrives late
        b.add(sample(k * 10 * MS, k * 10 * MS + off + (20 * MS if k == 3 else 0), x=k))
    assert b.clock.offset_ns == off
    got = b.window(off + 15 * MS, off + 41 * MS)
    assert [s.position[0] for s in got] == [2, 3, 4]
    near, dist = b.nearest(off + 33 * MS)
    assert near.position[0] == 3 and dist == 3 * MS
    assert b.newest_host_ns() == off + 50 * MS
    assert b.received == 6


def test_buffer_counts_sequence_gaps_and_trims():
    b = SampleBuffer("h", keep_s=1)
    for k in range(0, 3000):
        if k in (10, 11):
            continue
        b.add(sample(k * MS, k * MS, seq=k))
    assert b.seq_gaps == 2
    assert len(b.window(0, 10**12)) < 2000        # older than keep_s got dropped
    assert b.window(2000 * MS, 2999 * MS)[0].position[0] == 0


def state(t_ns, x):
    return StylusState(device_time_ns=t_ns, host_time_ns=t_ns, position=np.array([x, 0.0, 0.0]), orientation=Rotation.identity())


def test_stylus_speed_around_a_time():
    h = StylusHistory(keep_s=5)
    for k in range(2000):                        # 1 kHz: still, then 0.2 m/s from t = 1 s
        t = k * MS
        x = 0.0 if k < 1000 else (k - 1000) * 1e-3 * 0.2
        h.add(state(t, x + (1e-5 if k % 2 else 0)))   # quantisation jitter
    assert h.max_speed(200 * MS, 800 * MS) < 0.002
    assert abs(h.max_speed(1200 * MS, 1800 * MS) - 0.2) < 0.01
    assert h.max_speed(900 * MS, 1100 * MS) > 0.1
    assert h.state_at(1500 * MS + 300).host_time_ns == 1500 * MS
    assert h.max_speed(5000 * MS, 6000 * MS) is None


def test_a_restarted_source_clock_is_followed_at_once():
    b = SampleBuffer("f", keep_s=10)
    for k in range(50):                         # app clock one hour ahead
        b.add(sample(3600_000 * MS + k * 10 * MS, k * 10 * MS + 2 * MS, x=k))
    assert b.clock.offset_ns == -3600_000 * MS + 2 * MS
    for k in range(50, 60):                     # the app restarts: its clock starts again near 0
        b.add(sample((k - 50) * 10 * MS, k * 10 * MS + 2 * MS, x=k))
    assert b.clock.offset_ns == 500 * MS + 2 * MS and b.clock.resets == 1
    got = b.window(550 * MS, 600 * MS)
    assert [s.position[0] for s in got] == [55, 56, 57, 58, 59]
    # small delay changes never reset
    c = ClockOffset()
    for k, d in enumerate([1, 30, 2, 250, 3]):
        assert c.observe(k * MS, k * MS + d * MS) is False


def test_observe_to_host_is_observe_then_to_host():
    import random

    from hapticalign.daemon.core.streams import ClockOffset

    rnd = random.Random(3)
    for fixed in (None, 0, 123):
        a, b = ClockOffset(window_s=0.05, fixed_ns=fixed), ClockOffset(window_s=0.05, fixed_ns=fixed)
        host = 10**12
        for k in range(3000):
            host += rnd.randint(0, 2_000_000)
            src = host - 5_000_000 - rnd.randint(0, 3_000_000) + (7 * 10**9 if k > 2000 else 0)   # a clock jump too
            b.observe(src, host)
            assert a.observe_to_host(src, host) == b.to_host(src)
        assert a.resets == b.resets and a.offset_ns == b.offset_ns


def test_stylus_history_keeps_numbers_not_state_objects():
    # 10 s at 1 kHz as objects kept 20,000 of them alive for the cyclic GC to walk: the history
    # must hold its states as columns, so a state it was given is freed once filed.
    import gc
    import weakref

    h = StylusHistory(keep_s=2)
    refs = []
    for k in range(300):
        s = StylusState(device_time_ns=k * MS + 7, host_time_ns=k * MS, position=np.array([k * 1e-4, 0.01, -0.02]),
                        orientation=Rotation.from_euler("xyz", [k * 0.1, 5.0, -3.0], degrees=True),
                        buttons=k % 4, flags=1, sequence=k, joints_rad=np.arange(6.0) + k if k % 2 else None)
        refs.append(weakref.ref(s))
        h.add(s)
        del s
    assert h.state_at(299 * MS) is not None   # files the waiting ones
    gc.collect()
    assert sum(r() is not None for r in refs) == 0
    got = h.state_at(151 * MS)
    assert (got.device_time_ns, got.host_time_ns, got.buttons, got.flags, got.sequence) == (151 * MS + 7, 151 * MS, 3, 1, 151)
    np.testing.assert_allclose(got.position, [151e-4, 0.01, -0.02])
    np.testing.assert_allclose(got.joints_rad, np.arange(6.0) + 151)
    assert h.state_at(150 * MS).joints_rad is None
    want = Rotation.from_euler("xyz", [15.1, 5.0, -3.0], degrees=True)
    assert (got.orientation.inv() * want).magnitude() < 1e-9


def test_stylus_history_drops_what_is_older_than_keep_s_and_grows_for_fast_devices():
    h = StylusHistory(keep_s=1)
    for k in range(25_000):                       # 10 kHz for 2.5 s: more than the first allocation
        h.add(state(k * 100_000, 0.0))
    assert h.newest_host_ns() == 24_999 * 100_000
    assert h.state_at(0).host_time_ns >= 2_499_900_000 - 1_000_000_000   # older ones are gone
    assert h.state_at(0).host_time_ns <= 2_499_900_000 - 1_000_000_000 + 64 * 100_000
    assert h.state_at(2_000_000_000).host_time_ns == 2_000_000_000
    assert h.latest().host_time_ns == 24_999 * 100_000


def test_stylus_history_keeps_its_index_sorted_when_the_filed_time_steps_back():
    h = StylusHistory()
    h.add(state(10 * MS, 0.0))
    h.add(state(20 * MS, 0.001), host_ns=30 * MS)
    h.add(state(25 * MS, 0.002), host_ns=28 * MS)   # an offset update moved the mapping back
    assert h.newest_host_ns() == 30 * MS
    assert h.state_at(29 * MS).host_time_ns == 10 * MS
    assert h.state_at(30 * MS).host_time_ns == 25 * MS


def test_observe_to_host_maps_by_the_fastest_delay_worked_by_hand():
    # a source clock 7 s behind the host, samples 10 ms apart arriving 6, 3, 8, 4 ms after their stamps:
    # the offset is 7 s + 3 ms (the fastest arrival so far), each mapped stamp is stamp + that offset
    c = ClockOffset(window_s=1.0)
    got = [c.observe_to_host(k * 10 * MS, 7_000 * MS + k * 10 * MS + d * MS) for k, d in enumerate([6, 3, 8, 4])]
    assert got == [7_006 * MS, 7_013 * MS, 7_023 * MS, 7_033 * MS]
    pinned = ClockOffset(fixed_ns=0)
    assert pinned.observe_to_host(123 * MS, 999 * MS) == 123 * MS      # host clock already: as stamped
