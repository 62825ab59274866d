"""The speculative estimate: the memo answers only presses equal to those it ran on, once, with
the estimator's own result or error; the daemon's published estimates say whether they were."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hapticalign.core import Press
from hapticalign.daemon.core.speculation import EstimateMemo
from hapticalign.errors import EstimationError


def _press(i: int, shift: float = 0.0) -> Press:
    return Press(hmd_position=np.zeros(3), fingertip_position=np.array([0.4, 0.05 * i + shift, 0.0]),
                 pen_position=np.array([0.0, 0.05 * i, 0.0]), pen_orientation=Rotation.from_euler("z", 10 * i, degrees=True),
                 device_time_ns=i, host_time_ns=10 * i)


class Counting:
    def __init__(self, fail=False):
        self.calls, self.fail = [], fail

    def __call__(self, presses):
        self.calls.append(len(presses))
        if self.fail:
            raise EstimationError("degenerate geometry")
        return ("estimate of", len(presses), float(presses[-1].fingertip_position[1]))


def test_an_equal_press_list_is_answered_from_the_precompute_once():
    fn = Counting()
    memo = EstimateMemo(fn)
    presses = [_press(i) for i in range(6)]
    memo.precompute(presses)
    assert fn.calls == [6]
    again = [_press(i) for i in range(6)]          # equal content, other objects: the re-capture
    assert memo.holds(again) and not memo.holds(again[:5])
    assert memo(again) == fn(presses) and memo.last_hit
    assert fn.calls == [6, 6] and memo.stats() == {"precomputed": 1, "hits": 1, "misses": 0}
    assert not memo.holds(again)
    assert memo(again) == fn(presses) and not memo.last_hit   # used once: the next call runs the estimator
    assert memo.stats()["misses"] == 1


def test_a_press_that_came_out_different_runs_the_estimator():
    fn = Counting()
    memo = EstimateMemo(fn)
    memo.precompute([_press(i) for i in range(6)])
    moved = [_press(i) for i in range(5)] + [_press(5, shift=1e-9)]   # one fingertip 1 nm off
    assert memo(moved)[2] == pytest.approx(0.25 + 1e-9) and not memo.last_hit
    assert fn.calls == [6, 6]
    fewer = [_press(i) for i in range(5)]
    memo.precompute([_press(i) for i in range(6)])
    memo(fewer)
    assert fn.calls[-1] == 5 and not memo.last_hit


def test_the_estimators_error_is_kept_and_raised_as_it_would_have_been():
    memo = EstimateMemo(Counting(fail=True))
    memo.precompute([_press(i) for i in range(6)])
    with pytest.raises(EstimationError, match="degenerate"):
        memo([_press(i) for i in range(6)])
    assert memo.last_hit
