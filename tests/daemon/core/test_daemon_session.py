"""The calibration state machine and its guidance, with synthetic captures and estimates."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hapticalign.core import Estimate, Pose, Press
from hapticalign.daemon.core.capture import CaptureResult, PressTrigger
from hapticalign.daemon.wire.config import SessionConfig
from hapticalign.daemon.core.session import CalibrationSession, circular_spread_deg, roll_deg
from hapticalign.errors import EstimationError, InputError


def press(i, z=0.0, roll=0.0):
    return Press(hmd_position=np.zeros(3), fingertip_position=np.array([0.4, 0.05 * i, 0.0]),
                 pen_position=np.array([0.0, 0.0, z]), pen_orientation=Rotation.from_euler("XYZ", [10, 5, roll], degrees=True))


def ok(p):
    return CaptureResult(PressTrigger(0, 0, None), True, press=p)


def bad(reason="moving"):
    return CaptureResult(PressTrigger(0, 0, None), False, reason=reason, detail="hold still")


class FakeFit:
    """Counts calls; σ shrinks with the number of presses."""

    def __init__(self, fail=False):
        self.calls = []
        self.fail = fail

    def __call__(self, presses):
        self.calls.append(len(presses))
        if self.fail:
            raise EstimationError("degenerate")
        s = 0.01 / len(presses)
        return Estimate(Pose.identity(), "fake", np.full(3, s), np.full(3, 0.1))


def test_estimates_from_the_sixth_and_finishes_at_count():
    fit = FakeFit()
    s = CalibrationSession(SessionConfig(finish_count=8), fit)
    s.start()
    for i in range(5):
        assert s.add(ok(press(i))).estimate is None
    out = s.add(bad())
    assert out.estimate is None and s.snapshot()["presses"]["rejected"] == 1
    out = s.add(ok(press(5)))
    assert out.estimate is not None and not out.finished and fit.calls == [6]
    out = s.add(ok(press(6)))
    assert fit.calls == [6, 7] and not out.finished
    out = s.add(ok(press(7)))
    assert out.finished and out.finish_reason == "count" and s.state == "finished"
    with pytest.raises(InputError):
        s.add(ok(press(8)))


def test_finishes_when_sigma_below_target():
    s = CalibrationSession(SessionConfig(finish_count=20, sigma_target_mm=1.5), FakeFit())
    s.start()
    outs = [s.add(ok(press(i))) for i in range(7)]
    assert outs[-1].finished and outs[-1].finish_reason == "sigma"   # 10 mm / 7 = 1.43 mm
    assert not outs[-2].finished                                     # 10 mm / 6 = 1.67 mm


def test_commands():
    s = CalibrationSession(SessionConfig(), FakeFit())
    with pytest.raises(InputError, match="nothing to cancel"):
        s.cancel()
    sid = s.start()
    with pytest.raises(InputError, match="already collecting"):
        s.start()
    for i in range(3):
        s.add(ok(press(i)))
    with pytest.raises(InputError, match="at least 6"):
        s.finish()
    s.cancel()
    assert s.state == "cancelled"
    sid2 = s.start()
    assert sid2 != sid and s.snapshot()["presses"]["accepted"] == 0
    for i in range(6):
        s.add(ok(press(i)))
    est = s.finish("button 2")
    assert est is not None and s.state == "finished" and s.finish_reason == "button 2"
    s.reset()
    assert s.state == "idle" and s.session_id is None and s.estimate is None


def test_failed_estimate_keeps_the_press_and_says_why():
    s = CalibrationSession(SessionConfig(), FakeFit(fail=True))
    s.start()
    outs = [s.add(ok(press(i))) for i in range(6)]
    assert outs[-1].estimate is None and "degenerate" in outs[-1].estimate_error
    assert s.snapshot()["presses"]["accepted"] == 6
    with pytest.raises(EstimationError):
        s.finish()


def test_guidance_asks_for_depth_and_roll():
    s = CalibrationSession(SessionConfig(), FakeFit())
    assert "button 1" in s.guidance()["next"]
    s.start()
    g = s.guidance()
    assert g["presses_needed"] == 6 and "6 more presses" in g["next"]
    for i in range(3):      # all at one depth and one roll
        s.add(ok(press(i, z=-0.02, roll=0.0)))
    g = s.guidance()
    codes = [h["code"] for h in g["hints"]]
    assert codes[:2] == ["depth", "roll"] or codes[:2] == ["roll", "depth"]
    assert "depth" in g["next"] and "roll" in g["next"]
    # presses at the back: ask to come closer (+z of {D} is toward the user)
    assert "closer to you" in next(h["text"] for h in g["hints"] if h["code"] == "depth")
    for i, (z, r) in enumerate([(0.05, 40), (-0.04, -40)]):
        s.add(ok(press(3 + i, z=z, roll=r)))
    g = s.guidance()
    assert g["depth_spread_m"] == pytest.approx(0.09)
    assert g["roll_spread_deg"] == pytest.approx(80, abs=0.5)
    assert not any(h["code"] in ("depth", "roll") for h in g["hints"])
    s.add(bad("too_close"))
    assert s.guidance()["next"].startswith("last press rejected (too_close)")


def test_roll_and_circular_spread():
    p = press(0, roll=33.0)
    assert roll_deg(p) == pytest.approx(33.0)
    assert circular_spread_deg([170, -170]) == pytest.approx(20)
    assert circular_spread_deg([0, 90, 180]) == pytest.approx(180)
    assert circular_spread_deg([5]) == 0.0
