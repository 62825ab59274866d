"""The zenoh front's security: loopback by default, the lab TLS sample accepted by zenoh and enforced.

The mTLS test runs the shipped systemd/zenoh-lab-tls.json5 (only paths, address and port changed)
on loopback with certificates made by openssl for the test: a headset CN may feed xr streams, a
viewer CN may only read, a peer without a client certificate gets nothing through, and keys
outside the station's prefix are dropped."""
import json
import re
import shutil
import subprocess
import time
from pathlib import Path

import pytest
import zenoh

from hapticalign.zenoh_config import LOOPBACK_LISTEN, build_config, free_tcp_port
from support.paths import REPO

ROOT = REPO
SAMPLE = ROOT / "systemd" / "zenoh-lab-tls.json5"
needs_openssl = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed")
pytestmark = pytest.mark.timeout(60)


def _listening_sockets() -> set[tuple[str, str]]:
    """(local address in hex as /proc/net/tcp* shows it, inode) of TCP sockets this process listens on."""
    import os

    inodes = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = set()
    for table in ("/proc/self/net/tcp", "/proc/self/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            f = line.split()
            if f[3] == "0A" and f[9] in inodes:   # 0A: LISTEN
                out.add((f[1].rsplit(":", 1)[0], f[9]))
    return out


def test_default_listens_on_loopback_only_without_scouting():
    conf = build_config()
    assert json.loads(conf.get_json("listen/endpoints")) == [LOOPBACK_LISTEN]
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    before = _listening_sockets()
    s = zenoh.open(conf)
    try:
        new = _listening_sockets() - before
    finally:
        s.close()
    assert new, "the zenoh session listens on nothing"
    assert all(a == "0100007F" for a, _ in new), new   # 127.0.0.1 only, never 0.0.0.0 or ::


def test_sample_is_accepted_by_zenoh_and_is_tls_with_default_deny():
    conf = zenoh.Config.from_file(str(SAMPLE))
    eps = json.loads(conf.get_json("listen/endpoints"))
    assert eps and all(e.startswith("tls/") for e in eps)
    assert json.loads(conf.get_json("transport/link/tls/enable_mtls")) is True
    acl = json.loads(conf.get_json("access_control"))
    assert acl["enabled"] and acl["default_permission"] == "deny"
    for rule in acl["rules"]:
        assert all(k.startswith("hapticalign/lab1/") for k in rule["key_exprs"]), rule
        assert not any("sim/" in k or "ground_truth" in k for k in rule["key_exprs"])
    # and the daemon's own builder takes it with an endpoint override
    conf = build_config(str(SAMPLE), listen=["tls/127.0.0.1:7999"])
    assert json.loads(conf.get_json("listen/endpoints")) == ["tls/127.0.0.1:7999"]


def _certs(d: Path) -> None:
    def run(*args):
        subprocess.run(["openssl", *args], check=True, capture_output=True, cwd=d)

    run("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", "ca-key.pem",
        "-out", "ca.pem", "-days", "2", "-subj", "/CN=lab-ca")
    for cn in ("localhost", "hololens-lab1", "lab-viewer"):
        run("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", f"{cn}-key.pem",
            "-out", f"{cn}.csr", "-subj", f"/CN={cn}")
        (d / f"{cn}.ext").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n"
                                     "keyUsage=digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n")
        run("x509", "-req", "-in", f"{cn}.csr", "-CA", "ca.pem", "-CAkey", "ca-key.pem", "-CAcreateserial",
            "-out", f"{cn}.pem", "-days", "2", "-extfile", f"{cn}.ext")


def _client(d: Path, port: int, cn: str | None):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("connect/endpoints", json.dumps([f"tls/localhost:{port}"]))
    tls = {"root_ca_certificate": str(d / "ca.pem")}
    if cn is not None:
        tls.update(enable_mtls=True, connect_private_key=str(d / f"{cn}-key.pem"), connect_certificate=str(d / f"{cn}.pem"))
    conf.insert_json5("transport/link/tls", json.dumps(tls))
    return zenoh.open(conf)


@needs_openssl
def test_lab_tls_sample_enforces_mtls_and_access_control(tmp_path):
    _certs(tmp_path)
    port = free_tcp_port()
    text = SAMPLE.read_text()
    text = text.replace("/etc/hapticalign/tls/lab-ca.pem", str(tmp_path / "ca.pem"))
    text = text.replace("/etc/hapticalign/tls/daemon-key.pem", str(tmp_path / "localhost-key.pem"))
    text = text.replace("/etc/hapticalign/tls/daemon-cert.pem", str(tmp_path / "localhost.pem"))
    text = re.sub(r"tls/192\.0\.2\.10:7447", f"tls/127.0.0.1:{port}", text)
    conf_file = tmp_path / "zenoh.json5"
    conf_file.write_text(text)
    got: dict[str, list] = {}

    def sink(sample):
        got.setdefault(str(sample.key_expr), []).append(sample.payload.to_bytes())

    station = zenoh.open(build_config(str(conf_file)))
    subs = [station.declare_subscriber(k, sink) for k in
            ("hapticalign/lab1/xr/hmd", "hapticalign/lab1/sim/truth", "hapticalign/other/xr/hmd")]
    status_pub = station.declare_publisher("hapticalign/lab1/status")
    clients = []
    try:
        headset = _client(tmp_path, port, "hololens-lab1")
        viewer = _client(tmp_path, port, "lab-viewer")
        anonymous = _client(tmp_path, port, None)
        clients = [headset, viewer, anonymous]
        seen_status = []
        viewer_sub = viewer.declare_subscriber("hapticalign/lab1/status", lambda s: seen_status.append(s.payload.to_bytes()))
        end = time.monotonic() + 15
        while time.monotonic() < end and not (got.get("hapticalign/lab1/xr/hmd") and seen_status):
            headset.put("hapticalign/lab1/xr/hmd", b"headset")
            status_pub.put(b"status")
            time.sleep(0.1)
        assert got.get("hapticalign/lab1/xr/hmd"), "the headset's stream never arrived over mTLS"
        assert seen_status, "the viewer never received status"
        for _ in range(10):
            headset.put("hapticalign/lab1/sim/truth", b"forged truth")
            headset.put("hapticalign/other/xr/hmd", b"other station")
            viewer.put("hapticalign/lab1/xr/hmd", b"viewer")
            anonymous.put("hapticalign/lab1/xr/hmd", b"anonymous")
            time.sleep(0.05)
        time.sleep(0.5)
        assert set(got["hapticalign/lab1/xr/hmd"]) == {b"headset"}
        assert "hapticalign/lab1/sim/truth" not in got and "hapticalign/other/xr/hmd" not in got
        viewer_sub.undeclare()
    finally:
        for c in clients:
            c.close()
        for s in subs:
            s.undeclare()
        station.close()
