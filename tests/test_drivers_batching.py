"""Batched wake-ups on a terminal: VMIN follows the stream (whole frames while it is fast, off when it
slows), and no frame is lost or held back once the stream pauses."""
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

from driver_support import recv_n


def _frame(seq: int, period_ns: int = 1_000_000) -> bytes:
    pose = Pose(Rotation.from_euler("z", seq, degrees=True), [0.01, 0.02, 0.03])
    return p.encode_frame(p.frame_from_pose(seq, seq * period_ns, pose, joints_rad=[0.1] * 6))


@pytest.fixture
def port():
    master, slave = pty.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    yield master, path
    os.close(master)
    os.close(slave)


def test_fast_stream_is_read_in_whole_frame_batches_then_a_pause_gives_up_the_last(port):
    master, path = port
    dev = open_device(path + "?batch_frames=2", timeout=0.05)
    try:
        size = len(_frame(0))
        assert size == 96 and dev.vmin == 0
        os.write(master, _frame(0) + _frame(1))
        got = recv_n(dev, 2, timeout=2.0)
        assert dev.vmin == 2 * size   # 1 ms apart: two frames per wake-up from now on
        assert termios.tcgetattr(dev._fd)[6][termios.VMIN] == 2 * size
        for seq in range(2, 12):
            os.write(master, _frame(seq))
        got += recv_n(dev, 10, timeout=2.0)
        assert dev.vmin == 2 * size and dev.stats()["batched_reads"] >= 1
        os.write(master, _frame(12))  # alone: short of a batch, the stream pauses
        t0 = time.monotonic()
        got += recv_n(dev, 1, timeout=2.0)
        assert time.monotonic() - t0 < 0.5   # given up when recv's timeout ran out
        assert [s.sequence for s in got] == list(range(13))
        assert dev.stats()["lost_frames"] == 0
        assert dev.vmin == 0          # the batch was cut short: plain wake-ups until fast again
        assert termios.tcgetattr(dev._fd)[6][termios.VMIN] == 0
    finally:
        dev.shutdown()


def test_slow_stream_and_batch_frames_1_are_not_batched(port):
    master, path = port
    dev = open_device(path, timeout=0.05, batch_frames=2)
    try:
        os.write(master, _frame(0, 10_000_000) + _frame(1, 10_000_000) + _frame(2, 10_000_000))
        assert [s.sequence for s in recv_n(dev, 3, timeout=2.0)] == [0, 1, 2]
        assert dev.vmin == 0          # 100 Hz: a batch would hold frames 10 ms
    finally:
        dev.shutdown()
    dev = open_device(path, timeout=0.05)   # the default: one wake-up per frame
    try:
        assert dev.batch_frames == 1
        os.write(master, b"".join(_frame(k) for k in range(5)))
        assert [s.sequence for s in recv_n(dev, 5, timeout=2.0)] == list(range(5))
        assert dev.vmin == 0
    finally:
        dev.shutdown()


def test_bad_batch_frames_is_refused_by_name(port):
    _, path = port
    for bad in ("0", "two"):
        with pytest.raises(DeviceError, match="batch_frames"):
            open_device(path + "?batch_frames=" + bad)


def test_unbatched_terminal_reads_block_in_the_read_itself_and_still_time_out_and_see_a_hang_up():
    master, slave = pty.openpty()
    tty.setraw(slave)
    dev = open_device(os.ttyname(slave), timeout=0.05)
    try:
        assert dev.vmin == 0 and os.get_blocking(dev._fd)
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
        os.close(master)
        master = None
        with pytest.raises(DeviceError, match="disconnected"):
            for _ in range(20):
                dev.recv(0.05)
    finally:
        dev.shutdown()
        if master is not None:
            os.close(master)
        os.close(slave)
