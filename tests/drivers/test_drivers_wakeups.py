"""Wake-ups on a terminal: a blocking read per frame by default, or reads on a fixed grid every
``read_period_ms`` that take every frame buffered, lose none and hold none longer than a period."""
import os
import pty
import termios
import time
import tty

import pytest
from scipy.spatial.transform import Rotation

from hapticalign.core import Pose
from hapticalign.drivers import open_device
from hapticalign.drivers import protocol as p
from hapticalign.errors import DeviceError

from support.drivers import recv_n


def _frame(seq: int, period_ns: int = 1_000_000) -> bytes:
    pose = Pose(Rotation.from_euler("z", seq, degrees=True), [0.01, 0.02, 0.03])
    return p.encode_frame(p.frame_from_pose(seq, seq * period_ns, pose, joints_rad=[0.1] * 6))


class RawPty:
    """A raw pty pair whose master side a test may hang up (``hang_up``); ``close`` closes what is left."""

    def __init__(self):
        self.master, self.slave = pty.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)

    def hang_up(self, dev) -> None:
        """Close the master side: ``dev`` must then report itself disconnected."""
        master, self.master = self.master, None
        os.close(master)
        with pytest.raises(DeviceError, match="disconnected"):
            for _ in range(20):
                dev.recv(0.05)

    def close(self) -> None:
        if self.master is not None:
            os.close(self.master)
        os.close(self.slave)


@pytest.fixture
def raw_pty():
    p = RawPty()
    yield p
    p.close()


@pytest.fixture
def port(raw_pty):
    return raw_pty.master, raw_pty.path


def test_period_reads_take_every_frame_buffered_on_a_fixed_grid(raw_pty):
    master = raw_pty.master
    dev = open_device(raw_pty.path + "?read_period_ms=20", timeout=0.2)
    try:
        assert dev.read_period_ms == 20.0 and not os.get_blocking(dev._fd)
        assert termios.tcgetattr(dev._fd)[6][termios.VMIN] == 0
        got = []
        t0 = time.monotonic()
        for seq in range(40):              # 40 frames over ~80 ms: 2 ms apart
            os.write(master, _frame(seq))
            time.sleep(0.002)
        got += recv_n(dev, 40, timeout=2.0)
        assert [s.sequence for s in got] == list(range(40))
        assert dev.stats()["lost_frames"] == 0
        # one read per 20 ms of grid, each carrying the frames buffered since: far fewer reads than frames
        elapsed = time.monotonic() - t0
        assert dev.stats()["period_reads"] <= elapsed / 0.02 + 3 < 40
        assert len({s.host_time_ns for s in got}) <= dev.stats()["period_reads"]
        t0 = time.monotonic()
        assert dev.recv(0.05) is None      # nothing buffered: recv still returns after its timeout
        assert 0.04 <= time.monotonic() - t0 < 0.5
        raw_pty.hang_up(dev)
    finally:
        dev.shutdown()


def test_period_reads_never_hold_a_frame_longer_than_the_period(port):
    master, path = port
    dev = open_device(path, timeout=0.2, read_period_ms=10)
    try:
        delays = []
        for seq in range(30):
            os.write(master, _frame(seq))
            t = time.monotonic()
            (s,) = recv_n(dev, 1, timeout=2.0)
            delays.append(time.monotonic() - t)
            assert s.sequence == seq
            time.sleep(0.003)
        assert max(delays) < 0.010 + 0.008   # the period, plus this machine's scheduling slack
    finally:
        dev.shutdown()


def test_bad_read_period_is_refused_by_name(port):
    _, path = port
    for bad in ("-1", "two", "51", "nan"):
        with pytest.raises(DeviceError, match="read_period_ms"):
            open_device(path + "?read_period_ms=" + bad)


def test_default_terminal_reads_block_in_the_read_itself_and_still_time_out_and_see_a_hang_up(raw_pty):
    master = raw_pty.master
    dev = open_device(raw_pty.path, timeout=0.05)
    try:
        assert dev.read_period_ms == 0 and os.get_blocking(dev._fd)
        assert termios.tcgetattr(dev._fd)[6][termios.VMIN] == 0
        os.write(master, b"".join(_frame(k) for k in range(5)))
        got = recv_n(dev, 5, timeout=2.0)
        assert [s.sequence for s in got] == [0, 1, 2, 3, 4]
        assert termios.tcgetattr(dev._fd)[6][termios.VTIME] == 1   # 0.05 s rounds up to a tenth
        t0 = time.monotonic()
        assert dev.recv(0.05) is None
        assert 0.04 <= time.monotonic() - t0 < 0.5
        assert dev.recv(0) is None                                  # VTIME 0: a plain poll
        os.write(master, _frame(5))
        assert recv_n(dev, 1, timeout=2.0)[0].sequence == 5
        raw_pty.hang_up(dev)
    finally:
        dev.shutdown()
