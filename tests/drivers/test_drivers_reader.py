"""DeviceReader on real ptys (and the simulated HID device): events, debounce, ring buffer,
counters, reconnect after unplug, stall recovery, listener faults."""
import time

import numpy as np

import pytest

from hapticalign.core import StylusState
from hapticalign.drivers import ButtonEdge, ButtonEvent, ConnectionEvent, DeviceReader
from hapticalign.sim_devices.touch import SimHidBus, SimHidTouch, SimTouch
from support.drivers import Collect, wait_for
from support.touch_placeholder import PlaceholderScenario




@pytest.fixture
def sim(tmp_path):
    s = SimTouch(PlaceholderScenario(duration_s=1.2, press_times_s=(0.3, 0.8), hold_s=0.1), 1000,
                 link=str(tmp_path / "touch"), loop=True)
    s.source.skip_log = []
    s.start()
    yield s
    s.stop()


def test_button_edges_carry_the_first_sample_of_the_new_level(sim):
    c = Collect()
    r = DeviceReader(sim.link, debounce_ms=10)
    r.add_listener(c)
    with r:
        assert wait_for(lambda: len(c.of(ButtonEvent)) >= 4, 5.0)
        st = r.stats()
    presses = [e for e in c.of(ButtonEvent) if e.pressed]
    releases = [e for e in c.of(ButtonEvent) if not e.pressed]
    assert presses and releases
    # The scripted instants (ms into each 1.2 s loop). The edge's sample is the tick at that instant,
    # or, where the simulated Touch starved in this process skipped it, the first tick it sent after:
    # every tick in between is in its skip log (tick k is sequence k, at k ms).
    skipped = {first + i for first, n in sim.skip_log() for i in range(n)}

    def first_sent_tick_at(e, instants_ms):
        k = round(e.device_time_ns / 1e6)
        return any(k >= k0 and all(j in skipped for j in range(k0, k))
                   for k0 in (k - (k % 1200) + t for t in instants_ms))

    for e in presses:
        assert e.button == 1 and e.state.buttons & 1
        assert isinstance(e.state, StylusState) and e.device_time_ns == e.state.device_time_ns
        assert first_sent_tick_at(e, (300, 800)), (e.device_time_ns, sorted(skipped))
    for e in releases:
        assert first_sent_tick_at(e, (400, 900)), (e.device_time_ns, sorted(skipped))
    assert st["button_events"] >= 4
    assert isinstance(c.of(ConnectionEvent)[0], ConnectionEvent) and c.of(ConnectionEvent)[0].connected


def test_a_glitch_shorter_than_the_debounce_is_not_a_press(tmp_path):
    sc = PlaceholderScenario(duration_s=1.0, press_times_s=(0.2,), hold_s=0.004)  # 4 ms blip
    with SimTouch(sc, 1000, link=str(tmp_path / "t")) as s:
        c = Collect()
        with DeviceReader(s.link, debounce_ms=10) as r:
            r.add_listener(c)
            assert wait_for(lambda: r.stats()["frames"] > 2100, 5.0)
    assert c.of(ButtonEvent) == []


