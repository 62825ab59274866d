"""The device reader in a process of its own (drivers/reader_process.py), against a simulated Touch
in another process on a real pty.

The physical fact checked: the Touch numbers its frames +1 per servo tick (docs/protocol.md), so
every frame it wrote while the host was busy must still arrive, in order. The simulated Touch, on
the same 2 cores, may itself skip a tick it could not write in time (a hardware Touch would not):
it logs every tick it skipped, and the reader must have received every other frame.
The host is made busy the way a flood or an estimate makes it busy: one thread holds the
interpreter lock for a whole second (a C loop that never lets it go). A reader thread of the host
process cannot read the port then; the pty fills within ~50 ms of 1 kHz frames and the Touch
drops what does not fit — the same test shows that, so it can fail.
"""
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from hapticalign.core import StylusState
from hapticalign.drivers import ButtonEvent, ConnectionEvent, DeviceReader
from hapticalign.drivers.reader_process import ProcessReader
from support.drivers import Collect, wait_for


class Touch:
    """``hapticalign sim touch`` on a pty at ``link``, logging every frame it writes."""

    def __init__(self, tmp_path):
        self.link, self.log = str(tmp_path / "touch"), tmp_path / "skips.npy"
        self.proc = subprocess.Popen([sys.executable, "-m", "hapticalign", "sim", "touch", "--pty", "--link", self.link,
                                      "--seed", "2", "--seconds", "40", "--skip-log", str(self.log)],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        path = self.proc.stdout.readline().strip()
        assert path.startswith("/dev/pts/"), self.proc.stderr.read()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            self.proc.wait(timeout=10)

    def skipped(self) -> set[int]:
        """The sequence numbers of the ticks it skipped for lack of CPU (stops it)."""
        self.stop()
        return {int(first) + i for first, n in np.load(self.log) for i in range(int(n))}


@pytest.fixture
def touch(tmp_path):
    t = Touch(tmp_path)
    yield t
    t.stop()


def _hog_the_interpreter(seconds: float) -> None:
    """Hold the interpreter lock for about ``seconds``: sum() over a range is one C loop that never
    checks for a thread switch."""
    n = 30_000_000
    t0 = time.perf_counter()
    sum(range(n))
    per = (time.perf_counter() - t0) / n
    sum(range(int(seconds / per)))


def _lost(states, skipped: set[int]) -> int:
    """Frames of the Touch between the first and the last received that never arrived, less the
    ticks the Touch itself skipped."""
    seq = [s.sequence for s in states]
    assert seq == sorted(seq), "frames out of order"
    return len(set(range(seq[0], seq[-1] + 1)) - set(seq) - skipped)


def _run(reader, hog_s: float) -> tuple[list, Collect]:
    reader.nice = -10   # as the daemon asks (where allowed): both readers ahead of the machine's other load
    c = Collect()
    reader.add_listener(c)
    with reader:
        assert wait_for(lambda: len(c.of(StylusState)) > 500, 20.0), "no frames"
        before = len(c.of(StylusState))
        hog = threading.Thread(target=_hog_the_interpreter, args=(hog_s,))
        hog.start()
        hog.join()
        assert wait_for(lambda: len(c.of(StylusState)) > before + 1500, 10.0)
    states = c.of(StylusState)
    return states[before - 50:], c


def test_frames_written_while_the_host_holds_the_interpreter_all_arrive(touch):
    states, c = _run(ProcessReader(touch.link, debounce_ms=10.0, reconnect_backoff=(0.1, 2.0), open_options={}), 1.0)
    assert _lost(states, touch.skipped()) == 0, "frames lost while the host was busy"
    # every state is T_D_P in metres inside the Touch's reach, a unit rotation, both clocks
    s = states[-1]
    assert all(abs(v) < 0.5 for v in s.position) and abs(float(sum(q * q for q in s.orientation.as_quat())) - 1) < 1e-9
    assert s.host_time_ns > 0 and s.device_time_ns != 0
    conns = [e for e in c.events if isinstance(e, ConnectionEvent)]
    assert conns[0].connected and conns[-1].connected is False   # opened, then stopped


def test_a_reader_thread_of_the_busy_host_loses_them(touch):
    states, _ = _run(DeviceReader(touch.link, ring_seconds=0), 1.0)
    assert _lost(states, touch.skipped()) > 100, "the busy host lost nothing: the test would not tell the process reader's worth"


def test_button_events_come_through_with_their_first_sample(touch):
    c = Collect()
    r = ProcessReader(touch.link, debounce_ms=10.0, reconnect_backoff=(0.1, 2.0), open_options={})
    r.report_edges = True
    r.add_listener(c)
    with r:
        assert wait_for(lambda: any(isinstance(e, ButtonEvent) for e in c.events), 30.0), "no button event in 30 s"
        st = r.stats()
    ev = next(e for e in c.events if isinstance(e, ButtonEvent))
    assert ev.state.device_time_ns == ev.device_time_ns and ev.state.buttons & (1 << (ev.button - 1))
    assert st["frames"] > 0 and st["crc_failures"] == 0 and r.frame_age_s() is None   # closed after the stop


# ----------------------------------------------------------------------------- the pipe's hand-over

def _records_in(fd) -> list[tuple[bytes, bytes]]:
    """Every whole record readable now from the pipe (non-blocking), as (type byte, body)."""
    import os
    from hapticalign.drivers.reader_process import _HEAD
    data = b""
    while True:
        try:
            chunk = os.read(fd, 1 << 16)
        except BlockingIOError:
            break
        data += chunk
    out, i = [], 0
    while i < len(data):
        kind, n = _HEAD.unpack_from(data, i)
        out.append((kind, data[i + _HEAD.size:i + _HEAD.size + n]))
        i += _HEAD.size + n
    return out


@pytest.fixture
def pipe():
    import os
    r, w = os.pipe()
    os.set_blocking(r, False)
    yield r, w
    os.close(r)
    os.close(w)


def test_states_are_handed_over_in_batches_none_held_past_the_hold(pipe):
    """A 1 kHz device read at every tick: the host is woken a few times per hold, not per state, and
    no state is held longer than the hold (4 ms), nor lost, nor reordered."""
    from hapticalign.drivers.reader_process import _PipeWriter
    r, w = pipe
    writer = _PipeWriter(w)
    hold = 4_000_000
    assert writer.HOLD_NS == hold
    period = 1_000_000
    arrived, writes = {}, 0
    for k in range(1000):
        t = 10_000_000_000 + k * period
        writer.state(k.to_bytes(4, "little"), t)
        got = _records_in(r)
        writes += bool(got)
        for kind, body in got:
            assert kind == b"S"
            arrived[int.from_bytes(body, "little")] = t
    waits = [arrived[k] - (10_000_000_000 + k * period) for k in sorted(arrived)]
    assert max(waits) <= hold
    # the device falls silent: what is held goes once the oldest has waited the hold
    writer.flush_stale(t + hold)
    for _, body in _records_in(r):
        arrived[int.from_bytes(body, "little")] = t + hold
    assert sorted(arrived) == list(range(1000)), "every state arrives once"

    # one write per hold's worth of states (5 states: the first of a batch waits the whole hold)
    assert 1000 / 5 - 2 <= writes <= 1000 / 5 + 2


def test_an_edge_goes_at_once_after_the_states_held_before_it(pipe):
    from hapticalign.drivers.reader_process import _PipeWriter
    r, w = pipe
    writer = _PipeWriter(w)
    t0 = 5_000_000_000
    writer.state(b"s0", t0)                    # the first goes at once (no interval known)
    assert [k for k, _ in _records_in(r)] == [b"S"]
    writer.state(b"s1", t0 + 1_000_000)
    writer.state(b"s2", t0 + 2_000_000)
    assert _records_in(r) == [], "held"
    writer.record(b"E", b"edge")
    assert _records_in(r) == [(b"S", b"s1"), (b"S", b"s2"), (b"E", b"edge")]


def test_a_slow_device_is_not_held_and_a_silent_one_is_flushed(pipe):
    from hapticalign.drivers.reader_process import _PipeWriter
    r, w = pipe
    writer = _PipeWriter(w)
    t0 = 1_000_000_000
    for k in range(5):                         # 100 Hz: the next state is not due within the hold
        writer.state(b"x", t0 + k * 10_000_000)
        assert len(_records_in(r)) == 1
    writer = _PipeWriter(w)
    writer.state(b"a", t0)
    _records_in(r)
    writer.state(b"b", t0 + 1_000_000)         # held, and then the device falls silent
    writer.flush_stale(t0 + 1_000_000 + 3_000_000)
    assert _records_in(r) == [], "not yet past the hold"
    writer.flush_stale(t0 + 1_000_000 + 4_000_000)
    assert _records_in(r) == [(b"S", b"b")]
