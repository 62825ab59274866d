"""The check-press sequence the daemon's keeper and offline replay share (``check_judge.CheckJudge``),
on check presses built by hand from a known pose (support.check_presses): the record of each press,
what the watch sees, when presses are folded and how they are numbered."""
import numpy as np

from hapticalign.core import Press
from hapticalign.daemon.calibration.check_judge import CheckJudge
from hapticalign.daemon.calibration.check_refine import CheckRefiner
from hapticalign.daemon.core.capture import CaptureResult, PressTrigger
from support.check_presses import calibration, check_press


def _accepted(press: Press, k: int) -> CaptureResult:
    return CaptureResult(PressTrigger(1_000_000 * k, 2_000_000 * k, None), True, press)


def _judge(confirm=2, carried=()):
    calls = []

    def estimate_fn(presses):
        calls.append(list(presses))
        return calibration()

    refiner = CheckRefiner([check_press(np.random.default_rng(99)) for _ in range(3)] + [p for _, p in carried],
                           estimate_fn, confirm=confirm)
    return CheckJudge(calibration(), refiner=refiner, carried=carried), calls


def test_each_press_gets_its_record_and_only_judged_ones_move_the_watch():
    judge, _ = _judge()
    rng = np.random.default_rng(1)
    j = judge.judge(_accepted(check_press(rng), 1), usable=True)
    assert j.record["check"] is True and j.record["index"] == 1 and j.result is not None
    assert set(j.record["drift"]) == {"residual_m", "d2", "gated", "glr", "cusum", "alarm"}
    assert j.record["drift"]["gated"] is False and not j.alarm_raised
    # a capture the capturer rejected: recorded with the next number, never seen by the watch
    rejected = CaptureResult(PressTrigger(5, 6, None), False, None, "moving", "too fast")
    j = judge.judge(rejected, usable=True)
    assert j.record["index"] == 2 and j.record["reason"] == "moving" and "drift" not in j.record and j.result is None
    # accepted while the calibration's world is not usable: judged false, the watch unmoved
    j = judge.judge(_accepted(check_press(rng), 2), usable=False)
    assert j.record["index"] == 2 and j.record["judged"] is False and judge.drift.checks == 1
    j = judge.judge(_accepted(check_press(rng), 3), usable=True)
    assert j.record["index"] == 2 and judge.drift.checks == 2


def test_presses_are_folded_after_confirm_later_ones_and_numbered_after_the_carried():
    rng = np.random.default_rng(3)
    carried = [(1, check_press(rng)), (2, check_press(rng))]
    judge, calls = _judge(confirm=2, carried=carried)
    presses = [check_press(rng) for _ in range(4)]
    out = []
    for k, p in enumerate(presses, 1):
        j = judge.judge(_accepted(p, k), usable=True)
        out.append(judge.refine(p, j.result))
    # check k is folded once 2 later checks came: at check 3 (check 1), at check 4 (check 2)
    assert [e is not None for e in out] == [False, False, True, True]
    assert [k for k, _ in judge.folded()] == [1, 2, 3, 4]   # this watch's 1, 2 numbered after the carried 1, 2
    assert judge.folded()[2][1] is presses[0] and judge.folded()[3][1] is presses[1]
    assert judge.n_presses() == 3 + 2 + 2          # session, carried, folded here
    assert len(calls[-1]) == 7 and calls[-1][-1] is presses[1]


def test_a_move_raises_the_alarm_once_and_nothing_from_after_it_stays_folded():
    """3 cm shift of the device after 6 quiet checks (written out by hand in check_press)."""
    rng = np.random.default_rng(4)
    judge, _ = _judge(confirm=2)
    raised, quiet = [], 6
    for k in range(1, 16):
        p = check_press(rng, shift=np.array([0.0, 0.03, 0.0]) if k > quiet else np.zeros(3))
        j = judge.judge(_accepted(p, k), usable=True)
        judge.refine(p, j.result)
        raised.append(j.alarm_raised)
        if judge.drift.alarm:
            break
    assert sum(raised) == 1 and raised[-1]
    assert quiet < judge.drift.alarm_at <= quiet + 4
    assert all(k <= quiet for k, _ in judge.folded())
