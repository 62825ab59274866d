"""Capture at a button press from synthetic streams: alignment with the hand lag, window median, rejections."""
import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import Press, StylusState
from hapticalign.daemon.core.capture import Capturer, PressTrigger
from hapticalign.daemon.wire.config import CaptureConfig, XrConfig
from hapticalign.daemon.wire.payloads import WorldSample
from hapticalign.daemon.core.streams import SampleBuffer
from hapticalign.drivers.history import StylusHistory

MS = 1_000_000
T = 10_000 * MS            # press time (host ns)
SRC_OFF = 123_456 * MS     # XR clock = host - SRC_OFF


def make(*, hand=lambda t: np.array([0.3, 0.0, 0.0]), tracked=lambda t: True, stylus_v=0.0, hand_gap=None,
         stop_at=None, lag_ms=40.0, align="centred"):
    """Streams around the press on both sides, read with ``align`` (these tests are about "centred")."""
    xr = XrConfig(hand_lag_ms=lag_ms)
    cap = CaptureConfig(align=align)
    f, h, s = SampleBuffer("f"), SampleBuffer("h"), StylusHistory()
    for k in range(-1000, 1000):               # stylus 1 kHz around T, moving at stylus_v m/s along x
        t = T + k * MS
        s.add(StylusState(device_time_ns=t + 5, host_time_ns=t, position=np.array([stylus_v * k * 1e-3, 0.05, 0.0]),
                          orientation=Rotation.from_euler("z", 20, degrees=True)))
    for k in range(-30, 30):                   # fingertip 30 Hz, HMD 60 Hz, arriving 2 ms after capture
        t = T + int(k * 1e9 / 30)
        if stop_at is not None and t > stop_at:
            break
        if hand_gap and hand_gap[0] <= t <= hand_gap[1]:
            continue
        shown = t - int(lag_ms * MS)          # the sample stamped t shows the hand at t - lag
        f.add(WorldSample(t - SRC_OFF, t + 2 * MS, hand(shown), None, tracked=tracked(shown), confidence=0.9))
    for k in range(-60, 60):
        t = T + int(k * 1e9 / 60)
        h.add(WorldSample(t - SRC_OFF, t + 2 * MS, np.array([0.0, 0.0, 0.1]), Rotation.identity()))
    return Capturer(cap, xr, fingertip=f, hmd=h, stylus=s)


def trigger(c):
    return PressTrigger(T, T + 5, c.stylus.state_at(T))


def test_accepted_press_uses_lag_and_median():
    # The hand rests at A only while it presses (±60 ms of T, in the hand's own time) and is at B
    # otherwise; the tracker's samples show it 200 ms late. With the lag applied the window sees A.
    A, B = np.array([0.3, 0.0, 0.0]), np.array([0.3, 0.2, 0.0])
    hand = lambda t: A if abs(t - T) <= 60 * MS else B
    c = make(hand=hand, lag_ms=200.0)
    trig = trigger(c)
    assert c.ready(trig, T)      # every window already has a later sample
    r = c.capture(trig, [])
    assert r.accepted, r.detail
    assert np.allclose(r.press.fingertip_position, A)
    assert np.allclose(r.press.hmd_position, [0.0, 0.0, 0.1])
    assert np.allclose(r.press.pen_position, [0.0, 0.05, 0.0])
    assert r.press.host_time_ns == T and r.press.device_time_ns == T + 5
    assert r.info["fingertip_samples"] >= 2 and r.info["fingertip_target_ns"] == T + 200 * MS
    # the same streams read without the lag give the hand before the press
    c0 = make(hand=hand, lag_ms=200.0)
    c0.xr = XrConfig(hand_lag_ms=0.0)
    assert np.allclose(c0.capture(trigger(c0), []).press.fingertip_position, B)


def test_one_outlier_in_window_is_voted_down_by_the_median():
    c = make(hand=lambda t: np.array([0.3, 0.0, 0.0]) + (np.array([0, 0, 0.2]) if abs(t - T) < 15 * MS else 0))
    r = c.capture(trigger(c), [])
    assert r.accepted and np.allclose(r.press.fingertip_position, [0.3, 0, 0])


def test_untracked_hand_rejected():
    c = make(tracked=lambda t: abs(t - T) > 300 * MS)
    r = c.capture(trigger(c), [])
    assert not r.accepted and r.reason == "hand_untracked" and "tracked" in r.detail


