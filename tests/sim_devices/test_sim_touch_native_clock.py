"""The simulated Touch's clock in C (sim_devices/touch/native_clock.py, touch_emitter.c).

Checked against what the C code does not compute: the bytes are ``FrameSource``'s (the Python
model of the frames, itself checked against the per-tick physics in test_sim_touch_blocks.py),
read back from a real pty or pipe through the driver's ``StreamDecoder``, whose CRC-32 is zlib's.
The clock's time rules are a device's: ticks past their period skipped and counted, a click that
fell in them reported in full, bytes a reader does not take held and dropped as whole frames.
"""
import fcntl
import os
import threading
import time

import numpy as np
import pytest

from hapticalign.drivers.protocol import StreamDecoder, decode_frame, encode_frames
from hapticalign.sim_devices.physical.noise import NoiseProfile
from hapticalign.sim_devices.physical.scenario import Scenario
from hapticalign.sim_devices.timeline import Timeline, TimelineScenario
from hapticalign.sim_devices.touch import FrameSource, SimTouch, native_clock
from hapticalign.sim_devices.touch.pty_touch import BUTTONS_AT, CRC_FROM
from support.wait import until

PERIOD_NS = 1_000_000
lib = native_clock.load()
pytestmark = pytest.mark.skipif(lib is None, reason=f"no native clock: {native_clock.why_not()}")


def _frames(n: int, buttons: np.ndarray) -> list[bytes]:
    """n stream frames with the protocol's own encoder, still stylus, the given button masks."""
    rot = np.tile(np.eye(3).reshape(9), (n, 1))
    return encode_frames(np.arange(n), np.arange(n) * PERIOD_NS, np.tile([10.0, 20.0, 30.0], (n, 1)), rot,
                         buttons, np.ones(n, dtype=int))


def _clock_on_pipe(t0_ns: int, frames: list[bytes], buttons, *, pipe_bytes: int | None = None, backlog_bytes=100_000):
    """A clock writing into a pipe, its ring holding ``frames`` (ticks 0 … n − 1, then the end)."""
    r, w = os.pipe()
    os.set_blocking(w, False)
    if pipe_bytes:
        fcntl.fcntl(w, 1031, pipe_bytes)   # F_SETPIPE_SZ: as small as a pty's buffer
    clock = native_clock.NativeClock(lib, t0_ns=t0_ns, period_ns=PERIOD_NS,
                                     frame_layout=(BUTTONS_AT, CRC_FROM, len(frames[0]) - 4),
                                     backlog_bytes=backlog_bytes, first_sequence=0, write_log=True, skip_log=True)
    clock.set_fd(w)
    for k, f in enumerate(frames):
        assert clock.push(k, f, 0, int(buttons[k]), True, k)
    clock.set_end(len(frames))
    return clock, r, w


def _read_all(fd: int) -> bytes:
    os.set_blocking(fd, False)
    out = b""
    while True:
        try:
            chunk = os.read(fd, 65536)
        except BlockingIOError:
            return out
        if not chunk:
            return out
        out += chunk


def test_ticks_past_their_period_are_skipped_and_their_click_latched_into_the_next_frames():
    # the clock starts 60 ms late: ticks 0 … 59 are past, and button 1 was down in ticks 10 … 40
    n = 400
    buttons = np.zeros(n, dtype=int)
    buttons[10:41] = 1
    frames = _frames(n, buttons)
    clock, r, w = _clock_on_pipe(time.monotonic_ns() - 60 * PERIOD_NS, frames, buttons)
    try:
        clock.run()      # returns once the end tick has gone out
        st = clock.stats()
        dec = StreamDecoder()
        got = dec.feed(_read_all(r))
    finally:
        os.close(r), os.close(w), clock.close()
    assert dec.counters()["crc_failures"] == 0, dec.counters()          # the latched frames' CRCs were made again
    seqs = [f.sequence for f in got]
    assert seqs == sorted(seqs) and seqs[0] >= 60 and seqs[-1] == n - 1
    assert st["ticks_skipped"] + st["frames_written"] == n and st["ticks_skipped"] >= 60
    assert len(got) == st["frames_written"]
    down = [f.buttons & 1 for f in got]
    assert down[0] == 1                              # reported late, rather than lost
    assert sum(down) == 31                           # for as long as it was held: 31 ticks
    assert down[:31] == [1] * 31 and not any(down[31:])
    # after the latched ticks, the frames as made
    for f in got[31:35]:
        assert f == decode_frame(frames[f.sequence])


