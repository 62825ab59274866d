"""A page in a real browser (Debian's headless Chromium, driven over its DevTools protocol) runs a
whole calibration through the WebSocket gateway: it connects, publishes the scripted HMD and
fingertip samples, shows the guidance and the final pose, and the test reads them off the page.
Skipped where Chromium is not installed (``apt-get install chromium``)."""
import functools
import http.server
import json
import threading

import numpy as np
import pytest

from support.browser import Chromium
from support.frames import internal_from_app
from hapticalign.sim_devices import xr_frames
from hapticalign.sim_devices.physical import NoiseProfile
from hapticalign.sim_devices.physical.scenario import Scenario
from support.gateway import Station, WsClient, wait_ready
from support.paths import REPO

pytestmark = pytest.mark.timeout(150)
PAGE = REPO / "clients" / "browser" / "index.html"
CHROMIUM = Chromium.find()


def scripted_samples(sc, seed=1):
    """The scenario's headset, as the page will play it: HMD at hmd_rate_hz and fingertip at
    hand_rate_hz over the whole script, openxr convention, each without its t_ns (the page stamps it)."""
    rng = np.random.default_rng(seed)
    out = []

    def pose(p):
        position, quat = xr_frames.app_pose(p, "openxr")     # as an XR runtime writes the scene
        return {"position": position, "orientation": quat}

    for i, t in enumerate(np.arange(0.0, sc.duration_s, 1.0 / sc.noise.hmd_rate_hz)):
        out.append({"t_s": float(t), "key": "xr/hmd", "payload": {**pose(sc.measure_hmd(t, rng)), "seq": i}})
    for i, t in enumerate(np.arange(0.0, sc.duration_s, 1.0 / sc.noise.hand_rate_hz)):
        p, tracked = sc.measure_fingertip(t, rng)
        payload = {**pose(p), "tracked": True, "confidence": 0.9} if tracked else {"tracked": False}
        out.append({"t_s": float(t), "key": "xr/fingertip", "payload": {**payload, "seq": i}})
    out.sort(key=lambda s: s["t_s"])
    return out


def serve_page_dir():
    """The page's folder over HTTP on loopback: the gateway without a token admits pages from this host only."""
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(PAGE.parent))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    return httpd


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium here (Debian: apt-get install chromium)")
def test_a_page_in_headless_chromium_calibrates_through_the_gateway(tmp_path):
    sc = Scenario(9, n_presses=8, noise=NoiseProfile.low(), move_s=(0.5, 0.8))
    st = Station(tmp_path, sc, "[session]\nfinish_count = 8\n")
    browser = probe = httpd = None
    try:
        httpd = serve_page_dir()
        probe = WsClient(st.gateway.url)
        wait_ready(probe, st)     # the daemon reads the Touch (the page alone cannot see the device)
        profile = tmp_path / "chromium"
        profile.mkdir()
        page = f"http://127.0.0.1:{httpd.server_address[1]}/{PAGE.name}?gateway={st.gateway.url}"
        browser = Chromium(CHROMIUM, page, profile)
        conn = "document.getElementById('conn') && document.getElementById('conn').textContent"
        assert browser.wait(f"({conn}) === 'connected'", 20), browser.evaluate(conn)
        n = browser.evaluate(f"hapticalign.load({json.dumps(scripted_samples(sc))})")
        assert n > 500
        # the world starts moving and the page starts playing together (DevTools' round trip apart)
        st.timeline.release()
        assert browser.evaluate("hapticalign.play()") is True
        guidance = browser.wait("document.getElementById('state').textContent === 'collecting' && "
                                "document.getElementById('guidance').textContent", sc.duration_s)
        final = browser.wait("hapticalign.finalPose && document.getElementById('pose').textContent", sc.duration_s + 15)
        # the final pose and the status that says "finished" are two messages: on a busy machine
        # the page may show the one a moment before the other
        browser.wait("document.getElementById('state').textContent === 'finished'", 5)
        errors = browser.evaluate("hapticalign.errors")
        shown = {k: browser.evaluate(f"document.getElementById('{k}').textContent") for k in ("state", "accepted", "rejected")}
        assert final, (shown, errors, probe.get("status")[1]["rejections"])
    finally:
        if browser is not None:
            browser.stop()
        if probe is not None:
            probe.close()
        if httpd is not None:
            httpd.shutdown()
        st.stop()
    assert errors == [] and guidance and len(guidance) > 10, (errors, guidance)
    # on a loaded machine one press may come out stale (the page's timers run late); no more
    assert shown["state"] == "finished" and int(shown["accepted"]) >= 7 and int(shown["rejected"]) <= 1, shown
    pose = json.loads(final)      # what the page shows, read off the page
    assert pose["final"] and pose["n_presses"] == int(shown["accepted"]) and pose["method"] == "geometric"
    # decoded by the frame contract written in the tests: within 6 mm of where the device truly is
    t_est, R_est = internal_from_app(pose["position"], pose["orientation"], "openxr")
    dpos = np.linalg.norm(t_est - sc.truth.translation)
    ang = np.degrees(np.arccos(np.clip((np.trace(R_est.T @ sc.truth.rotation.as_matrix()) - 1) / 2, -1, 1)))
    assert dpos < 0.006 and ang < 2.0   # as test_daemon_integration: the usable press box (issue 19), (dpos, ang)
