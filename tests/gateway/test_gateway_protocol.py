"""The gateway's frame parsing, token bucket, exposure rule and zenoh config, without processes."""
import json

import pytest

from hapticalign.daemon.wire.config import load_config
from hapticalign.errors import ConfigError
from hapticalign.gateway import protocol
from hapticalign.gateway.cli import zenoh_config
from hapticalign.gateway.limits import TokenBucket
from hapticalign.gateway.server import check_exposure, is_loopback, resolve_token, split_listen

HMD = {"t_ns": 5, "position": [0.1, 1.5, -0.2], "orientation": [0.0, 0.0, 0.0, 1.0]}


def parse(frame):
    return protocol.parse_frame(frame if isinstance(frame, str) else json.dumps(frame), convention="openxr",
                                max_payload_bytes=16384)


def test_a_put_goes_on_zenoh_as_the_compact_payload_the_daemon_parses():
    put = parse({"op": "put", "key": "xr/hmd", "payload": HMD})
    assert put.key == "xr/hmd" and json.loads(put.payload) == HMD and b" " not in put.payload


@pytest.mark.parametrize("frame, reason", [
    ({"op": "put", "key": "xr/ground_truth", "payload": HMD}, "unknown_key"),      # collect mode only
    ({"op": "put", "key": "sim/truth", "payload": HMD}, "unknown_key"),
    ({"op": "put", "key": "xr/fingertip", "payload": {"t_ns": 1, "tracked": True}}, "schema"),
    ('{"op":"put","key":"xr/hmd","payload":{"t_ns":1,"position":[1e999,0,0],"orientation":[0,0,0,1]}}', "non_finite"),
    ({"op": "put", "key": "xr/hmd", "payload": {**HMD, "orientation": [0.0, 0.0, 0.0, 0.5]}}, "value"),
    ({"op": "put", "key": "xr/hmd"}, "frame"),
    ({"op": "sub", "keys": ["base_pose", "xr/hmd"]}, "unknown_key"),
    ({"op": "sub", "keys": []}, "frame"),
    ({"op": "get", "key": "status", "payload": {"reason": "x"}}, "frame"),
    ({"op": "get", "key": "cmd/start", "payload": {"because": "x"}}, "schema"),
    ({"op": "publish"}, "frame"),
    ([1, 2], "frame"),
    ("[[[[", "not_json"),
])
def test_bad_frames_are_refused_with_their_reason(frame, reason):
    with pytest.raises(protocol.FrameError) as exc:
        parse(frame)
    assert exc.value.reason == reason, str(exc.value)


def test_binary_frames_are_refused():
    with pytest.raises(protocol.FrameError, match="text frame"):
        protocol.parse_frame(b"{}", convention="openxr", max_payload_bytes=16384)


def test_sample_and_reply_frames_inline_the_payload():
    assert json.loads(protocol.sample_frame("status", b'{"state":"idle"}')) == \
        {"op": "sample", "key": "status", "payload": {"state": "idle"}}
    assert json.loads(protocol.reply_frame("cmd/start", 3, err=b'{"error":"no"}')) == \
        {"op": "reply", "key": "cmd/start", "id": 3, "err": {"error": "no"}}


def test_token_bucket_passes_the_burst_then_the_rate():
    now = [0.0]
    b = TokenBucket(10.0, 5, clock=lambda: now[0])
    assert [b.take() for _ in range(7)] == [True] * 5 + [False] * 2
    now[0] = 0.35                       # 3.5 tokens back at 10/s
    assert [b.take() for _ in range(4)] == [True] * 3 + [False]
    assert (b.passed, b.refused) == (8, 3)


def test_exposure_beyond_loopback_needs_a_token(tmp_path):
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.20") and not is_loopback("lab1.local")
    check_exposure("127.0.0.1", "")
    with pytest.raises(ConfigError, match="token is required"):
        check_exposure("0.0.0.0", "")
    check_exposure("0.0.0.0", "t")
    assert split_listen("[::1]:8780") == ("::1", 8780)
    with pytest.raises(ConfigError, match="gateway.listen"):
        split_listen("8780")
    f = tmp_path / "tok"
    f.write_text("")
    cfg = load_config(None, environ={}, flags={"gateway": {"token_file": str(f)}})
    with pytest.raises(ConfigError, match="is empty"):
        resolve_token(cfg.gateway)
    f.write_text("abc\n")
    assert resolve_token(cfg.gateway) == "abc"


def test_gateway_zenoh_session_connects_where_the_daemon_listens_through_the_one_builder(tmp_path):
    cfg = load_config(None, environ={}, flags={"station": "nokeys" + tmp_path.name[-6:],
                                                "zenoh": {"listen": ["tcp/127.0.0.1:7447"]}})
    conf, cred = zenoh_config(cfg)
    assert cred.describe() == "no credentials" and json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]
    # never the daemon's listen endpoints as its own: the builder's loopback default instead
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]
    # credentials are a zenoh client config file, read by the builder as for the operator's commands
    with pytest.raises(ConfigError, match="not found"):
        zenoh_config(cfg, str(tmp_path / "none.json5"))