def test_a_reader_that_does_not_drain_loses_whole_frames_never_a_cut_one():
    n = 600
    buttons = np.zeros(n, dtype=int)
    frames = _frames(n, buttons)
    size = len(frames[0])
    # a 4 KB pipe nobody reads, and room for 20 frames held: the rest is dropped, oldest first
    clock, r, w = _clock_on_pipe(time.monotonic_ns() + 5 * PERIOD_NS, frames, buttons, pipe_bytes=4096,
                                 backlog_bytes=20 * size)
    try:
        runner = threading.Thread(target=clock.run)
        runner.start()
        until(lambda: clock.stats()["emitted"] >= 300, 10, "the clock passing tick 300")
        dec = StreamDecoder()
        got = []
        while runner.is_alive():               # the reader wakes: it drains what is there, then keeps up
            got += dec.feed(_read_all(r))
            time.sleep(0.002)
        got += dec.feed(_read_all(r))
        st = clock.stats()
    finally:
        os.close(r), os.close(w), clock.close()
    assert dec.counters()["crc_failures"] == 0 and dec.counters()["resyncs"] == 0, dec.counters()
    seqs = [f.sequence for f in got]
    assert seqs == sorted(set(seqs)) and seqs[-1] == n - 1
    assert st["frames_dropped"] > 0 and st["write_blocked"] > 0
    assert len(got) + st["frames_dropped"] + st["ticks_skipped"] == n, st
    for f in got[::37]:
        assert f == decode_frame(frames[f.sequence])


def _read_pty(path: str, seconds: float) -> list:
    fd = os.open(path, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK)
    dec, out, end = StreamDecoder(), [], time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            try:
                out += dec.feed(os.read(fd, 65536))
            except BlockingIOError:
                time.sleep(0.002)
    finally:
        os.close(fd)
    assert dec.counters()["crc_failures"] == 0, dec.counters()
    return out


def test_the_pty_touch_writes_the_frame_sources_bytes_tick_by_tick():
    sc = Scenario(21, noise=NoiseProfile.field())
    sim = SimTouch(sc, 1000, clock="monotonic", seed=3)
    sim.start()
    try:
        assert sim.clock_kind == "native"
        got = _read_pty(sim.pty_path, 1.5)
        st = sim.stats()
    finally:
        sim.stop()
    # the same ticks from a FrameSource of the same scenario and clock, asked for all at once
    ref = FrameSource(sc, 1000, clock_offset_ns=sim.started_ns, seed=3)
    ref.start(0)
    want = [decode_frame(c) for t in range(1, 5) for c in ref.due(t * 500 * PERIOD_NS)]   # a buffered reader's way
    assert len(got) >= 1000
    for f in got:
        assert f == want[f.sequence]
    # every tick passed was written or skipped and counted; on a quiet machine, nearly all written
    assert st["frames_written"] + st["ticks_skipped"] >= st["ticks"] - 1, st
    assert len(got) <= st["frames_written"]


def test_the_native_touch_follows_a_scene_timeline_across_its_release():
    sc = Scenario(12, noise=NoiseProfile.low())
    timeline = Timeline(sc.duration_s)
    view = TimelineScenario(sc, timeline, 0)
    sim = SimTouch(view, 1000, clock="monotonic", loop=False)
    sim.start()
    try:
        view.origin_ns = sim.started_ns
        before = _read_pty(sim.pty_path, 0.3)
        release_ns = time.monotonic_ns()
        timeline.release(release_ns)
        after = _read_pty(sim.pty_path, 1.0)
    finally:
        sim.stop()
    assert len({f.position_mm for f in before}) == 1      # held at scenario time 0
    k_release = (release_ns - sim.started_ns) / PERIOD_NS
    late = [f for f in after if f.sequence > k_release + 50]   # made after the release was seen
    assert len(late) > 500
    for f in late[::50]:
        t = (f.device_time_ns - release_ns) / 1e9
        want = sc.reported_stylus_pose(t).translation * 1000
        np.testing.assert_allclose(f.position_mm, want, atol=0.05)