def test_stale_when_the_stream_stopped():
    c = make(stop_at=T - 400 * MS)
    trig = trigger(c)
    assert not c.ready(trig, T + 100 * MS)            # still waiting for samples after the window
    assert c.ready(trig, c.deadline_ns(trig))          # but not forever
    r = c.capture(trig, [])
    assert not r.accepted and r.reason == "stale" and "ms from the press" in r.detail


def test_stale_when_no_stream_at_all():
    c = make()
    c.fingertip = SampleBuffer("empty")
    r = c.capture(trigger(c), [])
    assert r.reason == "stale" and "no fingertip samples" in r.detail


def test_gap_shorter_than_stale_uses_nearest_sample():
    c = make(hand_gap=(T - 20 * MS, T + 100 * MS))
    r = c.capture(trigger(c), [])
    assert r.accepted and r.info["fingertip_samples"] == 1


def test_moving_stylus_rejected():
    c = make(stylus_v=0.2)
    r = c.capture(trigger(c), [])
    assert not r.accepted and r.reason == "moving" and "20.0 cm/s" in r.detail
    assert make(stylus_v=0.01).capture(trigger(make(stylus_v=0.01)), []).accepted


def test_too_close_to_an_accepted_press():
    c = make()
    near = Press(hmd_position=np.zeros(3), fingertip_position=np.array([0.3, 0.02, 0.0]),
                 pen_position=np.zeros(3), pen_orientation=Rotation.identity())
    far = Press(hmd_position=np.zeros(3), fingertip_position=np.array([0.3, 0.05, 0.0]),
                pen_position=np.zeros(3), pen_orientation=Rotation.identity())
    r = c.capture(trigger(c), [far, near])
    assert not r.accepted and r.reason == "too_close" and "press 2" in r.detail
    assert c.capture(trigger(c), [far]).accepted
    assert r.to_json()["reason"] == "too_close"


def _stylus_until(end_ns):
    s = StylusHistory()
    for k in range(-1000, 1000):
        t = T + k * MS
        if t > end_ns:
            break
        s.add(StylusState(device_time_ns=t + 5, host_time_ns=t, position=np.array([0.0, 0.05, 0.0]),
                          orientation=Rotation.from_euler("z", 20, degrees=True)))
    return s


def test_a_window_is_complete_without_the_sample_after_it_when_the_next_cannot_fall_inside():
    # Fingertip at 30 Hz, aligned times T + 2 ms + k·33.3 ms; window end T + 90 ms (lag 40 + half of 100).
    # The last sample inside is at T + 68.7 ms; the next, due 33 ms later, falls past the end, so the
    # capture need not wait for it (it would arrive ~T + 104 ms, after the stylus window's end).
    c = make(stop_at=T + 70 * MS)
    trig = trigger(c)
    assert c.ready(trig, T + 101 * MS)
    assert len(c.fingertip.window(T - 10 * MS, T + 90 * MS)) == 3
    # ... but the stylus window (±100 ms) still has to be complete.
    c.stylus = _stylus_until(T + 99 * MS)
    assert not c.ready(trig, T + 101 * MS)
    c.stylus = _stylus_until(T + 100 * MS)
    assert c.ready(trig, T + 101 * MS)


def test_a_window_whose_next_sample_may_still_fall_inside_waits_for_it():
    # Lag 60 ms: window end T + 110 ms. Newest at T + 68.7 ms: the next (T + 102 ms) lands inside: wait.
    c = make(stop_at=T + 70 * MS, lag_ms=60.0)
    trig = trigger(c)
    assert not c.ready(trig, T + 150 * MS)
    # With the T + 102 ms sample in, the one after (T + 135 ms) falls outside: complete.
    c = make(stop_at=T + 103 * MS, lag_ms=60.0)
    assert c.ready(trigger(c), T + 150 * MS)
    # A stream with too few samples to know its period waits for one past the end.
    few = SampleBuffer("few")
    for k in (2,):
        t = T + int(k * 1e9 / 30)
        few.add(WorldSample(t - SRC_OFF, t + 2 * MS, np.array([0.3, 0.0, 0.0]), None, tracked=True, confidence=0.9))
    c.fingertip = few
    assert not c.ready(trigger(c), T + 150 * MS)


# ---------------------------------------------------------------- capture.align = "before"

