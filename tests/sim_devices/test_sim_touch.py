"""The simulated Touch: fault spec, pty + link lifecycle, shared clock, and the two CLI commands
(`sim touch` in its own process, `device monitor --json` reading it)."""
import json
import os
import signal
import stat
import subprocess
import sys
import time

import numpy as np
import pytest

from hapticalign.cli import main as cli_main
from hapticalign.drivers import open_device
from hapticalign.errors import ConfigError
from hapticalign.sim_devices.touch import FrameSource, SimTouch, parse_faults
from support.touch_placeholder import PlaceholderScenario
from support.paths import REPO


def test_fault_spec_parses_every_fault():
    f = parse_faults("garbage=0.01, bitflip=0.001,truncate=0.002,drop=0.5,stall=2+0.5,stall=5+1,unplug=4+1,eperm")
    assert (f.garbage, f.bitflip, f.truncate, f.drop) == (0.01, 0.001, 0.002, 0.5)
    assert f.stall == [(2.0, 0.5), (5.0, 1.0)] and f.unplug == [(4.0, 1.0)] and f.eperm
    assert f.stalled(2.2) and not f.stalled(2.6)
    assert parse_faults("") == parse_faults(None)


@pytest.mark.parametrize("spec, match", [
    ("garbage=2", "not a probability"), ("bitflip=lots", "needs a probability"), ("stall=3", "AT\\+DURATION"),
    ("unplug=1+0", "DURATION > 0"), ("eperm=1", "takes no value"), ("meteor=0.1", "unknown fault 'meteor'"),
])
def test_bad_fault_specs_name_the_item(spec, match):
    with pytest.raises(ConfigError, match=match):
        parse_faults(spec)


def test_frame_source_keeps_the_tick_grid_and_loops_the_scenario():
    src = FrameSource(PlaceholderScenario(duration_s=0.5), 1000, clock_offset_ns=10**12)
    src.start(0)
    chunks = src.due(999_999_999)  # 1 s of ticks at once
    assert len(chunks) == 1000
    from hapticalign.drivers.protocol import decode_frame
    frames = [decode_frame(c) for c in chunks]
    assert [f.sequence for f in frames] == list(range(1000))
    assert frames[7].device_time_ns == 10**12 + 7_000_000
    assert src.ticks_per_loop == 501  # ticks 0 .. 500 cover t = 0 .. 0.5 s, then it starts again
    assert frames[100].position_mm == frames[601].position_mm and frames[100].position_mm != frames[600].position_mm
    assert src.due(999_999_999) == []


def test_stop_at_end_of_scenario_when_not_looping():
    src = FrameSource(PlaceholderScenario(duration_s=0.1), 1000, loop=False)
    src.start(0)
    assert len(src.due(500_000_000)) == 101 and src.finished


def test_link_follows_replug_to_a_new_pty(tmp_path):
    link = str(tmp_path / "touch")
    with SimTouch(PlaceholderScenario(), 500, link=link) as sim:
        first = sim.pty_path
        assert os.path.realpath(link) == first
        sim.unplug()
        assert sim.pty_path is None and not os.path.lexists(link)
        sim.replug()
        assert os.path.realpath(link) == sim.pty_path
        with open_device(link) as dev:
            assert dev.recv(1.0) is not None
    assert not os.path.lexists(link)


def test_eperm_fault_makes_the_pty_unreadable_to_others():
    with SimTouch(PlaceholderScenario(), 100, faults="eperm") as sim:
        assert stat.S_IMODE(os.stat(sim.pty_path).st_mode) == 0


def test_scheduled_unplug_and_replug(tmp_path):
    link = str(tmp_path / "t")
    with SimTouch(PlaceholderScenario(), 1000, faults="unplug=0.2+0.3", link=link) as sim:
        time.sleep(0.35)
        assert not sim.plugged and not os.path.lexists(link)
        time.sleep(0.3)
        assert sim.plugged and os.path.exists(link) and sim.unplugs == 1


