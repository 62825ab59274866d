"""Daemon configuration: precedence defaults < TOML < environment < flags; errors name the key."""
import pytest

from hapticalign.daemon.wire.config import DaemonConfig, describe, load_config, to_toml
from hapticalign.errors import ConfigError


def write(tmp_path, text):
    p = tmp_path / "hapticalign.toml"
    p.write_text(text)
    return p


def test_defaults_without_file_or_env():
    cfg = load_config(environ={})
    assert cfg.station == "default" and cfg.prefix == "hapticalign/default"
    assert cfg.xr.world_convention == "openxr" and cfg.xr.hand_lag_ms == 40.0
    assert cfg.capture.min_separation_m == pytest.approx(0.032)
    assert cfg.session.method == "geometric"


def test_precedence_file_then_env_then_flags(tmp_path):
    p = write(tmp_path, 'station = "lab1"\n[xr]\nhand_lag_ms = 30\n[session]\nfinish_count = 8\n')
    cfg = load_config(p, environ={})
    assert (cfg.station, cfg.xr.hand_lag_ms, cfg.session.finish_count) == ("lab1", 30.0, 8)
    cfg = load_config(p, environ={"HAPTICALIGN_XR_HAND_LAG_MS": "55", "HAPTICALIGN_STATION": "lab2"})
    assert (cfg.station, cfg.xr.hand_lag_ms) == ("lab2", 55.0)
    cfg = load_config(p, environ={"HAPTICALIGN_STATION": "lab2"}, flags={"station": "lab3", "zenoh": {"listen": ["tcp/127.0.0.1:7000"]}})
    assert cfg.station == "lab3" and cfg.zenoh.listen == ["tcp/127.0.0.1:7000"]


def test_config_file_from_environment(tmp_path):
    p = write(tmp_path, 'station = "fromenv"\n')
    assert load_config(environ={"HAPTICALIGN_CONFIG": str(p)}).station == "fromenv"


@pytest.mark.parametrize("text, key", [
    ('statoin = "x"\n', "statoin"),
    ('[xr]\nhand_lag = 3\n', "xr.hand_lag"),
    ('[xr]\nhand_lag_ms = "forty"\n', "xr.hand_lag_ms"),
    ('[xr]\nhand_lag_ms = -5\n', "xr.hand_lag_ms"),
    ('[capture]\nmax_speed_m_s = 0\n', "capture.max_speed_m_s"),
    ('[xr]\nworld_convention = "ros"\n', "xr.world_convention"),
    ('[session]\nfinish_count = 7\nmin_presses = 8\n', "session.finish_count"),
    ('[session]\nauto_start = 1\n', "session.auto_start"),
    ('[zenoh]\nconnect = "tcp/1.2.3.4:7447"\n', "zenoh.connect"),
    ('xr = 3\n', "xr"),
    ('station = "a/b"\n', "station"),
])
def test_bad_values_name_the_key(tmp_path, text, key):
    with pytest.raises(ConfigError) as e:
        load_config(write(tmp_path, text), environ={})
    assert key in str(e.value)


def test_bad_environment_names_the_variable():
    with pytest.raises(ConfigError, match="HAPTICALIGN_XR_NOPE"):
        load_config(environ={"HAPTICALIGN_XR_NOPE": "1"})
    with pytest.raises(ConfigError, match="xr.hand_lag_ms"):
        load_config(environ={"HAPTICALIGN_XR_HAND_LAG_MS": "soon"})
    cfg = load_config(environ={"HAPTICALIGN_RECORDING_ENABLED": "false", "HAPTICALIGN_ZENOH_CONNECT": "tcp/127.0.0.1:1,tcp/127.0.0.1:2"})
    assert cfg.recording.enabled is False and cfg.zenoh.connect == ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"]


def test_unreadable_or_broken_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "missing.toml", environ={})
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(write(tmp_path, "station = \n"), environ={})


def test_printed_config_reads_back_identical(tmp_path):
    cfg = load_config(environ={}, flags={"station": "s1", "zenoh": {"connect": ["tcp/127.0.0.1:9"]}, "xr": {"world_convention": "unity"}})
    again = load_config(write(tmp_path, to_toml(cfg)), environ={})
    assert again == cfg
    # and the text is TOML as the standard library reads it, with the values given above
    import tomllib

    doc = tomllib.loads(to_toml(cfg))
    assert doc["station"] == "s1" and doc["zenoh"]["connect"] == ["tcp/127.0.0.1:9"]
    assert doc["xr"]["world_convention"] == "unity"


def test_every_setting_documented():
    rows = describe()
    assert len(rows) > 30
    assert all(doc and len(doc) > 5 for _, _, doc in rows)
    assert {k for k, _, _ in rows} >= {"station", "device.url", "xr.hand_lag_ms", "capture.window_ms", "session.sigma_target_mm"}
    assert DaemonConfig().to_dict()["capture"]["stale_ms"] == 150.0
