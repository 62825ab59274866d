"""Issue 28: a daemon started with no zenoh credentials is locked (docs/service.md, Security).

On a bare ``hapticalign daemon`` any local peer's ``cmd/start`` once got ``ok`` and its XR samples
went into the session. Now such a daemon refuses to start (exit 2, saying why and the two ways
on), so an anonymous zenoh peer gets no reply from ``cmd/*`` and feeds no session; with
``--insecure`` the same peer is admitted, which shows the probe can see a daemon when one is there.
Real processes, real zenoh on loopback.
"""
import json
import os
import subprocess
import sys
import time

import pytest
import zenoh

from hapticalign.zenoh_config import build_config, loopback_endpoint

pytestmark = pytest.mark.timeout(90)
STATION = "bare28"


def _env():
    return {k: v for k, v in os.environ.items() if not k.startswith(("HAPTICALIGN_", "NOTIFY_SOCKET", "WATCHDOG_"))}


def _anonymous_peer():
    """A zenoh peer with no credentials, listening on loopback (a port taken again if another process won it)."""
    for _ in range(10):
        ep = loopback_endpoint()
        try:
            return zenoh.open(build_config(listen=[ep])), ep
        except Exception:
            time.sleep(0.1)
    raise RuntimeError("no loopback port for the anonymous peer")


def _daemon(tmp_path, *args):
    return subprocess.Popen([sys.executable, "-m", "hapticalign", "daemon", *args], cwd=tmp_path, env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _probe(peer, seconds: float) -> tuple[list, bool]:
    """For ``seconds``: cmd/start replies that say ok, and whether the station's liveliness token was seen;
    XR samples are put all the while (a session would take them)."""
    oks, alive = [], False
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        peer.put(f"hapticalign/{STATION}/xr/hmd", b"not json")
        for reply in peer.get(f"hapticalign/{STATION}/cmd/start", timeout=1.0):
            if reply.ok is not None and json.loads(reply.ok.payload.to_bytes()).get("ok"):
                oks.append(reply.ok.payload.to_bytes())
        alive = alive or any(True for _ in peer.liveliness().get(f"hapticalign/{STATION}/alive", timeout=0.3))
    return oks, alive


def test_a_daemon_with_no_options_refuses_to_start_and_says_how_to_go_on(tmp_path):
    d = _daemon(tmp_path)
    out, err = d.communicate(timeout=60)
    assert d.returncode == 2, out + err
    assert "refusing to start" in err and "no credentials" in err and "Traceback" not in err
    assert "--zenoh-config /etc/hapticalign/keys/default/zenoh.json5" in err and "--insecure" in err
    assert not (tmp_path / "records").exists() or not list((tmp_path / "records").glob("*.mcap"))


def test_an_anonymous_peer_gets_no_ok_and_feeds_no_session(tmp_path):
    peer, ep = _anonymous_peer()
    try:
        d = _daemon(tmp_path, "--device", "sim://?seed=3", "--station", STATION, "--connect", ep,
                    "--record-dir", str(tmp_path / "rec"))
        oks, alive = _probe(peer, 4.0)
        out, err = d.communicate(timeout=60)
        assert d.returncode == 2 and "refusing to start" in err, out + err
        assert oks == [] and not alive
        assert not list((tmp_path / "rec").glob("*.mcap")) if (tmp_path / "rec").exists() else True

        # The control: the same peer and probe against the same daemon with --insecure are admitted.
        d = _daemon(tmp_path, "--device", "sim://?seed=3", "--station", STATION, "--connect", ep,
                    "--record-dir", str(tmp_path / "rec"), "--insecure")
        try:
            oks, alive = [], False
            end = time.monotonic() + 40
            while not oks and time.monotonic() < end and d.poll() is None:
                oks, alive = _probe(peer, 1.0)
            assert oks and alive, d.poll()
            st = None
            for reply in peer.get(f"hapticalign/{STATION}/status", timeout=3.0):
                st = json.loads(reply.ok.payload.to_bytes())
            assert st["zenoh"]["authenticated"] is False and st["malformed"]["total"] > 0   # its samples arrived
        finally:
            d.terminate()
            out, err = d.communicate(timeout=30)
        assert "WITHOUT authentication" in out + err
    finally:
        peer.close()