def test_monotonic_clock_makes_device_time_host_time(tmp_path):
    with SimTouch(PlaceholderScenario(), 1000, clock="monotonic", link=str(tmp_path / "t")) as sim:
        with open_device(sim.link) as dev:
            s = dev.recv(1.0)
            s = dev.recv(1.0)
    assert 0 <= s.host_time_ns - s.device_time_ns < 500_000_000  # same epoch; the rest is scheduling


def test_sim_touch_cli_and_device_monitor_json(tmp_path, capsys):
    link = str(tmp_path / "touch")
    env = dict(os.environ)
    proc = subprocess.Popen([sys.executable, "-m", "hapticalign", "sim", "touch", "--pty", "--link", link,
                             "--seed", "3", "--faults", "bitflip=0.05", "--seconds", "20"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/pts/"), proc.stderr.read()
        rc = cli_main(["device", "monitor", link, "--seconds", "1.2", "--json"])
        out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=10)
    assert rc == 0
    for key in ("frames", "rate_hz", "gaps", "crc_failures", "resyncs", "button_events", "connected_s", "reconnects"):
        assert key in out
    # a loaded 2-core CI box can starve the emitter process, so no rate figure is asserted here
    assert out["frames"] > 100 and out["crc_failures"] > 0 and 0.9 < out["connected_s"] < 1.5
    assert proc.returncode == 0


def test_device_monitor_on_nothing_exits_1_with_the_error(tmp_path, capsys):
    rc = cli_main(["device", "monitor", str(tmp_path / "none"), "--seconds", "0.3", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 1 and out["frames"] == 0 and "no such device" in out["last_error"]


def test_sim_touch_cli_rejects_bad_faults(capsys):
    assert cli_main(["sim", "touch", "--pty", "--faults", "gremlins=1"]) == 2
    assert "unknown fault 'gremlins'" in capsys.readouterr().err


def test_udev_rule_lines_are_well_formed():
    """No udevadm here: check each rule line's KEY==/= "value" syntax and the ids it names."""
    import re
    text = (REPO / "systemd" / "99-hapticalign-touch.rules").read_text()
    rules = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    assert len(rules) >= 5
    pair = re.compile(r'^\s*([A-Z_]+(\{[A-Za-z_]+\})?)\s*(==|!=|\+=|=)\s*"([^"]*)"\s*$')
    for ln in rules:
        for part in ln.split(", "):
            assert pair.match(part), f"bad udev key/value: {part!r} in {ln!r}"
        assert 'MODE="0666"' not in ln
    assert any('ATTRS{idVendor}=="2988"' in ln and 'ATTRS{idProduct}=="0302"' in ln for ln in rules)
    assert any('ATTRS{idVendor}=="0301"' in ln for ln in rules)
    assert any('SUBSYSTEM=="hidraw"' in ln for ln in rules)


def test_a_reader_pausing_longer_than_the_pty_buffer_loses_nothing(tmp_path):
    """~40 frames fill a pty; the emitter's backlog bridges a 150 ms pause (150 frames). The reader
    loses nothing the emitter wrote: its gaps are at most the ticks the emitter itself skipped
    (starved for a tick's period, in this process shared with the reader)."""
    with SimTouch(PlaceholderScenario(), 1000, link=str(tmp_path / "t")) as sim:
        with open_device(sim.link, timeout=0.1) as dev:
            first = dev.recv(1.0)
            time.sleep(0.15)
            last = first
            deadline = time.monotonic() + 3.0
            while time.monotonic() < deadline and last.sequence < first.sequence + 400:
                s = dev.recv(0.1)
                last = s or last
            st = dev.stats()
    assert last.sequence >= first.sequence + 400
    assert sim.frames_dropped == 0
    assert st["lost_frames"] <= sim.stats()["ticks_skipped"], (st, sim.stats())
