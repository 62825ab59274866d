"""The same-run baselines of ``bench daemon``: a bare reader of a real pty, the estimator back to back
on the presses a recorded session captured."""

from hapticalign.bench import baselines
from hapticalign.sim_devices.physical import NoiseProfile
from hapticalign.sim_devices.physical.scenario import Scenario
from hapticalign.sim_devices.touch import SimTouch
from support.paths import TESTS

CLEAN = TESTS / "sessions" / "clean.mcap"


def test_press_sets_are_the_prefixes_the_daemon_estimated():
    sets = baselines.recorded_press_sets([CLEAN])
    # the clean golden session accepted 8 presses; the daemon estimated after the 6th, 7th and 8th
    assert [len(s) for s in sets] == [6, 7, 8]
    out = baselines.estimator_back_to_back("geometric", sets, repeats=2)
    assert out["n"] == 6 and 0 < out["p50"] <= out["p99"]


def test_the_bare_reader_reads_a_real_pty_at_the_touch_rate(tmp_path):
    link = tmp_path / "touch"
    touch = SimTouch(Scenario(1, noise=NoiseProfile.low()), 200.0, link=str(link), clock="monotonic", loop=True).start()
    try:
        out = baselines.bare_reader_cpu(str(link), 2.0)
    finally:
        touch.stop()
    assert out["crc_failures"] == 0
    assert 150 <= out["frames_per_s"] <= 230, out   # 200 Hz written; a loaded machine reads a little less
    assert 0 <= out["cpu_percent_of_one_core"] < 50


def test_ratio_is_none_without_a_baseline():
    assert baselines.ratio(12.0, 4.0) == 3.0 and baselines.ratio(None, 4.0) is None and baselines.ratio(3.0, 0) is None
