"""The paired comparison's arithmetic (bench/paired_estimators.py), worked by hand."""
import copy

import pytest

from hapticalign.bench import paired_estimators as pe


def test_the_ratio_of_rmses_and_its_delta_method_standard_error():
    # a = (1, 3), b = (2, 2): both mean 2, so the RMSE ratio is 1; bᵢ/b̄ − aᵢ/ā = (0.5, −0.5),
    # sample variance 0.5, Var(log R) = ¼·0.5/2 = 1/16, se = 1·¼
    assert pe.paired_ratio([1.0, 3.0], [2.0, 2.0]) == pytest.approx((1.0, 0.25))
    # every session 4× the squared error: RMSE 2×, and no spread in the paired differences
    assert pe.paired_ratio([1.0, 2.0, 3.0], [4.0, 8.0, 12.0]) == pytest.approx((2.0, 0.0))
    # a session either run failed on (NaN) is left out of both
    assert pe.paired_ratio([1.0, 3.0, float("nan")], [2.0, 2.0, 5.0]) == pytest.approx((1.0, 0.25))


def test_runs_are_compared_only_on_the_same_sessions():
    run = {"profiles": {"field": pe.run_profile("field", 2, 0, ["geometric"])}}
    lines = pe.compare(run, run)
    assert any("geometric" in line and "clean  1.000 ± 0.000" in line for line in lines), lines
    # a longer run is cut to the sessions both have
    other = copy.deepcopy(run)
    short = {"profiles": {"field": pe._first(other["profiles"]["field"], 1)}}
    assert "field: 1 sessions, paired" in pe.compare(run, short)
    other["profiles"]["field"]["fingerprints"][1] = "0" * 16
    with pytest.raises(SystemExit, match="sessions differ"):
        pe.compare(run, other)
