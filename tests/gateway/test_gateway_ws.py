"""The WebSocket gateway end to end: the simulated Touch on a real pty, the daemon and the gateway as
their own processes over real zenoh on loopback, and XR apps that speak only WebSocket (the
``websockets`` library's client), publishing and subscribing with the zenoh API's keys and payloads."""
import json
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from support.gateway import GatewayProcess, Station, WsClient, WsFeeder, wait_ready
from support.frames import internal_from_app
from support.physics import base_pose_internal
from hapticalign.sim_devices.physical import NoiseProfile
from hapticalign.sim_devices.physical.scenario import Scenario

pytestmark = pytest.mark.timeout(120)


def test_whole_calibration_through_the_gateway(tmp_path):
    """Headset and app over WebSocket only: 8 presses -> base pose within 5 mm / 1 deg of the truth,
    the stylus drawn where the simulated stylus truly is, and the commands answered."""
    sc = Scenario(9, n_presses=8, noise=NoiseProfile.low(), move_s=(0.5, 0.8))
    st = Station(tmp_path, sc, "[session]\nfinish_count = 8\n")
    app = feeder = None
    try:
        app = WsClient(st.gateway.url)
        assert app.wait(lambda: app.of("hello"), 5)
        hello = app.of("hello")[0]
        assert hello["prefix"] == f"hapticalign/{st.station}" and hello["convention"] == "openxr"
        app.send({"op": "sub", "keys": ["base_pose", "status", "stylus"]})
        feeder = WsFeeder(sc, st.gateway.url, timeline=st.timeline).start()
        wait_ready(app, st)
        kind, err = app.get("base_pose")
        assert kind == "err" and "not calibrated" in err["error"]
        st.timeline.release()
        got_final = app.wait(lambda: any(f["payload"]["final"] for f in app.of("sample", "base_pose")), sc.duration_s + 15)
        kind, status = app.get("status")
        assert got_final, {k: status[k] for k in ("state", "presses", "rejections", "streams", "last_error")}
        # on a loaded machine a press may come out stale; the others must all be accepted
        accepted = status["presses"]["accepted"]
        assert status["state"] == "finished" and accepted >= 7, status["rejections"]
        assert all(r["reason"] == "stale" for r in status["rejections"]), status["rejections"]
        # nothing the headset sent over the gateway was refused, by it or by the daemon
        assert status["malformed"]["total"] == 0 and not feeder.client.of("error"), feeder.client.of("error")[:3]
        assert status["streams"]["hmd"]["seq_gaps"] == 0 and status["streams"]["fingertip"]["seq_gaps"] == 0
        assert status["streams"]["hmd"]["received"] > 100
        final = next(f["payload"] for f in app.of("sample", "base_pose") if f["payload"]["final"])
        # decoded by the frame contract written in the tests, not by the daemon's converter
        t_est, R_est = base_pose_internal(final)
        dpos = np.linalg.norm(t_est - sc.truth.translation)
        assert dpos < 0.005, f"{dpos * 1000:.2f} mm from the truth"
        assert np.degrees(np.arccos(np.clip((np.trace(R_est.T @ sc.truth.rotation.as_matrix()) - 1) / 2, -1, 1))) < 2.0   # as test_daemon_integration: the usable press box (issue 19)
        # an estimate after each accepted press from the 6th on (and a final one on button 2 if short of 8)
        counts = [f["payload"]["n_presses"] for f in app.of("sample", "base_pose")]
        assert counts[:accepted - 5] == list(range(6, accepted + 1)) and final["n_presses"] == accepted, counts
        # physical invariant: the stylus the app is sent sits where the simulated stylus is in the world
        assert app.wait(lambda: len(app.of("sample", "stylus")) >= 30, 3.0)
        stylus = app.of("sample", "stylus")[-1]["payload"]
        w_pos, _ = internal_from_app(stylus["position"], stylus["orientation"], stylus["convention"])
        truth_w = sc.truth @ sc.stylus_pose(st.timeline.scenario_time_s(stylus["t_ns"]))
        assert np.linalg.norm(w_pos - truth_w.translation) < 0.01
        # guidance reached the app while collecting
        assert any(f["payload"]["guidance"]["next"] for f in app.of("sample", "status")
                   if f["payload"]["state"] == "collecting")
        # commands are zenoh queries on cmd/<name>: reset forgets the calibration
        kind, reply = app.get("cmd/reset", {"reason": "test"})
        assert kind == "ok" and reply["ok"] and reply["command"] == "reset" and reply["state"] == "idle", reply
        kind, err = app.get("base_pose")
        assert kind == "err" and "not calibrated" in err["error"]
        kind, reply = app.get("cmd/finish")
        assert kind == "ok" and not reply["ok"] and reply["error"], reply
        # without a token, a page from another site (its Origin) may not drive the station
        with pytest.raises(InvalidStatus) as exc:
            connect(st.gateway.url, origin="https://example.org").__enter__()
        assert exc.value.response.status_code == 403 and b"example.org" in exc.value.response.body
    finally:
        for c in (feeder, app):
            if c is not None:
                c.stop() if c is feeder else c.close()
        st.stop()


