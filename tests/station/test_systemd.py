"""The service unit passes systemd-analyze verify and rates at an exposure of 3.0 or lower.

Runs where systemd-analyze exists (it does on the lab workstations and on CI); the unit's
ExecStart points at the install location, so the test verifies a copy pointing at this checkout's
console script.
"""
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from support.paths import REPO

ROOT = REPO
UNIT = ROOT / "systemd" / "hapticalign@.service"
ANALYZE = shutil.which("systemd-analyze")
needs_analyze = pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze not installed on this machine")


def _instance(tmp_path: Path) -> Path:
    script = Path(sys.executable).with_name("hapticalign")
    text = UNIT.read_text().replace("/opt/hapticalign/bin/hapticalign", str(script))
    out = tmp_path / "hapticalign@lab1.service"
    out.write_text(text)
    return out


@needs_analyze
def test_unit_verifies(tmp_path):
    res = subprocess.run([ANALYZE, "verify", str(_instance(tmp_path))], capture_output=True, text=True)
    problems = [line for line in (res.stdout + res.stderr).splitlines() if "hapticalign@" in line]
    assert res.returncode == 0 and not problems, res.stdout + res.stderr


@needs_analyze
def test_unit_exposure_at_most_3(tmp_path):
    res = subprocess.run(
        [ANALYZE, "security", "--offline=yes", "--threshold=30", str(_instance(tmp_path))],
        capture_output=True,
        text=True,
    )
    match = re.search(r"Overall exposure level for \S+: ([0-9.]+)", res.stdout + res.stderr)
    assert match, res.stdout + res.stderr
    assert float(match.group(1)) <= 3.0, match.group(0)
    assert res.returncode == 0


def test_unit_is_notify_with_watchdog_and_hardening():
    text = UNIT.read_text()
    for line in (
        "Type=notify",
        "Restart=on-failure",
        "NoNewPrivileges=yes",
        "ProtectSystem=strict",
        "DynamicUser=yes",
        "StateDirectory=hapticalign/%i",
        "DevicePolicy=closed",
    ):
        assert line in text.splitlines(), line
    assert re.search(r"^WatchdogSec=\d+", text, re.M)


def test_unit_does_not_loop_on_a_config_error_and_stops_fast():
    text = UNIT.read_text()
    lines = text.splitlines()
    assert "RestartPreventExitStatus=2" in lines           # hapticalign exits 2 on a ConfigError
    stop = int(re.search(r"^TimeoutStopSec=(\d+)", text, re.M).group(1))
    watchdog = int(re.search(r"^WatchdogSec=(\d+)", text, re.M).group(1))
    assert stop <= 5 and watchdog >= 4                    # the daemon pings every quarter interval
    assert "ExecReload=/bin/kill -HUP $MAINPID" in lines
    assert "IPAddressAllow=localhost" in lines and "IPAddressDeny=any" in lines


def test_unit_environment_is_the_soaks():
    """The soak launches the daemon with the unit's malloc setting, so its RSS figures are the service's."""
    from hapticalign.bench.soak_procs import DAEMON_ENV

    env = dict(line.split("=", 2)[1:] for line in UNIT.read_text().splitlines() if line.startswith("Environment="))
    assert env.get("MALLOC_ARENA_MAX") == "2"
    assert all(env.get(k) == v for k, v in DAEMON_ENV.items()), (env, DAEMON_ENV)


def test_make_install_files_stages_unit_rule_and_config(tmp_path):
    make = shutil.which("make")
    if make is None:
        pytest.skip("make not installed")
    root = tmp_path / "root"
    res = subprocess.run([make, "-s", "install-files", f"DESTDIR={root}", "STATION=lab1", "SVC_PREFIX=/srv/ha"],
                         cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
    unit = (root / "etc/systemd/system/hapticalign@.service").read_text()
    assert "ExecStart=/srv/ha/bin/hapticalign daemon --config /etc/hapticalign/%i.toml" in unit
    assert "ExecStart=/srv/ha/bin/hapticalign_bridge" in (root / "etc/systemd/system/hapticalign-bridge@.service").read_text()
    assert (root / "etc/systemd/system/hapticalign-bridge@.socket").is_file()
    assert (root / "etc/udev/rules.d/99-hapticalign-touch.rules").is_file()
    assert "hapticalign-bridge@lab1.service" in (root / "etc/udev/rules.d/99-hapticalign-lab1.rules").read_text()
    assert (root / "usr/local/bin/hapticalign").readlink() == Path("/srv/ha/bin/hapticalign")   # on PATH
    conf = root / "etc/hapticalign/lab1.toml"
    # the defaults, reading the bridge's socket
    shipped = (ROOT / "systemd/hapticalign.toml").read_text()
    assert conf.read_text() == shipped.replace('\nurl = ""\n', '\nurl = "unix:///run/hapticalign/lab1/touch.sock"\n')
    assert conf.read_text() != shipped
    assert (root / "etc/hapticalign/zenoh-lab-tls.json5.sample").is_file()
    assert (root / "srv/ha/share/doc/hapticalign/service.md").is_file()
    # an edited station file survives a re-install
    conf.write_text('[device]\nurl = "/dev/hapticalign-touch"\n')
    res = subprocess.run([make, "-s", "install-files", f"DESTDIR={root}", "STATION=lab1", "SVC_PREFIX=/srv/ha"],
                         cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0 and "hapticalign-touch" in conf.read_text()
