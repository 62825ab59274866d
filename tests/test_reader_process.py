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
from driver_support import Collect, wait_for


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