def make_before(*, hand=lambda t: np.array([0.3, 0.0, 0.0]), stylus_x=lambda t: 0.0, f_last=T - 1 * MS,
                h_last=T - 1 * MS, stylus_end=T, lag_ms=40.0, **cap):
    """Streams that end at the press: the newest fingertip (30 Hz) and HMD (60 Hz) samples lie at the
    host-aligned times ``f_last`` / ``h_last``, the stylus (1 kHz, x = stylus_x(t)) at ``stylus_end``."""
    xr = XrConfig(hand_lag_ms=lag_ms)
    f, h, s = SampleBuffer("f"), SampleBuffer("h"), StylusHistory()
    for k in range(-1000, 1000):
        t = T + k * MS
        if t > stylus_end:
            break
        s.add(StylusState(device_time_ns=t + 5, host_time_ns=t, position=np.array([stylus_x(t), 0.05, 0.0]),
                          orientation=Rotation.from_euler("z", 20, degrees=True)))
    for k in range(30, -1, -1):               # aligned time = stamp + 2 ms (the fastest arrival's delay)
        t = f_last - int(k * 1e9 / 30) - 2 * MS
        f.add(WorldSample(t - SRC_OFF, t + 2 * MS, hand(t + 2 * MS - int(lag_ms * MS)), None, tracked=True, confidence=0.9))
    for k in range(60, -1, -1):
        t = h_last - int(k * 1e9 / 60) - 2 * MS
        h.add(WorldSample(t - SRC_OFF, t + 2 * MS, np.array([0.0, 0.0, 0.1]), Rotation.identity()))
    return Capturer(CaptureConfig(align="before", **cap), xr, fingertip=f, hmd=h, stylus=s)


def test_before_needs_nothing_after_the_press_and_takes_the_median_before_it():
    # The hand rests at A, with a little noise per sample, during everything the samples stamped in
    # [T - 100 ms, T] show ([T - 140, T - 40] ms in the hand's own time), and is at B otherwise.
    A, B = np.array([0.3, 0.0, 0.0]), np.array([0.3, 0.2, 0.0])
    rng = np.random.default_rng(3)
    noise = {}

    def hand(t):
        return (A if T - 140 * MS <= t <= T - 40 * MS else B) + noise.setdefault(t, rng.normal(0.0, 1e-3, 3))

    c = make_before(hand=hand)
    assert c.fingertip.newest_host_ns() <= T and c.hmd.newest_host_ns() <= T and c.stylus.newest_host_ns() == T
    trig = trigger(c)
    assert c.ready(trig, T)
    assert c.stylus_due_ns(trig) == T and c.deadline_ns(trig) == T + 1000 * MS
    r = c.capture(trig, [])
    assert r.accepted, r.detail
    inside = c.fingertip.window(T - 100 * MS, T)
    assert len(inside) == 3 and r.info["fingertip_samples"] == 3
    assert np.allclose(r.press.fingertip_position, np.median([s.position for s in inside], axis=0))
    assert np.linalg.norm(r.press.fingertip_position - A) < 5e-3
    assert np.allclose(r.press.hmd_position, [0.0, 0.0, 0.1])
    assert r.info["align"] == "before"
    assert r.info["fingertip_target_ns"] == r.info["hmd_target_ns"] == T - 50 * MS
    # "centred" on the same streams still waits for samples after the press
    c.cfg.align = "centred"
    assert not c.ready(trig, T) and c.capture(trig, []).info["align"] == "centred"


def test_before_rejects_motion_over_what_the_samples_show_but_not_after_the_press():
    def moving_in(a_ms, b_ms):                   # 20 cm/s between T + a and T + b, still elsewhere
        return lambda t: 0.2 * (min(max(t, T + a_ms * MS), T + b_ms * MS) - (T + a_ms * MS)) / 1e9

    def capture(**kw):
        c = make_before(**kw)
        return c.capture(trigger(c), [])

    r = capture(stylus_x=moving_in(-130, -100))
    assert not r.accepted and r.reason == "moving" and "20.0 cm/s" in r.detail
    # still over [T - 140 ms, T]: motion before that interval or after the press does not reject
    assert capture(stylus_x=moving_in(-300, -160)).accepted
    r = capture(stylus_x=moving_in(1, 200), stylus_end=T + 300 * MS)
    assert r.accepted and r.info["max_speed_m_s"] < 0.01
    # a speed window longer than hand_lag + window reaches further back
    r = capture(stylus_x=moving_in(-300, -160), speed_window_ms=300.0)
    assert not r.accepted and r.reason == "moving"