def test_edges_come_at_the_first_sample_before_their_debounced_event_and_a_blip_is_only_an_edge(tmp_path):
    sc = PlaceholderScenario(duration_s=1.0, press_times_s=(0.2, 0.6), hold_s=0.1)
    with SimTouch(sc, 1000, link=str(tmp_path / "t")) as s:
        c = Collect()
        with DeviceReader(s.link, debounce_ms=10, report_edges=True) as r:
            r.add_listener(c)
            assert wait_for(lambda: sum(e.pressed for e in c.of(ButtonEvent)) >= 2, 5.0)
        with c.lock:
            order = [e for e in c.events if isinstance(e, (ButtonEdge, ButtonEvent))]
    for k, ev in enumerate(order):
        if isinstance(ev, ButtonEvent):
            edge = next(e for e in reversed(order[:k]) if isinstance(e, ButtonEdge) and e.button == ev.button)
            assert (edge.pressed, edge.device_time_ns, edge.state) == (ev.pressed, ev.device_time_ns, ev.state)
    blip = PlaceholderScenario(duration_s=1.0, press_times_s=(0.2,), hold_s=0.004)
    with SimTouch(blip, 1000, link=str(tmp_path / "b")) as s:
        c = Collect()
        with DeviceReader(s.link, debounce_ms=10, report_edges=True) as r:
            r.add_listener(c)
            assert wait_for(lambda: r.stats()["frames"] > 1100, 5.0)
    assert c.of(ButtonEvent) == [] and any(e.pressed for e in c.of(ButtonEdge))
    with DeviceReader(str(tmp_path / "none")) as r:   # off by default
        assert r.report_edges is False


def test_the_readers_history_holds_the_recent_states_and_measures_speed(sim):
    with DeviceReader(sim.link, ring_seconds=2.0) as r:
        assert wait_for(lambda: r.stats()["frames"] > 600)
        latest = r.latest()
        assert latest is not None
        a = r.history.state_at(latest.host_time_ns - 200_000_000)
        assert a is not None and isinstance(a, StylusState) and a.host_time_ns <= latest.host_time_ns - 200_000_000
        # The placeholder's script: p(t) = (0.05 cos πt, 0.05 + 0.02 sin πt, 0.03) m, t the tick's
        # ms into its 1.2 s loop (1201 ticks), so its speed runs from 0.02π to 0.05π m/s with the
        # phase, and jumps where the loop starts again. The reader's largest 20 ms displacement in
        # the window must be what the script's own 20 ms chords there give: at least their largest
        # over the window's middle, at most their largest over it widened by the host/device jitter.
        v = r.history.max_speed(latest.host_time_ns - 150_000_000, latest.host_time_ns - 50_000_000)
        last_tick = int(latest.sequence)

        def chords(lo_ms, hi_ms):
            k = np.arange(last_tick - hi_ms, last_tick - lo_ms - 20)
            t0, t1 = (k % 1201) / 1000, ((k + 20) % 1201) / 1000
            p0 = np.stack([0.05 * np.cos(np.pi * t0), 0.05 + 0.02 * np.sin(np.pi * t0)], axis=1)
            p1 = np.stack([0.05 * np.cos(np.pi * t1), 0.05 + 0.02 * np.sin(np.pi * t1)], axis=1)
            return np.linalg.norm(p1 - p0, axis=1) / 0.02

        assert 0.95 * chords(60, 140).max() <= v <= 1.05 * chords(40, 160).max(), (v, chords(60, 140).max())


def test_speed_of_a_still_stylus_is_near_zero(tmp_path):
    with SimTouch(PlaceholderScenario(still=True), 1000, link=str(tmp_path / "t")) as s:
        with DeviceReader(s.link) as r:
            assert wait_for(lambda: r.stats()["frames"] > 300)
            t = r.latest().host_time_ns
            assert r.history.max_speed(t - 100_000_000, t) < 1e-4


def test_faults_are_counted_and_never_raised(tmp_path):
    with SimTouch(PlaceholderScenario(), 1000, faults="garbage=0.05,bitflip=0.02,truncate=0.02,drop=0.01",
                  link=str(tmp_path / "t"), seed=4) as s:
        with DeviceReader(s.link) as r:
            assert wait_for(lambda: r.stats()["frames"] > 1000)
            st = r.stats()
    assert 500 < st["rate_hz"] < 1100  # frames in the last second; loose for a loaded CI box
    assert st["crc_failures"] > 0 and st["resyncs"] > 0 and st["gaps"] > 0 and st["lost_frames"] >= st["gaps"]
    assert st["connected"] and st["reconnects"] == 0


