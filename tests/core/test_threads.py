"""Kernel-visible thread names (hapticalign.threads) and the bench's per-thread CPU split."""
import sys
import threading

import pytest

from hapticalign.bench.daemon import _thread_shares
from hapticalign.threads import named_thread


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl(PR_SET_NAME) is Linux's")
def test_a_named_thread_carries_its_name_into_the_kernel():
    seen = {}

    def body():
        with open(f"/proc/self/task/{threading.get_native_id()}/comm") as f:
            seen["comm"] = f.read().strip()

    t = named_thread(body, "hapticalign-test a long python name", "ha-test-thread-name-longer-than-15")
    assert t.daemon and t.name == "hapticalign-test a long python name"
    t.start()
    t.join(5)
    assert seen["comm"] == "ha-test-thread-"  # the kernel keeps 15 bytes


def test_thread_shares_sum_by_name_and_count_threads_that_ended():
    t0 = {1: ("ha-reader", 1.0, 0.5), 2: ("ha-recorder", 0.2, 0.1), 3: ("gone", 0.0, 0.0)}
    t1 = {1: ("ha-reader", 3.0, 1.5), 2: ("ha-recorder", 0.6, 0.3), 4: ("ha-mcap-flush", 0.1, 0.1), 5: ("ha-mcap-flush", 0.1, 0.0)}
    out = _thread_shares(t0, t1, cpu_s=4.0, dur=10.0)
    assert out["threads"] == {"ha-reader": 30.0, "ha-recorder": 6.0, "ha-mcap-flush": 3.0}
    assert list(out["threads"]) == ["ha-reader", "ha-recorder", "ha-mcap-flush"]   # largest first
    assert out["user"] == 26.0 and out["system"] == 13.0 and out["ended_threads"] == 1.0