def test_before_waits_for_the_fingertip_to_reach_the_press_but_not_past_the_max_wait():
    c = make_before(f_last=T - 60 * MS)
    trig = trigger(c)
    assert not c.ready(trig, T + 10 * MS)
    assert not c.ready(trig, T + 999 * MS)
    assert c.ready(trig, T + 1000 * MS) and c.ready(trig, c.deadline_ns(trig))
    # the HMD and the stylus hold it up the same way
    for kw in ({"h_last": T - 30 * MS}, {"stylus_end": T - 1 * MS}):
        c = make_before(**kw)
        assert not c.ready(trigger(c), T + 10 * MS)


def test_before_stale_rule_measures_from_the_window_centre():
    # No fingertip sample in [T - 100 ms, T]: the newest, at T - 101 ms, is 51 ms from the centre.
    c = make_before(f_last=T - 101 * MS)
    r = c.capture(trigger(c), [])
    assert r.accepted and r.info["fingertip_samples"] == 1
    c = make_before(f_last=T - 201 * MS)     # 151 ms from the centre: past stale_ms
    r = c.capture(trigger(c), [])
    assert not r.accepted and r.reason == "stale" and "151 ms" in r.detail


# ---------------------------------------------------------------- a hand drifting through the press
# The finger holds the stylus, so hand and stylus drift together: stylus x = v·(t - T) (m, host s),
# fingertip x = 0.3 m + v·(t - T). The true fingertip - stylus offset is (0.3, -0.05, 0) m whatever
# the drift; a capture that pairs the fingertip with the stylus from another instant is off by v × that
# instant's distance. Numbers below are worked by hand from make_before's streams: fingertip samples
# at host-aligned times T - 1, T - 34.333, T - 67.667 ms (30 Hz, all in [T - 100 ms, T]); the median
# is the middle one; the stylus is sampled every 1 ms and state_at takes the newest at or before.
TRUE_OFFSET = np.array([0.3, -0.05, 0.0])


def drifting(v_m_s, tracker_lag_ms, cfg_lag_ms=None):
    c = make_before(hand=lambda t: np.array([0.3 + v_m_s * (t - T) / 1e9, 0.0, 0.0]),
                    stylus_x=lambda t: v_m_s * (t - T) / 1e9, lag_ms=tracker_lag_ms)
    c.xr = XrConfig() if cfg_lag_ms is None else XrConfig(hand_lag_ms=cfg_lag_ms)
    r = c.capture(trigger(c), [])
    assert r.accepted, r.detail
    return r


def test_before_pairs_the_fingertip_with_the_stylus_when_the_samples_show_it():
    # v = 2 cm/s, tracker and setting 40 ms. The middle sample, aligned T - 34.333 ms, shows the hand
    # at T - 74.333 ms: x = 0.3 - 0.02 × 0.074333 = 0.2985133 m. The stylus at that instant: state_at
    # (T - 74.333 ms) = the state at T - 75 ms, x = -0.02 × 0.075 = -0.0015 m.
    r = drifting(0.02, 40.0, 40.0)
    np.testing.assert_allclose(r.press.fingertip_position, [0.29851333, 0.0, 0.0], atol=1e-8)
    np.testing.assert_allclose(r.press.pen_position, [-0.0015, 0.05, 0.0], atol=1e-12)
    # fingertip - stylus = (0.3000133, -0.05, 0): the true offset but for 0.67 ms of the 1 kHz stylus
    # (13 µm). Paired with the button event's stylus at T it would be 1.49 mm short.
    pair = r.press.fingertip_position - r.press.pen_position
    assert np.linalg.norm(pair - TRUE_OFFSET) < 2e-5
    assert r.press.host_time_ns == T and r.press.device_time_ns == T + 5     # still the press's times


def test_before_with_a_wrong_hand_lag_pairs_the_stylus_from_the_wrong_instant():
    # The same 40 ms tracker read with hand_lag_ms = 0: the stylus at T - 34.333 ms -> state at
    # T - 35 ms, x = -0.0007 m; fingertip - stylus x = 0.2985133 + 0.0007 = 0.2992133: 0.79 mm short.
    r = drifting(0.02, 40.0, 0.0)
    np.testing.assert_allclose(r.press.pen_position, [-0.0007, 0.05, 0.0], atol=1e-12)
    pair = r.press.fingertip_position - r.press.pen_position
    np.testing.assert_allclose(pair, [0.29921333, -0.05, 0.0], atol=1e-8)