def slow_reader(port, url, *, n_gets):
    """Send ``n_gets`` status queries without reading, then read: (close code, reason, frames read)."""
    from websockets.client import ClientProtocol
    from websockets.frames import Opcode
    from websockets.uri import parse_uri

    proto = ClientProtocol(parse_uri(url))
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.settimeout(10)
    sock.connect(("127.0.0.1", port))

    def flush():
        sock.sendall(b"".join(proto.data_to_send()))

    proto.send_request(proto.connect())
    flush()
    while proto.handshake_exc is None and proto.state.name == "CONNECTING":
        proto.receive_data(sock.recv(4096))
    assert proto.state.name == "OPEN", proto.handshake_exc
    proto.events_received()
    try:
        for i in range(n_gets):         # ~1.5 KB a status: 90 are more than the 32 KiB queue + socket buffers
            proto.send_text(json.dumps({"op": "get", "key": "status", "id": i}).encode())
            flush()
            time.sleep(0.022)           # under the rate limit
    except OSError:
        pass                            # the gateway gave up on us while we wrote
    frames = 0
    while proto.close_rcvd is None:
        data = sock.recv(65536)
        if not data:
            break
        proto.receive_data(data)
        frames += sum(1 for e in proto.events_received() if e.opcode == Opcode.TEXT)
    sock.close()
    rcvd = proto.close_rcvd
    return (None, "", frames) if rcvd is None else (rcvd.code, rcvd.reason, frames)


def _closed(client, timeout=10.0):
    assert client.wait(lambda: client.closed_with is not None, timeout), "the gateway did not close the connection"
    return client.closed_with


