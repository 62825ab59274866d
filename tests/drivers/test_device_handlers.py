"""Device URL schemes added by parts above the driver layer, pyserial's way: a package on
``hapticalign.drivers.url.protocol_handler_packages`` with a ``protocol_<scheme>`` module, found for
a process that never imported it through the ``hapticalign.device_handlers`` entry point."""
import json
import subprocess
import sys
import textwrap

import pytest

from hapticalign.drivers import open_device
from hapticalign.drivers import url as driver_url
from hapticalign.drivers.protocol import encode_frame, frame_from_pose
from hapticalign.core import Pose
from hapticalign.errors import ConfigError

pytestmark = pytest.mark.timeout(120)


def _fresh(code: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code), *args], capture_output=True, text=True, timeout=90)


def test_a_process_that_never_imported_the_simulator_opens_sim_urls_through_the_entry_point():
    r = _fresh("""
        import json, sys
        from importlib.metadata import entry_points
        from hapticalign.drivers import open_device
        before = "hapticalign.sim_devices" in sys.modules
        with open_device("sim://?seed=3&rate=1000") as dev:
            s = dev.recv(2.0)
        eps = {ep.name: ep.value for ep in entry_points(group="hapticalign.device_handlers")}
        print(json.dumps({"before": before, "after": "hapticalign.sim_devices" in sys.modules, "eps": eps,
                          "state": s is not None, "device": type(dev).__module__}))
    """)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["eps"] == {"sim": "hapticalign.sim_devices"}
    assert out["before"] is False and out["after"] is True
    assert out["state"] and out["device"] == "hapticalign.sim_devices.protocol_sim"


def test_the_driver_layer_alone_never_loads_the_simulator():
    r = _fresh("""
        import sys
        import hapticalign.drivers, hapticalign.drivers.url
        from hapticalign.drivers import open_device
        open_device("loop://").shutdown()
        print("hapticalign.sim_devices" in sys.modules)
    """)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "False"


@pytest.mark.parametrize("url, exit_code, text", [
    ("sim://?seed=3", 0, ""),
    ("sim://?speed=3", 2, "unknown option"),
    ("sim://?clock=sundial", 2, "clock must be one of"),
])
def test_config_check_validates_a_sim_url_with_the_handler_it_registers(tmp_path, url, exit_code, text):
    f = tmp_path / "sim.toml"
    f.write_text(f'[device]\nurl = "{url}"\n')
    r = subprocess.run([sys.executable, "-m", "hapticalign", "config", "check", "--no-env", str(f)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == exit_code, r.stdout + r.stderr
    assert text in r.stderr and (exit_code == 0 or "device.url" in r.stderr)


def test_a_package_on_the_list_handles_its_scheme(tmp_path, monkeypatch):
    """A third package, like a pyserial URL-handler package: its protocol_<scheme> module opens the
    URL; here it hands pyserial's loop:// back, so frames written to it come out as states."""
    pkg = tmp_path / "labdevices"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "protocol_bench.py").write_text(textwrap.dedent("""
        from hapticalign.drivers.handler_serial import open_url as _serial
        from hapticalign.errors import DeviceError

        def open_url(url, timeout=0.1, **options):
            return _serial("loop://", timeout, **options)

        def check_url(url):
            if "?" in url:
                raise DeviceError(f"{url}: bench:// takes no options")
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(driver_url, "protocol_handler_packages", ["labdevices"])
    with pytest.raises(ConfigError, match="unknown URL scheme"):
        driver_url.check_url("bench2://x")
    driver_url.check_url("bench://x")
    with pytest.raises(ConfigError, match="device.url: bench://x\\?a=1: bench:// takes no options"):
        driver_url.check_url("bench://x?a=1")
    frame = frame_from_pose(7, 1_000_000, Pose.identity(), 1, 2, None)
    with open_device("bench://x") as dev:
        dev.send(encode_frame(frame))
        s = dev.recv(1.0)
    assert s is not None and s.sequence == 7 and s.buttons == 1
