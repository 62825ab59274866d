"""`hapticalign config check`, the shipped default file, and what SIGHUP may change."""
import json
import os
import subprocess
import sys

import pytest

from hapticalign.daemon.wire.config import DaemonConfig, describe, load_config
from hapticalign.daemon.operator.config_cli import check_file, defaults_text
from hapticalign.daemon.service.config_reload import RELOADABLE, apply_reload, flatten
from hapticalign.errors import ConfigError
from support.paths import REPO

ROOT = REPO
DEFAULT_FILE = ROOT / "systemd" / "hapticalign.toml"


class Result:
    def __init__(self, returncode, stdout, stderr):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


@pytest.fixture
def cli(capsys, monkeypatch):
    """The console script's own main(), in this process (one real subprocess run is below)."""
    from hapticalign.cli import main

    def run(*args, env=None):
        for k in [k for k in os.environ if k.startswith("HAPTICALIGN_")]:
            monkeypatch.delenv(k)
        for k, v in (env or {}).items():
            monkeypatch.setenv(k, v)
        capsys.readouterr()
        code = main(list(args))
        out = capsys.readouterr()
        return Result(code, out.out, out.err)

    return run


def test_console_script_check_runs(tmp_path):
    res = subprocess.run([sys.executable, "-m", "hapticalign", "config", "check", str(DEFAULT_FILE), "--no-env"],
                         capture_output=True, text=True)
    assert res.returncode == 0 and "valid" in res.stdout and "device.url is empty" in res.stderr


def test_shipped_default_file_documents_every_setting_with_its_default():
    text = DEFAULT_FILE.read_text()
    assert text == defaults_text(), "systemd/hapticalign.toml is stale: hapticalign config defaults > systemd/hapticalign.toml"
    assert flatten(load_config(DEFAULT_FILE, environ={})) == flatten(DaemonConfig())
    for key, _default, doc in describe():
        assert doc in text, key
        assert f"\n{key.split('.')[-1]} = " in text, key


def test_check_prints_the_effective_configuration_with_env_over_file(tmp_path, cli):
    f = tmp_path / "lab1.toml"
    f.write_text('[device]\nurl = "/dev/hapticalign-touch"\n[capture]\nwindow_ms = 80.0\n')
    env = {"HAPTICALIGN_CAPTURE_WINDOW_MS": "60"}
    res = cli("config", "check", str(f), "--json", env=env)
    assert res.returncode == 0, res.stderr
    eff = json.loads(res.stdout)
    assert eff["device.url"] == "/dev/hapticalign-touch" and eff["capture.window_ms"] == 60.0
    res = cli("config", "check", str(f), "--no-env", env=env)
    assert res.returncode == 0 and "window_ms = 80.0" in res.stdout and "valid" in res.stdout


@pytest.mark.parametrize("body, named", [
    ("[capture]\nwindwo_ms = 5\n", "capture.windwo_ms"),
    ("[capture]\nwindow_ms = \"wide\"\n", "capture.window_ms"),
    ("[capture]\nwindow_ms = -3.0\n", "capture.window_ms"),
    ("[session]\nmin_presses = 8\nfinish_count = 7\n", "session.finish_count"),
    ("[zenoh]\nconfig_file = \"/nonexistent/z.json5\"\n", "zenoh.config_file"),
    ("station = \"a/b\"\n", "station"),
    ("[device\n", "not valid TOML"),
])
def test_check_names_the_bad_key(tmp_path, body, named, cli):
    f = tmp_path / "bad.toml"
    f.write_text(body)
    res = cli("config", "check", str(f), "--no-env")
    assert res.returncode == 2 and named in res.stderr, res.stderr
    assert res.stdout == ""


def test_check_warns_about_an_open_listener_without_tls(tmp_path):
    f = tmp_path / "open.toml"
    f.write_text('[device]\nurl = "/dev/x"\n[zenoh]\nlisten = ["tcp/0.0.0.0:7447"]\n')
    cfg, warns = check_file(str(f), environ={})
    assert any("not loopback" in w and "zenoh-lab-tls.json5" in w for w in warns)
    f.write_text('[device]\nurl = "/dev/x"\n[zenoh]\nlisten = ["tcp/127.0.0.1:7447"]\n')
    assert check_file(str(f), environ={})[1] == []


def test_reload_applies_safe_settings_in_place_and_keeps_the_rest():
    live = DaemonConfig()
    capture_section = live.capture
    new = DaemonConfig()
    new.capture.window_ms = 70.0
    new.session.finish_count = 8
    new.recording.dir = "/var/lib/hapticalign/x"
    new.station = "other"
    new.zenoh.listen = ["tcp/0.0.0.0:7447"]
    new.session.method = "network"
    res = apply_reload(live, new)
    assert live.capture is capture_section and live.capture.window_ms == 70.0   # same object: Capturer sees it
    assert live.session.finish_count == 8 and live.recording.dir == "/var/lib/hapticalign/x"
    assert live.station == "default" and live.zenoh.listen == [] and live.session.method == "geometric"
    assert set(res.needs_restart) == {"station", "zenoh.listen", "session.method"}
    assert "needs a restart" in res.summary() and "capture.window_ms=70.0" in res.summary()
    assert apply_reload(live, load_config(None, environ={"HAPTICALIGN_CONFIG": str(DEFAULT_FILE)})).summary() != ""


def test_reloadable_keys_exist():
    assert RELOADABLE <= set(flatten(DaemonConfig()))


def test_docs_list_every_setting_with_its_default():
    from hapticalign.daemon.operator.config_cli import settings_table

    text = (ROOT / "docs" / "service.md").read_text()
    begin, end = "<!-- settings:begin -->\n", "<!-- settings:end -->"
    assert text[text.index(begin) + len(begin):text.index(end)] == settings_table(), \
        "docs/service.md settings table is stale: hapticalign config defaults --markdown"


def test_reloader_validates_the_whole_file_before_changing_anything(tmp_path):
    from hapticalign.daemon.service.config_reload import reloader

    f = tmp_path / "s.toml"
    f.write_text("[capture]\nwindow_ms = 90.0\n")
    live = load_config(f, environ={})
    reload = reloader(live, lambda: load_config(f, environ={}))
    f.write_text("[capture]\nwindow_ms = 70.0\nstale_ms = -5.0\n")
    with pytest.raises(ConfigError, match="capture.stale_ms"):
        reload()
    assert live.capture.window_ms == 90.0
    f.write_text("[capture]\nwindow_ms = 70.0\n")
    assert reload() == "applied capture.window_ms=70.0" and live.capture.window_ms == 70.0
    assert reload() == "no change"
