"""The daemon's zenoh front, from the outside: only its own prefix, commands that cannot reach files
or settings, wildcard queries that cannot fire commands, other stations' keys ignored."""
import json
import time
import uuid

import pytest
import zenoh

from hapticalign.zenoh_config import build_config, loopback_endpoint
from hapticalign.sim_devices.physical.scenario import Scenario
from hapticalign.sim_devices.touch import SimTouch
from support.service import preexec
from support.station_client import StationClient
from support.daemon_process import DaemonProcess

pytestmark = pytest.mark.timeout(90)


def _replies(session, selector, payload=None):
    out = []
    for r in session.get(selector, payload=payload, timeout=3.0):
        if r.ok is not None:
            out.append((str(r.ok.key_expr), json.loads(r.ok.payload.to_bytes())))
        else:
            out.append((None, json.loads(r.err.payload.to_bytes())))
    return out


def test_front_serves_only_its_prefix_and_commands_touch_nothing_else(tmp_path):
    link, ep = tmp_path / "touch", loopback_endpoint()
    station = "f" + uuid.uuid4().hex[:8]
    touch = SimTouch(Scenario(4, n_presses=6), rate_hz=250.0, link=str(link), loop=True).start()
    d = DaemonProcess(tmp_path, device=str(link), endpoint=ep, station=station, preexec_fn=preexec(),
               toml="[session]\nauto_start = false\n")
    c = StationClient(ep, d.prefix)
    try:
        st = c.wait_status(lambda s: s["device"]["connected"], 30, d.proc)
        s = c.session
        # every key the daemon answers or holds a token on is under hapticalign/<station>/
        keys = [k for k, _ in _replies(s, "**") if k]
        assert keys and all(k.startswith(d.prefix + "/") for k in keys), keys
        tokens = [str(r.ok.key_expr) for r in s.liveliness().get("**", timeout=3.0) if r.ok is not None]
        assert tokens == [f"{d.prefix}/alive"]
        # a wildcard query on the command keys fires no command
        for sel in (f"{d.prefix}/cmd/*", f"{d.prefix}/cmd/**", f"{d.prefix}/**"):
            _replies(s, sel)
        time.sleep(0.3)
        assert c.status()["state"] == "idle"
        # commands take no paths and no settings
        for bad in ({"record_dir": str(tmp_path / "elsewhere")}, {"config": {"station": "x"}},
                    {"reason": "x" * 100_000}):
            (key, r), = _replies(s, f"{d.prefix}/cmd/start", payload=json.dumps(bad).encode())
            assert r["ok"] is False and "bad command payload" in r["error"], r
        assert not (tmp_path / "elsewhere").exists()
        st = c.status()
        assert st["malformed"]["by_key"].get(f"{d.prefix}/cmd/start", 0) == 3
        assert st["station"] == station
        # samples for another station are not this daemon's business
        before = st["streams"]["hmd"]["received"], st["malformed"]["total"]
        other = zenoh.open(build_config(connect=[ep]))
        for _ in range(20):
            other.put(f"hapticalign/other{station}/xr/hmd", b"{not json")
        time.sleep(0.5)
        st = c.status()
        assert (st["streams"]["hmd"]["received"], st["malformed"]["total"]) == before
        other.close()
        # a real session: its file is named by the daemon, in the records directory
        assert c.command("start")["ok"]
        c.wait_status(lambda s: s["recording"]["path"], 10, d.proc)
        assert c.command("cancel")["ok"]
        time.sleep(0.5)
        files = sorted(p.name for p in d.records.glob("*"))
        assert files and all(f.startswith(station + "-") and f.endswith(".mcap") for f in files), files
    finally:
        c.close()
        code = d.terminate()
        touch.stop()
    assert code == 0
