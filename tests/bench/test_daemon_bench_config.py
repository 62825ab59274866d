"""``hapticalign bench daemon``'s daemon configuration (the run itself is a benchmark, not a test)."""
import argparse
import tomllib

import pytest

from hapticalign.bench.daemon import _daemon_toml
from hapticalign.daemon.wire.config import DaemonConfig, apply_overrides, check


def test_align_and_set_become_a_configuration_the_daemon_accepts():
    text = _daemon_toml(argparse.Namespace(align="centred", set=["capture.window_ms=80", "session.min_presses = 7"]))
    parsed = tomllib.loads(text)
    # sessions back to back: each finishes at its 8th press, and a press after a calibration starts
    # the next session instead of being a check press (else one run would time one session)
    assert parsed == {"session": {"finish_count": 8, "check_presses": False, "min_presses": 7},
                      "capture": {"align": "centred", "window_ms": 80}}
    cfg = DaemonConfig()
    apply_overrides(cfg, parsed, source="bench")
    assert check(cfg).capture.window_ms == 80.0 and cfg.capture.align == "centred" and cfg.session.check_presses is False


def test_a_set_without_a_section_or_a_value_is_refused():
    for bad in ("window_ms=80", "capture.window_ms"):
        with pytest.raises(SystemExit, match="SECTION.KEY=VALUE"):
            _daemon_toml(argparse.Namespace(align=None, set=[bad]))
