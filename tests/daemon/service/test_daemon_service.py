"""Service pieces without a device: the recording pipe (pre-roll, order, failures) and the network input record."""
import time

import numpy as np
import pytest
from mcap.reader import make_reader
from scipy.spatial.transform import Rotation

from hapticalign.core import Press
from hapticalign.daemon.wire.config import load_config
from hapticalign.daemon.service.recording_pipe import RecordingPipe
from hapticalign.daemon.service.daemon import Daemon
from hapticalign.daemon.core.station import Published
from hapticalign.recording.topics import TOPICS
from hapticalign.models.estimators import get_estimator

MS = 1_000_000


def topics_and_times(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        return [(ch.topic, m.log_time) for _, ch, m in reader.iter_messages(log_time_order=False)]


def wait_idle(pipe):
    end = time.monotonic() + 5
    while pipe.status()["queued"] and time.monotonic() < end:
        time.sleep(0.01)


def test_pre_roll_then_session_then_nothing(tmp_path):
    pipe = RecordingPipe(schemas=TOPICS, preroll_topics={"/xr/hmd"}, pre_roll_s=1.0, flush_interval_s=0.2)
    for k in range(30):                      # 3 s of stream at 10 Hz before the session
        pipe.log("/xr/hmd", {"k": k}, k * 100 * MS)
    pipe.log("/capture", {"k": -1}, 2950 * MS)        # not a pre-roll topic: dropped between sessions
    path = tmp_path / "s.mcap"
    pipe.open(path, {"station": "x"})
    pipe.log("/capture", {"index": 1}, 3000 * MS)
    pipe.close("done")
    pipe.log("/xr/hmd", {"k": 99}, 4000 * MS)         # after the session: pre-roll again, not in the file
    wait_idle(pipe)
    got = topics_and_times(path)
    hmd_times = [t for topic, t in got if topic == "/xr/hmd"]
    assert min(hmd_times) >= 1900 * MS and max(hmd_times) == 2900 * MS   # only the last second
    assert [t for topic, t in got if topic == "/capture"] == [3000 * MS]
    assert pipe.status()["ok"] and pipe.status()["files"] == 1
    pipe.stop()


def test_prepare_sees_each_message_of_its_topic_once_and_a_failure_only_costs_the_shortcut(tmp_path):
    seen = []

    def prepare(objs):
        seen.append(list(objs))
        if objs[0]["k"] == 100:
            raise RuntimeError("no shortcut this time")

    pipe = RecordingPipe(schemas=TOPICS, preroll_topics={"/xr/hmd"}, pre_roll_s=1.0, flush_interval_s=0.2,
                         prepare={"/xr/hmd": prepare})
    path = tmp_path / "s.mcap"
    pipe.open(path, {"station": "x"})
    wait_idle(pipe)
    for k in range(5):
        pipe.log("/xr/hmd", {"k": k}, (k + 1) * MS)
    pipe.log("/capture", {"index": 1}, 6 * MS)
    wait_idle(pipe)
    pipe.log("/xr/hmd", {"k": 100}, 7 * MS)
    pipe.close("done")
    wait_idle(pipe)
    assert [o["k"] for batch in seen for o in batch] == [0, 1, 2, 3, 4, 100]   # only its topic, each once
    assert [t for topic, t in topics_and_times(path) if topic == "/xr/hmd"] == [1 * MS, 2 * MS, 3 * MS, 4 * MS, 5 * MS, 7 * MS]
    assert pipe.status()["ok"]
    pipe.stop()


def test_recorder_that_cannot_be_created_is_a_status_not_a_crash(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    pipe = RecordingPipe(schemas=TOPICS, preroll_topics=(), pre_roll_s=0, flush_interval_s=0.2)
    pipe.open(blocker / "sub" / "s.mcap", {})
    pipe.log("/capture", {"index": 1}, 1)
    wait_idle(pipe)
    st = pipe.status()
    assert not st["ok"] and "cannot record" in st["error"]
    pipe.stop()


def press(i):
    return Press(hmd_position=np.zeros(3), fingertip_position=np.array([0.4, 0.04 * i, -0.2]),
                 pen_position=np.array([0.01 * i, 0.02, -0.01 * i]), pen_orientation=Rotation.from_euler("xyz", [i * 5, 0, i * 7], degrees=True))


@pytest.mark.parametrize("method, shape", [("network", (1, 10, 13)), ("geometric", None)])
def test_network_input_is_recorded_only_for_the_network(method, shape):
    d = Daemon(load_config(environ={}, flags={"recording": {"enabled": False}}), estimator=get_estimator(method), reader=object())
    x = d.outputs.handlers[Published].network_input([press(i) for i in range(7)])
    assert (x is None) if shape is None else (x.shape == shape and np.all(np.isfinite(x)))
    assert d.notes.internal_errors == 0
    d.recording.stop()


class _FakePayload:
    def __init__(self, data: bytes):
        self._data = data

    def __len__(self):
        return len(self._data)

    def to_bytes(self):
        return self._data


class _FakeSample:
    def __init__(self, key: str, data: bytes):
        self.key_expr, self.payload = key, _FakePayload(data)


def test_stream_payloads_wait_for_the_worker_and_a_flood_past_the_cap_is_counted_not_queued(monkeypatch):
    from hapticalign.daemon.service import xr_input

    monkeypatch.setattr(xr_input, "MAX_INBOX_BYTES", 1000)
    d = Daemon(load_config(environ={}, flags={"recording": {"enabled": False}}), estimator=get_estimator("geometric"),
               reader=object())
    try:
        good = b'{"t_ns": 5, "position": [0.1, 1.5, 0.2], "orientation": [0, 0, 0, 1]}'
        d.xr.on_hmd(_FakeSample("hapticalign/default/xr/hmd", good))
        for _ in range(10):
            d.xr.on_fingertip(_FakeSample("hapticalign/default/xr/fingertip", b"x" * 300))
        assert d.core.hmd.received == 0                      # nothing parsed on zenoh's thread
        assert len(good) + 3 * 300 <= 1000 < len(good) + 4 * 300
        assert d.status()["streams"]["waiting"] == 4 and d.xr.inbox_dropped == 7
        d.xr.drain()
        st = d.status()
        assert d.core.hmd.received == 1 and st["streams"]["waiting"] == 0 and st["streams"]["dropped_overload"] == 7
        assert st["malformed"]["by_reason"]["not_json"] == 3 and d.xr.inbox_bytes == 0
        d.xr.on_fingertip(_FakeSample("hapticalign/default/xr/fingertip", b"y" * 300))   # room again
        assert st["streams"]["dropped_overload"] == d.xr.inbox_dropped == 7 and len(d.xr.inbox) == 1
    finally:
        d.recording.stop()


class _StreamsInFlight:
    """A capturer whose streams have not reached the press until ``ready`` is set; each capture of it
    gives the same press (the sample in flight, when it comes, falls outside the window)."""

    def __init__(self, p):
        self.press, self.ready_now, self.captures = p, False, 0

    def ready(self, trig, now_ns):
        return self.ready_now

    def capture(self, trig, accepted):
        from hapticalign.daemon.core.capture import CaptureResult

        self.captures += 1
        return CaptureResult(trig, True, press=self.press)


def test_the_edge_capture_waits_briefly_for_samples_in_flight_then_estimates_once(monkeypatch):
    # capture.speculate_wait_ms: a capture taken before the streams reach the press and then taken
    # again when they do may come out different and cost a second estimate; so the edge's capture
    # waits for them, but never longer than the setting.
    import threading

    from hapticalign.daemon.core.capture import PressTrigger
    from hapticalign.daemon.core.speculation import EstimateMemo, Speculator
    from hapticalign.daemon.core.station import StationCore

    cfg = load_config(environ={}, flags={"recording": {"enabled": False}, "capture": {"speculate_wait_ms": 5.0}})
    memo = EstimateMemo(get_estimator("geometric").estimate)
    core = StationCore(cfg, memo)
    spec = Speculator(core, memo, threading.RLock(), cfg.capture.speculate_wait_ms)
    now = 10_000 * MS
    core.session.start()
    core.session.presses.extend(press(i) for i in range(5))
    fake = core.capturer = _StreamsInFlight(press(5))
    trig = PressTrigger(now - 3 * MS, 42, None)
    spec.edge(trig, now)
    spec.process(now)
    now += 4 * MS                         # still within the wait, streams not there yet
    spec.process(now)
    assert memo.precomputed == 0 and fake.captures == 0
    now += 2 * MS                         # the wait is over: estimate on what is in
    spec.process(now)
    assert memo.precomputed == 1 and fake.captures == 1
    fake.ready_now = True                 # the streams reach the press: captured again, the same press
    spec.process(now)
    assert fake.captures == 2 and memo.precomputed == 1
    assert memo.holds(list(core.session.presses) + [fake.press])

    trig2 = PressTrigger(now, 43, None)   # streams already there at the edge: at once
    spec.edge(trig2, now)
    spec.process(now)
    assert memo.precomputed == 2 and fake.captures == 3


def test_check_presses_wait_in_the_core_and_a_start_or_reset_settles_them_first():
    # The core holds the check presses itself (the host only says whether a press outside a session
    # is one) and hands each out captured once its streams reached it, in press order.
    from hapticalign.daemon.core.capture import PressTrigger
    from hapticalign.daemon.core.station import CheckCaptured, CheckPress, Reset, SessionOpened, StationCore

    cfg = load_config(environ={}, flags={"recording": {"enabled": False}})
    core = StationCore(cfg, get_estimator("geometric").estimate)
    fake = core.capturer = _StreamsInFlight(press(0))
    now = 10_000 * MS
    out = core.on_button(1, True, now, 41, None, now, check_presses=True)
    assert [type(o) for o in out] == [CheckPress] and out[0].trigger.device_time_ns == 41 and core.session.state == "idle"
    assert core.on_button(1, True, now + MS, 42, None, now + MS, check_presses=True)[0].trigger.device_time_ns == 42
    assert core.advance(now + 2 * MS) == [] and fake.captures == 0     # its samples are not in yet
    fake.ready_now = True
    got = core.advance(now + 3 * MS)
    assert [(type(o), o.waiting) for o in got] == [(CheckCaptured, 1), (CheckCaptured, 0)]
    assert [o.result.trigger.device_time_ns for o in got] == [41, 42] and not core.checks

    fake.ready_now = False   # waiting ones are captured before a session starts, on what is there
    core.on_button(1, True, now + 4 * MS, 43, None, now + 4 * MS, check_presses=True)
    _, out = core.command("start", "test", None, now + 5 * MS)
    kinds = [type(o) for o in out]
    assert kinds.index(CheckCaptured) < kinds.index(SessionOpened) and not core.checks
    # without check presses a button-1 press outside a session starts one (session.auto_start)
    _, out = core.command("cancel", "test", None, now + 6 * MS)
    assert not any(isinstance(o, CheckPress) for o in core.on_button(1, True, now + 7 * MS, 44, None, now + 7 * MS))
    assert core.session.state == "collecting"
    _, out = core.command("reset", "test", None, now + 8 * MS)
    core.on_button(1, True, now + 9 * MS, 45, None, now + 9 * MS, check_presses=True)
    _, out = core.command("reset", "test", None, now + 10 * MS)   # a reset drops them uncaptured
    assert any(isinstance(o, Reset) for o in out) and not core.checks and not any(isinstance(o, CheckCaptured) for o in out)
