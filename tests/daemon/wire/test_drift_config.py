"""The drift watch's tracker model and the refinement from the configuration ([drift]): the
settings in mm converted to the model's metres by hand here, and bad values refused naming the key."""
import math

import pytest

from hapticalign.daemon.wire.config import load_config
from hapticalign.daemon.calibration.drift_model import TrackerError
from hapticalign.errors import ConfigError


def _cfg(tmp_path, body: str, environ=None):
    f = tmp_path / "d.toml"
    f.write_text(body)
    return load_config(f, environ=environ or {})


def test_defaults_are_the_research_model():
    # research (docs/daemon.md): ~1 mm jitter, 6 mm shared bias per axis, a 10 mm RMS field over 0.1-0.15 m
    t = TrackerError.from_settings(load_config(None, environ={"HAPTICALIGN_CONFIG": "/dev/null"}).drift)
    assert (t.white_across_m, t.white_along_m, t.grip_jitter_m, t.bias_std_m) == pytest.approx((0.0008, 0.0010, 0.0015, 0.006))
    assert t.field_std_m == pytest.approx(0.010 / math.sqrt(3.0)) and t.field_length_m == (0.1, 0.15)
    assert t == TrackerError()      # and the watch's own defaults are those


def test_settings_in_mm_become_the_model_in_metres(tmp_path):
    cfg = _cfg(tmp_path, "[drift]\njitter_across_mm = 2.0\njitter_along_mm = 3.5\ngrip_jitter_mm = 0.5\n"
                         "bias_mm = 9.0\nfield_rms_mm = 12.0\nfield_length_min_m = 0.2\nfield_length_max_m = 0.3\n"
                         "refine = false\nconfirm_checks = 6\n",
               environ={"HAPTICALIGN_DRIFT_BIAS_MM": "4"})
    t = TrackerError.from_settings(cfg.drift)
    assert t.white_across_m == pytest.approx(0.002) and t.white_along_m == pytest.approx(0.0035)
    assert t.grip_jitter_m == pytest.approx(0.0005) and t.bias_std_m == pytest.approx(0.004)   # the environment wins
    # 12 mm RMS as a vector: 12/√3 = 6.928 mm per axis
    assert t.field_std_m == pytest.approx(0.006928, abs=1e-6) and t.field_length_m == (0.2, 0.3)
    assert cfg.drift.refine is False and cfg.drift.confirm_checks == 6


@pytest.mark.parametrize("body, words", [
    ("[drift]\nbias_mm = -1.0\n", "drift.bias_mm"),
    ("[drift]\nfield_rms_mm = \"ten\"\n", "drift.field_rms_mm"),
    ("[drift]\nfield_length_min_m = 0.0\n", "drift.field_length_min_m"),
    ("[drift]\nfield_length_min_m = 0.3\nfield_length_max_m = 0.2\n", "drift.field_length_max_m"),
    ("[drift]\njitter_across_mm = 0.0\njitter_along_mm = 0.0\ngrip_jitter_mm = 0.0\n", "error new at each press"),
    ("[drift]\nconfirm_checks = -1\n", "drift.confirm_checks"),
    ("[drift]\njitter_mm = 1.0\n", "drift.jitter_mm"),
])
def test_a_bad_value_is_refused_naming_the_key(tmp_path, body, words):
    with pytest.raises(ConfigError, match=words):
        _cfg(tmp_path, body)


def test_the_daemon_watches_with_the_configured_model(tmp_path):
    from hapticalign.daemon.service.daemon import Daemon

    cfg = _cfg(tmp_path, f"[drift]\nbias_mm = 9.0\n[recording]\nenabled = false\ndir = \"{tmp_path}\"\n")
    d = Daemon(cfg)
    try:
        assert d.keeper.tracker.bias_std_m == pytest.approx(0.009)
    finally:
        d.recording.stop()
