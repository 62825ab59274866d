"""The simulated Touch keeps hardware's time at hardware's cost (sim_devices/touch/source.py).

Two promises, each checked against something the block code does not compute:
- the physics is unchanged: every tick's bytes, made a block at a time, decode to what the
  scenario's scalar methods give at that tick (the per-tick path the simulator used before),
  encoded by the protocol's own ``encode_frame``, to float32 precision;
- time is a device's: a stalled emitter skips the ticks it could not send within their period
  and never bursts; a click it skipped over is still reported for as long as it was held.
"""
import os
import select
import signal
import subprocess
import sys
import time
import tty

import numpy as np
import pytest

from hapticalign.drivers.protocol import (STATUS_CALIBRATED, STATUS_INKWELL, StreamDecoder, decode_frame,
                                          decode_hid_report, encode_frame, frame_from_pose)
from hapticalign.sim_devices.physical.noise import NoiseProfile
from hapticalign.sim_devices.physical.scenario import Scenario
from hapticalign.sim_devices.timeline import Timeline, TimelineScenario
from hapticalign.sim_devices.touch import FrameSource

PERIOD_NS = 1_000_000


def _all_due(src, until_tick: int) -> list[bytes]:
    """Every tick up to ``until_tick``, asked for half a second at a time (as a reader of a
    buffered port would, within the source's catch-up limit)."""
    out = []
    for k in range(src.k + 499, until_tick + 499, 500):
        out += src.due(min(k, until_tick) * PERIOD_NS)
    return out


def _per_tick_reference(scenario, t_s: float, k: int, home) -> bytes:
    """Tick k the way a per-tick simulator makes it: the scenario's scalar methods, one Frame."""
    pose = scenario.reported_stylus_pose(t_s)
    status = STATUS_CALIBRATED | (STATUS_INKWELL if np.linalg.norm(pose.translation - home) < 0.01 else 0)
    return encode_frame(frame_from_pose(k, k * PERIOD_NS, pose, int(scenario.buttons(t_s)), status, scenario.joints(t_s)))


def _assert_same_frame(got: bytes, want: bytes) -> None:
    a, b = decode_frame(got), decode_frame(want)
    assert (a.sequence, a.device_time_ns, a.buttons, a.status) == (b.sequence, b.device_time_ns, b.buttons, b.status)
    # float32 on the wire: the batched and scalar float64 values may round to neighbouring floats
    np.testing.assert_allclose(a.position_mm, b.position_mm, rtol=0, atol=1e-4)
    np.testing.assert_allclose(a.rotation_cm, b.rotation_cm, rtol=0, atol=1e-6)
    np.testing.assert_allclose(a.joints_rad + a.gimbal_rad, b.joints_rad + b.gimbal_rad, rtol=0, atol=1e-6)


@pytest.mark.parametrize("profile", ["field", "low"])
def test_block_sampling_is_the_per_tick_physics(profile):
    """Every tick of a whole scripted calibration (presses, clicks with contact bounce, the field
    profile's gimbal gain errors), block by block against tick by tick."""
    sc = Scenario(11, noise=NoiseProfile.named(profile))
    assert profile == "low" or (np.any(sc.session_noise.gimbal_gain) and sc._bounces)
    src = FrameSource(sc, 1000, loop=False)
    src.start(0)
    chunks = _all_due(src, int(sc.duration_s * 1000) + 1)
    assert len(chunks) == int(sc.duration_s * 1000) + 1
    buttons_seen = 0
    for k in range(0, len(chunks), 7):   # every 7th tick: all phases of every block
        want = _per_tick_reference(sc, k / 1000, k, src.home)
        _assert_same_frame(chunks[k], want)
        buttons_seen |= decode_frame(chunks[k]).buttons
    assert buttons_seen == 3   # the presses and the end tap are in what was compared
    # every bounce toggle is where the scalar model puts it: compare all ticks' buttons
    all_buttons = [decode_frame(c).buttons for c in chunks]
    assert all_buttons == [sc.buttons(k / 1000) for k in range(len(chunks))]


def test_a_scene_timeline_is_followed_across_its_release():
    """Ticks sampled ahead before the release are redone: after it the Touch follows the script."""
    sc = Scenario(12, noise=NoiseProfile.low())
    timeline = Timeline(sc.duration_s)
    view = TimelineScenario(sc, timeline, 0)
    src = FrameSource(view, 1000, loop=False)
    src.start(0)
    frozen = [decode_frame(c) for c in src.due(50 * PERIOD_NS)]
    assert len({f.position_mm for f in frozen}) == 1      # held at scenario time 0
    timeline.release(51 * PERIOD_NS)
    after = _all_due(src, 2999)
    for k in (100, 1000, 2999):
        t = (k - 51) / 1000
        want = decode_frame(encode_frame(frame_from_pose(0, 0, sc.reported_stylus_pose(t))))
        np.testing.assert_allclose(decode_frame(after[k - 51]).position_mm, want.position_mm, atol=1e-4)