def test_a_reader_without_a_ring_still_counts_its_rate_and_knows_its_latest_state(tmp_path):
    with SimTouch(PlaceholderScenario(), 1000, link=str(tmp_path / "t")) as s:
        c = Collect()
        with DeviceReader(s.link, ring_seconds=0) as r:
            r.add_listener(c)
            assert r.history is None
            assert wait_for(lambda: r.stats()["frames"] > 2200)
            st, latest = r.stats(), r.latest()
    assert 500 < st["rate_hz"] < 1100
    assert latest is c.of(StylusState)[-1] or latest.sequence <= c.of(StylusState)[-1].sequence


def test_unplug_replug_resumes_within_a_second_without_restart(sim):
    c = Collect()
    r = DeviceReader(sim.link, reconnect_backoff=(0.1, 2.0))
    r.add_listener(c)
    with r:
        assert wait_for(lambda: r.stats()["frames"] > 100)
        sim.unplug()
        assert wait_for(lambda: not r.connected, 2.0)
        time.sleep(2.5)  # long enough for the backoff to reach its maximum
        back = time.monotonic_ns()
        sim.replug()
        assert wait_for(lambda: r.latest() is not None and r.latest().host_time_ns > back, 3.0)
        resume_s = (r.latest().host_time_ns - back) / 1e9
        st = r.stats()
    assert resume_s < 1.0
    conn = c.of(ConnectionEvent)
    assert [e.connected for e in conn[:3]] == [True, False, True]
    assert "disconnected" in conn[1].reason and conn[2].reason == "reconnected"
    assert st["reconnects"] == 1


def test_a_stall_is_counted_and_the_port_reopened(tmp_path):
    with SimTouch(PlaceholderScenario(), 1000, faults="stall=0.3+0.8", link=str(tmp_path / "t")) as s:
        c = Collect()
        with DeviceReader(s.link, stall_s=0.3) as r:
            r.add_listener(c)
            assert wait_for(lambda: r.stats()["stalls"] >= 1, 3.0)
            assert wait_for(lambda: r.connected and r.latest() is not None
                            and time.monotonic_ns() - r.latest().host_time_ns < 50_000_000, 3.0)
    assert any(e.reason == "stalled" for e in c.of(ConnectionEvent) if not e.connected)


def test_a_failing_listener_does_not_stop_the_stream(sim):
    def bad(ev):
        raise RuntimeError("listener bug")
    good = Collect()
    with DeviceReader(sim.link) as r:
        r.add_listener(bad)
        r.add_listener(good)
        assert wait_for(lambda: len(good.of(StylusState)) > 200)
        assert r.stats()["listener_errors"] > 200
        r.remove_listener(bad)


def test_stop_is_idempotent_and_a_missing_device_reports_its_error(tmp_path):
    r = DeviceReader(str(tmp_path / "nothing"))
    r.start()
    time.sleep(0.2)
    assert not r.connected and "no such device" in r.stats()["last_error"]
    r.stop()
    r.stop()


def test_reader_over_simulated_hid_with_unplug():
    bus = SimHidBus()
    touch = SimHidTouch(PlaceholderScenario(), bus, 1000).start()
    try:
        with DeviceReader("hid://2988:0302", open_options={"hid_module": bus}) as r:
            assert wait_for(lambda: r.stats()["frames"] > 200)
            touch.unplug()
            assert wait_for(lambda: not r.connected, 2.0)
            touch.replug()
            assert wait_for(lambda: r.connected and r.stats()["reconnects"] == 1, 3.0)
    finally:
        touch.stop()


def test_reader_counters_add_up_across_reconnects(sim):
    with DeviceReader(sim.link) as r:
        assert wait_for(lambda: r.stats()["frames"] > 200)
        sim.unplug()
        assert wait_for(lambda: not r.connected)
        before = r.stats()["frames"]
        sim.replug()
        assert wait_for(lambda: r.stats()["frames"] > before + 100)
        st = r.stats()
        assert st["reconnects"] == 1 and st["connected_s"] > 0.2