def test_the_default_hand_lag_is_a_real_trackers():
    """Physics for the default: Quest 2 hand tracking is 38-45 ms late (Abdlkarim et al. 2023,
    shared/research/physical-facts.md). A tracker in the middle of that range (41.5 ms), hand and
    stylus drifting 4 cm/s (under the 5 cm/s "moving" limit), read with the default configuration
    (align = before, the default hand_lag_ms).

    The middle fingertip sample (aligned T - 34.333 ms) shows the hand at T - 75.833 ms:
    x = 0.3 - 0.04 × 0.075833 = 0.2969667 m, whatever the setting. The stylus paired with it is the
    one at T - 34.333 ms - hand_lag_ms. A setting off the tracker by d ms leaves the pair 0.04 mm per
    ms off, so within the published range (±3.5 ms of its middle, 0.14 mm) plus 1 ms of stylus
    sampling the pair must be within 0.18 mm of the true offset. A default of 0 would be 1.66 mm off."""
    r = drifting(0.04, 41.5)
    np.testing.assert_allclose(r.press.fingertip_position, [0.29696667, 0.0, 0.0], atol=1e-8)
    pair = r.press.fingertip_position - r.press.pen_position
    assert abs(pair[0] - TRUE_OFFSET[0]) < 1.8e-4, f"pair {pair} m, true {TRUE_OFFSET} m: hand_lag_ms {XrConfig().hand_lag_ms}"


def test_centred_with_the_default_hand_lag_captures_the_hand_at_the_press():
    """The same 41.5 ms tracker and 4 cm/s drift read with align = centred (make's streams: a sample
    aligned at a shows the hand at a - 2 ms - lag). With the default 40 ms the window is host
    [T - 10, T + 90] ms: samples aligned T + 2, T + 35.333, T + 68.667 ms; the middle one shows the
    hand at T + 35.333 - 2 - 41.5 = T - 8.167 ms, x = 0.3 - 0.04 × 0.008167 = 0.2996733 m (the 30 Hz
    phase leaves 8 ms). With hand_lag_ms = 0 the window [T - 50, T + 50] takes T - 31.333, T + 2,
    T + 35.333 ms: the hand at T - 41.5 ms, x = 0.29834 m, 1.66 mm behind the press."""
    v = 0.04
    hand = lambda t: np.array([0.3 + v * (t - T) / 1e9, 0.0, 0.0])     # noqa: E731
    c = make(hand=hand, lag_ms=41.5)
    c.xr = XrConfig()
    r = c.capture(trigger(c), [])
    assert r.accepted, r.detail
    np.testing.assert_allclose(r.press.fingertip_position, [0.29967333, 0.0, 0.0], atol=1e-8)
    c.xr = XrConfig(hand_lag_ms=0.0)
    np.testing.assert_allclose(c.capture(trigger(c), []).press.fingertip_position, [0.29834, 0.0, 0.0], atol=1e-8)


def test_before_keeps_the_press_state_when_the_stylus_stream_has_a_gap_there():
    # The same 2 cm/s drift, but no stylus frames in (T - 300 ms, T - 20 ms): the newest state at
    # or before T - 74.333 ms is the one at T - 301 ms, 226.7 ms from that instant, further than the
    # press (74.3 ms). The press's own state stays: x = 0 at T, as without the pairing.
    c = make_before(hand=lambda t: np.array([0.3 + 0.02 * (t - T) / 1e9, 0.0, 0.0]),
                    stylus_x=lambda t: 0.02 * (t - T) / 1e9)
    gappy = StylusHistory()
    for k in range(-1000, 1):
        if -300 < k < -20:
            continue
        t = T + k * MS
        gappy.add(StylusState(device_time_ns=t + 5, host_time_ns=t, position=np.array([0.02 * k * 1e-3, 0.05, 0.0]),
                              orientation=Rotation.from_euler("z", 20, degrees=True)))
    c.stylus = gappy
    r = c.capture(trigger(c), [])
    assert r.accepted, r.detail
    np.testing.assert_allclose(r.press.pen_position, [0.0, 0.05, 0.0], atol=1e-12)