def test_a_late_emitter_skips_what_it_could_not_send_and_never_bursts():
    sc = Scenario(13, noise=NoiseProfile.low())
    src = FrameSource(sc, 1000, skip_late=True)
    src.start(0)
    assert len(src.due(0)) == 1
    # starved for 80 ms: only the newest tick goes out, the 79 before it are counted, not sent
    out = src.due(80 * PERIOD_NS + 300_000)
    assert [decode_frame(c).sequence for c in out] == [80]
    assert src.ticks_skipped == 79
    assert src.due(80 * PERIOD_NS + 900_000) == []        # nothing more until tick 81 is due
    assert [decode_frame(c).sequence for c in src.due(81 * PERIOD_NS)] == [81]


def test_a_click_that_fell_in_skipped_ticks_is_reported_in_full():
    sc = Scenario(8, noise=NoiseProfile.low())
    src = FrameSource(sc, 1000, skip_late=True, loop=False)
    src.start(0)
    k_press = int(np.ceil(sc.press_times_s[0] * 1000))
    hold_ticks = int(round(sc.button_hold_s * 1000))
    before, after = k_press - 50, k_press + hold_ticks + 200  # the whole click between two sent ticks
    assert decode_frame(src.due(before * PERIOD_NS)[-1]).buttons & 1 == 0
    down = []
    for k in range(after, after + hold_ticks + 20):
        (chunk,) = src.due(k * PERIOD_NS)
        down.append(decode_frame(chunk).buttons & 1)
    assert down[0] == 1                                    # reported late, rather than lost
    assert sum(down) == pytest.approx(hold_ticks, abs=1)   # for as long as it was held
    assert down[-1] == 0


def test_hid_reports_come_from_the_same_blocks():
    sc = Scenario(14, noise=NoiseProfile.low())
    src = FrameSource(sc, 1000, hid=True)
    src.start(0)
    reports = src.due(600 * PERIOD_NS)
    assert len(reports) == 601 and all(len(r) == 96 for r in reports)
    for k in (0, 255, 256, 600):
        got = decode_hid_report(reports[k])
        want = decode_frame(_per_tick_reference(sc, k / 1000, k, src.home))
        assert got.sequence == k
        np.testing.assert_allclose(got.position_mm, want.position_mm, atol=1e-4)


def _cpu_s(pid: int) -> float:
    f = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.timeout(60)
@pytest.mark.parametrize("clock", ["native", "python"])
def test_a_stopped_touch_process_resumes_on_the_tick_grid_without_a_burst(tmp_path, clock):
    """`hapticalign sim touch` stopped (SIGSTOP) for 300 ms, as a starved host would stop it: once
    it runs again the reader sees a gap of about 300 sequence numbers and then at most one frame a
    millisecond, never the backlog (a burst would be ~300 frames at once). Both clocks: the C one
    (native_clock) and the Python one it stands in for where there is no compiler."""
    link = tmp_path / "touch"
    p = subprocess.Popen([sys.executable, "-m", "hapticalign", "sim", "touch", "--pty", "--link", str(link),
                          "--seconds", "20"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         env={**os.environ, "HAPTICALIGN_SIM_CLOCK": clock})
    try:
        end = time.monotonic() + 15
        while not link.exists():
            assert time.monotonic() < end, "sim touch made no pty link in 15 s"
            time.sleep(0.02)
        fd = os.open(os.path.realpath(link), os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(fd)
        dec = StreamDecoder()
        arrivals = []   # (host ns, sequence)

        def read_for(seconds):
            stop = time.monotonic() + seconds
            while time.monotonic() < stop:
                if select.select([fd], [], [], 0.01)[0]:
                    now = time.monotonic_ns()
                    try:
                        data = os.read(fd, 65536)
                    except OSError:
                        continue
                    arrivals.extend((now, f.sequence) for f in dec.feed(data))

        read_for(1.0)
        n_before = len(arrivals)
        os.kill(p.pid, signal.SIGSTOP)
        time.sleep(0.3)
        t_cont = time.monotonic_ns()
        os.kill(p.pid, signal.SIGCONT)
        read_for(1.0)
        seqs = np.array([s for _, s in arrivals])
        jumps = np.diff(seqs[n_before - 1:])
        assert jumps.max() >= 250, "the stop left no gap: the emitter replayed its backlog"
        resume = n_before + int(np.argmax(jumps))    # the first frame after the gap
        t = np.array([a for a, _ in arrivals[resume:]])
        # A 1 kHz device can have sent at most one frame a millisecond since it resumed: the k-th
        # frame after the gap cannot arrive before k ms after SIGCONT (a few ticks of slack for
        # the grid's phase). A late reader only makes frames arrive later, never sooner, so this
        # holds on a busy machine; a replayed backlog (~300 frames at once) breaks it at once.
        k = np.arange(1, len(t) + 1)
        earliest_ms = (t - t_cont) / 1e6
        worst = int(np.argmax(k - earliest_ms))
        assert k[worst] <= earliest_ms[worst] + 10, (
            f"a burst after the stall: {k[worst]} frames within {earliest_ms[worst]:.1f} ms of resuming")
        assert len(t) >= 500, f"only {len(t)} frames in the second after resuming"
    finally:
        p.send_signal(signal.SIGCONT)
        p.terminate()
        p.wait(10)