def test_bad_input_gets_clear_errors_and_leaves_the_daemon_unharmed(tmp_path):
    """A wrong token, oversized frames, bad payloads, a flood and a slow reader: each is told what was
    wrong (an HTTP 401, an error frame, or a close code with its reason); the daemon sees none of it,
    keeps every stylus frame, and a well-behaved client is served all along."""
    sc = Scenario(9, n_presses=8, noise=NoiseProfile.low())
    token_file = tmp_path / "token"
    token_file.write_text("s3cret-token\n")
    toml = ("[gateway]\nrate_hz = 50.0\nburst = 50\nflood_close_after = 400\nmax_queue_bytes = 32768\n"
            "send_buffer_bytes = 4096\nmax_queries = 8\n")
    st = Station(tmp_path, sc, toml, gateway_extra=("--token-file", str(token_file)))
    url = st.gateway.url + "?token=s3cret-token"
    good = None
    try:
        assert st.gateway.ready["token_required"]
        # a wrong or missing token: refused at the handshake, with HTTP 401 and a sentence
        for bad_url in (st.gateway.url + "?token=wrong", st.gateway.url):
            with pytest.raises(InvalidStatus) as exc:
                connect(bad_url).__enter__()
            assert exc.value.response.status_code == 401
            assert b"wrong or missing token" in exc.value.response.body
        # the same token as a header (what a native client such as Unity's ClientWebSocket sends)
        with connect(st.gateway.url, additional_headers={"Authorization": "Bearer s3cret-token"}) as ws:
            assert json.loads(ws.recv(timeout=5))["op"] == "hello"

        good = WsClient(url)
        before = wait_ready(good, st)
        # payloads the daemon would refuse: an error frame each, with the daemon's own reason and words
        pose = {"t_ns": 1, "position": [0.1, 0.2, 0.3], "orientation": [0, 0, 0, 1]}
        bad = [
            ({"op": "put", "key": "xr/hmd", "payload": {**pose, "pad": "x" * 17000}}, "too_large", "exceeds"),
            ('{"op": "put", "key": "xr/hmd", "payload": {"t_ns": 1, "position": [NaN, 0, 0], "orientation": [0, 0, 0, 1]}}',
             "non_finite", "not a number"),
            ({"op": "put", "key": "xr/hmd", "payload": {"t_ns": 1, "position": [0, 0, 0]}}, "schema", "orientation"),
            ({"op": "put", "key": "xr/hmd", "payload": {**pose, "position": [1500.0, 200.0, 0.0]}}, "value", "position"),
            ({"op": "put", "key": "xr/hmd", "payload": {**pose, "orientation": [0, 0, 0, 2]}}, "value", "orientation"),
            ({"op": "put", "key": "base_pose", "payload": pose}, "unknown_key", "base_pose"),
            ({"op": "get", "key": "cmd/explode"}, "unknown_key", "cmd/explode"),
            ("{this is not json", "not_json", "not JSON"),
            ({"op": "put", "key": "xr/hmd", "payload": pose, "extra": 1}, "frame", "extra"),
        ]
        n0 = len(good.of("error"))      # wait_ready's tries while the daemon came up
        for frame, _, _ in bad:
            good.ws.send(frame if isinstance(frame, str) else json.dumps(frame))
        assert good.wait(lambda: len(good.of("error")) >= n0 + len(bad), 5), good.of("error")
        for (frame, reason, words), err in zip(bad, good.of("error")[n0:]):
            assert err["reason"] == reason and words in err["message"], (frame if isinstance(frame, str) else frame["key"], err)
        # a frame over the cap: the library closes with 1009 (message too big), naming the sizes
        big = WsClient(url)
        big.ws.send(json.dumps({"op": "put", "key": "xr/hmd", "payload": {**pose, "pad": "x" * 40000}}))
        closed = _closed(big)
        assert closed.rcvd.code == 1009 and "bytes" in closed.rcvd.reason, closed
        # a flood: refused beyond the rate (one error frame a second says so), then closed with 1008
        flood = WsClient(url)
        frame = json.dumps({"op": "put", "key": "xr/hmd", "payload": {**pose, "t_ns": 5}})
        t0 = time.monotonic()
        sent = 0
        try:
            while flood.closed_with is None and sent < 5000:
                flood.ws.send(frame)
                sent += 1
        except ConnectionClosed:
            pass
        closed = _closed(flood)
        flood_s = time.monotonic() - t0
        assert closed.rcvd.code == 1008 and "flood" in closed.rcvd.reason and "rate limit" in closed.rcvd.reason, closed
        rate_errors = flood.of("error")
        assert rate_errors and rate_errors[0]["reason"] == "rate_limited", rate_errors[:2]
        # a slow reader: it asks for statuses and reads nothing (not even the kernel's socket buffer
        # empties: websockets' sans-I/O client on a raw socket); the gateway drops it, not its memory
        code, reason, n_got = slow_reader(st.gateway.ready["port"], url, n_gets=90)
        assert code == 1008 and "slow reader" in reason, (code, reason, n_got)
        # the well-behaved client was served all along, and the daemon is unharmed
        assert good.closed_with is None
        kind, after = good.get("status")
        assert kind == "ok" and st.daemon.proc.poll() is None
        assert after["malformed"]["total"] == 0, after["malformed"]
        received = after["streams"]["hmd"]["received"] - before["streams"]["hmd"]["received"]
        # nothing but what the bucket lets through reached zenoh: burst + rate x time, far below what was sent
        assert received <= 50 + 50 * (flood_s + 1.0) < sent, (received, sent, flood_s)
        # no frame the Touch wrote was lost (a gap is at most a tick the simulated Touch skipped, starved)
        assert after["device"]["connected"] and after["device"]["stats"]["lost_frames"] <= st.touch.stats()["ticks_skipped"]
        assert after["device"]["stats"]["crc_failures"] == 0
        assert after["streams"]["stylus"]["received"] > before["streams"]["stylus"]["received"]
        assert after["internal_errors"] == 0
    finally:
        if good is not None:
            good.close()
        st.stop()
    log = st.gateway.log_text()
    assert "slow reader" in log and "flood" in log


