"""A device URL that can never open is a configuration error (exit 2, naming the key) in
`hapticalign config check` and at daemon start; a device that is merely absent is waited for."""
import subprocess
import sys
import time

import pytest

from hapticalign.zenoh_config import loopback_endpoint

pytestmark = pytest.mark.timeout(60)

# Impossible whatever is plugged in: an unknown scheme, hex ids that are not hex, a socket without
# a port, a relative unix socket, a path option no transport knows.
IMPOSSIBLE = ["bogus://x", "hid://zz:yy", "hid://2988", "socket://127.0.0.1", "unix://relative/touch.sock",
              "/dev/ttyACM0?speed=fast"]


def _hapticalign(*args, env=None, timeout=30):
    return subprocess.run([sys.executable, "-m", "hapticalign", *args], capture_output=True, text=True, timeout=timeout,
                          env=env)


@pytest.mark.parametrize("url", IMPOSSIBLE)
def test_config_check_refuses_an_impossible_url_naming_the_key(tmp_path, url):
    f = tmp_path / "lab1.toml"
    f.write_text(f'[device]\nurl = "{url}"\n')
    r = _hapticalign("config", "check", "--no-env", str(f))
    assert r.returncode == 2, r.stdout + r.stderr
    assert "device.url" in r.stderr and url.split("?")[0].split("://")[-1][:4] in r.stderr, r.stderr


@pytest.mark.parametrize("url", ["/dev/hapticalign-touch-not-plugged", "unix:///run/hapticalign/lab1/touch.sock",
                                 "hid://2988:0302", "socket://127.0.0.1:7450", "/dev/pts/9?read_period_ms=2",
                                 "keyed://192.0.2.10:7700?key=bridge.key"])
def test_config_check_accepts_a_possible_url_even_if_absent(tmp_path, url):
    f = tmp_path / "lab1.toml"
    f.write_text(f'[device]\nurl = "{url}"\n')
    r = _hapticalign("config", "check", "--no-env", str(f))
    assert r.returncode == 0, r.stderr


@pytest.mark.parametrize("url", ["bogus://x", "hid://zz:yy"])
def test_daemon_exits_2_at_start_on_an_impossible_url(tmp_path, url):
    t0 = time.monotonic()
    r = _hapticalign("daemon", "--device", url, "--listen", loopback_endpoint(), "--no-record", "--station", "t16")
    assert r.returncode == 2, r.stdout + r.stderr
    assert "device.url" in r.stderr
    assert time.monotonic() - t0 < 20   # it stops at once, it does not wait for the device


def test_daemon_exits_2_on_an_impossible_url_from_the_environment(tmp_path):
    import os

    env = {k: v for k, v in os.environ.items() if not k.startswith("HAPTICALIGN_")}
    env["HAPTICALIGN_DEVICE_URL"] = "bogus://x"
    r = _hapticalign("daemon", "--listen", loopback_endpoint(), "--no-record", "--station", "t16", env=env)
    assert r.returncode == 2 and "HAPTICALIGN_DEVICE_URL" in r.stderr and "device.url" in r.stderr, r.stderr


def test_daemon_waits_for_an_absent_device(tmp_path):
    from support.station_client import StationClient
    from support.daemon_process import DaemonProcess

    ep = loopback_endpoint()
    d = DaemonProcess(tmp_path, device=str(tmp_path / "not-plugged-yet"), endpoint=ep, station="t16w", extra=("--no-record",))
    c = None
    try:
        c = StationClient(ep, d.prefix)
        st = c.wait_status(lambda s: s["device"]["connected"] is False, 20, proc=d.proc)
        assert d.proc.poll() is None
        assert "not-plugged-yet" in st["device"]["url"]
    finally:
        if c is not None:
            c.close()
        d.terminate()


def test_config_check_warns_that_the_unit_cannot_see_a_device_under_tmp(tmp_path):
    f = tmp_path / "lab1.toml"
    f.write_text('[device]\nurl = "unix:///tmp/touch-out.sock"\n')
    r = _hapticalign("config", "check", "--no-env", str(f))
    assert r.returncode == 0 and "PrivateTmp" in r.stderr, r.stderr
    f.write_text('[device]\nurl = "unix:///run/hapticalign/lab1/touch.sock"\n')
    r = _hapticalign("config", "check", "--no-env", str(f))
    assert r.returncode == 0 and "PrivateTmp" not in r.stderr, r.stderr


def test_config_check_warns_about_unauthenticated_frames_from_the_network(tmp_path):
    f = tmp_path / "lab1.toml"
    f.write_text('[device]\nurl = "socket://192.0.2.10:7700"\n')
    r = _hapticalign("config", "check", "--no-env", str(f))
    assert r.returncode == 0 and "unauthenticated frames across the network" in r.stderr and "keyed://" in r.stderr, r.stderr
    for url in ("socket://127.0.0.1:7700", "keyed://192.0.2.10:7700?key=bridge.key"):
        f.write_text(f'[device]\nurl = "{url}"\n')
        r = _hapticalign("config", "check", "--no-env", str(f))
        assert r.returncode == 0 and "unauthenticated" not in r.stderr, r.stderr