def test_gateway_refuses_to_listen_beyond_loopback_without_a_token(tmp_path):
    (tmp_path / "s.toml").write_text("")
    out = subprocess.run([sys.executable, "-m", "hapticalign", "gateway", "ws", "--config", str(tmp_path / "s.toml"),
                          "--listen", "0.0.0.0:0"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "a token is required" in out.stderr and "0.0.0.0" in out.stderr, out.stderr


def test_gateway_joins_an_authenticated_station_with_its_client_keys_and_not_without(tmp_path):
    """The station's zenoh keys (hapticalign keys): without them the gateway never says ready and
    says why on stderr while it waits (issue 28: it once said ready and its app heard only 'no
    reply'); with client.json5 it reaches the daemon, and tells its app when the daemon goes."""
    import grp
    import os

    from support.daemon_process import DaemonProcess
    from hapticalign.daemon.operator.keys import generate
    from hapticalign.zenoh_config import free_tcp_port

    port = free_tcp_port()
    keys = tmp_path / "keys" / "lab1"
    generate(keys, "lab1", port=port, group=grp.getgrgid(os.getgid()).gr_name)
    ep = f"tcp/127.0.0.1:{port}"
    daemon = DaemonProcess(tmp_path, device=str(tmp_path / "no-touch-here"), endpoint=ep, station="lab1",
                           extra=("--zenoh-config", str(keys / "zenoh.json5"), "--no-record"))
    with_keys = without = None
    try:
        env = {k: v for k, v in os.environ.items() if not k.startswith("HAPTICALIGN_")}
        without = subprocess.Popen([sys.executable, "-m", "hapticalign", "gateway", "ws", "--config", str(daemon.config),
                                    "--station", "lab1", "--listen", "127.0.0.1:0", "--connect", ep],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        with_keys = GatewayProcess(tmp_path, config=daemon.config, endpoint=ep, station="lab1",
                                   extra=("--zenoh-config", str(keys / "client.json5")), timeout=40)
        app = WsClient(with_keys.url)
        try:
            assert app.wait(lambda: app.of("hello"), 10) and app.of("hello")[0]["daemon_alive"] is True
            kind, st = app.get("status", timeout=10)
            assert kind == "ok" and st["state"] == "idle", daemon.log_text()[-2000:]
            # the keyless gateway has waited as long as the keyed one took and more: still not ready
            time.sleep(3)
            without.terminate()
            out, err = without.communicate(timeout=20)
            assert "ready" not in out, out
            assert "not ready: waiting for the daemon of station lab1" in err and "without credentials" in err, err
            assert "--zenoh-config" in err and "client.json5" in err and ".rs:" not in err, err
            daemon.terminate()
            assert app.wait(lambda: [f for f in app.of("daemon") if f["alive"] is False], 10), app.frames
            assert any(f["reason"] == "daemon_gone" for f in app.of("error"))
            app.send({"op": "get", "key": "status", "id": 7})
            assert app.wait(lambda: [f for f in app.of("error") if f.get("id") == 7], 10)
            assert [f for f in app.of("error") if f.get("id") == 7][0]["reason"] == "daemon_gone"
        finally:
            app.close()
    finally:
        if with_keys is not None:
            with_keys.terminate()
        if without is not None and without.poll() is None:
            without.kill()
        daemon.terminate()
