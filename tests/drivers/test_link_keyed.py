"""The keyed link between the real bridge (C, built against the HD stub) and the daemon's driver,
on loopback, with the test playing the attacker.

Expected values are written out by hand: the stub reports a stylus at (10, 20, -30) mm, the driver
must give (0.010, 0.020, -0.030) m. The attacker sits on the path (a TCP relay between the daemon
and the bridge, as anyone on a lab LAN could) and injects a forged frame, a frame it altered, a
replayed frame and a frame replayed from an earlier connection; a wrong key and two impostor
bridges (one keyless, one that does not hold the key) are tried. Each must be refused and counted,
and no refused frame may reach a state."""
import os
import socket
import struct
import subprocess
import threading
import time
import zlib

import numpy as np
import pytest

from hapticalign.drivers import DeviceReader, open_device
from hapticalign.drivers.link_auth import HELLO_SIZE, MAGIC, PROOF_SIZE, ANSWER_SIZE
from hapticalign.errors import DeviceError, LinkAuthError
from hapticalign.zenoh_config import free_tcp_port
from support.bridge import needs_cc, pose_mm, sample_line

pytestmark = [needs_cc, pytest.mark.timeout(120)]
RECORD = 96 + 8 + 16     # a frame with both angle groups, the link counter, the tag


def write_key(path, key: bytes):
    path.write_text(key.hex() + "\n")
    os.chmod(path, 0o600)
    return path


@pytest.fixture
def keyed_bridge(bridge, tmp_path):
    """(port, key file, bridge process) serving a resting stylus at (10, 20, -30) mm, keyed."""
    key = write_key(tmp_path / "bridge.key", os.urandom(32))
    traj = tmp_path / "trajectory.txt"
    traj.write_text(sample_line(time.monotonic_ns(), pose_mm(np.eye(3), (10.0, 20.0, -30.0)), joints=(0.1, 0.2, 0.3),
                                gimbal=(-0.4, 0.5, 0.6)))
    port = free_tcp_port()
    log = open(tmp_path / "bridge.log", "w")
    p = subprocess.Popen([str(bridge), "--tcp", f"127.0.0.1:{port}", "--key", str(key)],
                         env={**os.environ, "HDSTUB_TRAJECTORY": str(traj)}, stderr=log)
    log.close()
    end = time.monotonic() + 10
    while True:   # listening? (a bare connect would count as a refused reader: wait for the port instead)
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                s.recv(HELLO_SIZE)
                break
        assert p.poll() is None and time.monotonic() < end, (tmp_path / "bridge.log").read_text()
        time.sleep(0.05)
    yield port, key, p
    if p.poll() is None:
        p.terminate()
    p.wait(10)


def read_states(dev, n):
    out = []
    while len(out) < n:
        s = dev.recv(2.0)
        assert s is not None, dev.stats()
        out.append(s)
    return out


def test_the_c_bridge_and_the_daemon_agree_on_the_keyed_link(keyed_bridge, tmp_path):
    port, key, _ = keyed_bridge
    dev = open_device(f"keyed://127.0.0.1:{port}?key={key}", timeout=0.5)
    try:
        states = read_states(dev, 1000)
    finally:
        dev.shutdown()
    np.testing.assert_allclose(states[-1].position, [0.010, 0.020, -0.030], atol=1e-7)
    np.testing.assert_allclose(states[-1].joints_rad, [0.1, 0.2, 0.3, -0.4, 0.5, 0.6], atol=1e-6)
    assert [s.sequence for s in states] == list(range(states[0].sequence, states[0].sequence + 1000))
    st = dev.stats()
    assert st["forged_frames"] == st["replayed_frames"] == st["crc_failures"] == 0 and st["frames"] >= 1000


class Relay:
    """The attacker on the path: relays the handshake as it is, then the bridge's records one by
    one, and sends ``inject(n, records)``'s bytes after the n-th record of a connection."""

    def __init__(self, bridge_port: int, inject, tamper_first_answer: bool = False):
        self.bridge_port, self.inject = bridge_port, inject
        self.tamper_first_answer = tamper_first_answer
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.connections: list[list[bytes]] = []   # the records seen, per connection
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @staticmethod
    def _exact(sock, n):
        data = b""
        while len(data) < n:
            chunk = sock.recv(n - len(data))
            if not chunk:
                raise EOFError
            data += chunk
        return data

    def _run(self):
        self.server.settimeout(0.2)
        while not self._stop.is_set():
            try:
                daemon, _ = self.server.accept()
            except socket.timeout:
                continue
            records: list[bytes] = []
            self.connections.append(records)
            with daemon, socket.create_connection(("127.0.0.1", self.bridge_port)) as bridge:
                daemon.settimeout(5)
                bridge.settimeout(5)
                try:
                    daemon.sendall(self._exact(bridge, HELLO_SIZE))
                    answer = self._exact(daemon, ANSWER_SIZE)
                    if self.tamper_first_answer and len(self.connections) == 1:
                        answer = answer[:-1] + bytes([answer[-1] ^ 1])   # one bit of the daemon's proof
                    bridge.sendall(answer)
                    daemon.sendall(self._exact(bridge, PROOF_SIZE))
                    while not self._stop.is_set():
                        rec = self._exact(bridge, RECORD)
                        records.append(rec)
                        daemon.sendall(rec + self.inject(len(records), self.connections))
                except (EOFError, OSError):
                    pass

    def close(self):
        self._stop.set()
        self._thread.join(5)
        self.server.close()


def altered(record: bytes, x_mm: float) -> bytes:
    """The record with its position x set to x_mm and the frame's CRC made right again (anyone can
    compute a CRC-32); counter and tag left as they were."""
    frame = bytearray(record[:96])
    struct.pack_into("<f", frame, 4 + 16, x_mm)
    struct.pack_into("<I", frame, 92, zlib.crc32(bytes(frame[2:92])))
    return bytes(frame) + record[96:]


def test_forged_and_replayed_frames_are_refused_and_counted(keyed_bridge):
    port, key, _ = keyed_bridge
    made = {"forged": 0, "replayed": 0}

    def inject(n, connections):
        if len(connections) == 1:
            return b""
        records = connections[-1]
        if n == 100:    # an authentic frame, altered: position x 123 mm, CRC right, old tag
            made["forged"] += 1
            return altered(records[50], 123.0)
        if n == 150:    # made up whole, counter far ahead, a tag of random bytes
            made["forged"] += 1
            return altered(records[60], 124.0)[:96] + struct.pack("<Q", 10**9) + os.urandom(16)
        if n == 200:    # an authentic record sent again: its tag is right, its counter is old
            made["replayed"] += 1
            return records[120]
        if n == 250:    # an authentic record of the earlier connection: another session key
            made["forged"] += 1
            return connections[0][-1]
        return b""

    relay = Relay(port, inject)
    url = f"keyed://127.0.0.1:{relay.port}?key={key}"
    try:
        first = open_device(url, timeout=0.5)     # the earlier connection the attacker records
        read_states(first, 100)
        first.shutdown()
        time.sleep(0.2)
        dev = open_device(url, timeout=0.5)
        states = read_states(dev, 400)
        st = dev.stats()
        dev.shutdown()
    finally:
        relay.close()
    assert made == {"forged": 3, "replayed": 1}
    assert st["forged_frames"] == 3 and st["replayed_frames"] == 1, st
    # nothing refused became a state: every x is the stub's 10 mm, every sequence new and in order
    xs = np.array([s.position[0] for s in states])
    np.testing.assert_allclose(xs, 0.010, atol=1e-7)
    seqs = [s.sequence for s in states]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))


def test_a_wrong_key_is_refused_and_counted_on_both_sides(keyed_bridge, tmp_path):
    port, _, proc = keyed_bridge
    wrong = write_key(tmp_path / "wrong.key", os.urandom(32))
    url = f"keyed://127.0.0.1:{port}?key={wrong}"
    with pytest.raises(LinkAuthError, match="refused: the bridge hung up on our answer: it holds another station key"):
        open_device(url, timeout=0.5)
    # the daemon's reader: refused, counted, tried again, never a frame
    with DeviceReader(url, reconnect_backoff=(0.1, 0.2), ring_seconds=0) as reader:
        end = time.monotonic() + 10
        while reader.stats()["auth_failures"] < 3 and time.monotonic() < end:
            time.sleep(0.05)
        st = reader.stats()
    assert st["auth_failures"] >= 3 and st["frames"] == 0 and not st["connected"], st
    assert "another station key" in st["last_error"]
    proc.terminate()
    assert proc.wait(10) == 0
    log = (tmp_path / "bridge.log").read_text()
    assert "its answer does not prove the station key" in log
    refused = int(log.split(" readers refused")[0].rsplit(", ", 1)[1])
    assert refused >= 4, log


def _impostor(serve):
    """A fake bridge on loopback: ``serve(conn)`` for every connection; its port."""
    server = socket.create_server(("127.0.0.1", 0))

    def run():
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            with conn:
                try:
                    serve(conn)
                except OSError:
                    pass

    threading.Thread(target=run, daemon=True).start()
    return server


def test_impostor_bridges_are_refused_and_counted(tmp_path):
    key = write_key(tmp_path / "bridge.key", os.urandom(32))
    # a keyless bridge (or anyone) sending well-formed frames straight away: a v1 frame's bytes,
    # sync A5 5A, version 1, length 64, written out field by field
    payload = bytes([0, 0, 2, 0]) + struct.pack("<Iq3f9f", 7, 0, 10.0, 20.0, -30.0, 1, 0, 0, 0, 1, 0, 0, 0, 1)
    frame = b"\xa5\x5a\x01\x40" + payload + struct.pack("<I", zlib.crc32(b"\x01\x40" + payload))
    keyless = _impostor(lambda c: (c.sendall(frame * 50), time.sleep(0.5)))
    # one that speaks the handshake but does not hold the key: its proof is made up
    def fake_keyed(c):
        c.sendall(MAGIC + os.urandom(16))
        c.recv(ANSWER_SIZE)
        c.sendall(os.urandom(PROOF_SIZE) + frame * 50)
        time.sleep(0.5)
    faker = _impostor(fake_keyed)
    try:
        with pytest.raises(LinkAuthError, match="stylus frames without a handshake"):
            open_device(f"keyed://127.0.0.1:{keyless.getsockname()[1]}?key={key}")
        with pytest.raises(LinkAuthError, match="proof was not made with the station key"):
            open_device(f"keyed://127.0.0.1:{faker.getsockname()[1]}?key={key}")
        for server in (keyless, faker):
            url = f"keyed://127.0.0.1:{server.getsockname()[1]}?key={key}"
            with DeviceReader(url, reconnect_backoff=(0.1, 0.2), ring_seconds=0) as reader:
                end = time.monotonic() + 10
                while reader.stats()["auth_failures"] < 2 and time.monotonic() < end:
                    time.sleep(0.05)
                st = reader.stats()
            assert st["auth_failures"] >= 2 and st["frames"] == 0, st
    finally:
        keyless.close()
        faker.close()


def test_bad_keyed_urls_and_key_files_name_the_fault(tmp_path, monkeypatch):
    from hapticalign.drivers.url import check_url
    from hapticalign.errors import ConfigError

    key = write_key(tmp_path / "bridge.key", os.urandom(32))
    check_url(f"keyed://127.0.0.1:7700?key={key}")
    with pytest.raises(ConfigError, match="device.url: .*expected keyed://HOST:PORT"):
        check_url(f"keyed://127.0.0.1?key={key}")
    with pytest.raises(ConfigError, match="give the bridge key as the one option"):
        check_url("keyed://127.0.0.1:7700")
    with pytest.raises(ConfigError, match="cannot read the bridge key"):
        check_url(f"keyed://127.0.0.1:7700?key={tmp_path}/absent.key")
    short = tmp_path / "short.key"
    short.write_text("abcd\n")
    os.chmod(short, 0o600)
    with pytest.raises(ConfigError, match="64 hex digits .*holds 4 characters"):
        check_url(f"keyed://127.0.0.1:7700?key={short}")
    os.chmod(key, 0o644)
    with pytest.raises(ConfigError, match="readable by every user: chmod o-r"):
        check_url(f"keyed://127.0.0.1:7700?key={key}")
    with pytest.raises(DeviceError, match="bridge not reachable"):
        os.chmod(key, 0o600)
        open_device(f"keyed://127.0.0.1:{free_tcp_port()}?key={key}")
    # a credential's NAME: the service's $CREDENTIALS_DIRECTORY/NAME
    monkeypatch.delenv("CREDENTIALS_DIRECTORY", raising=False)
    check_url("keyed://127.0.0.1:7700?key=bridge.key")          # the operator cannot read it: not checked
    with pytest.raises(DeviceError, match="names a systemd credential, but .CREDENTIALS_DIRECTORY is not set"):
        open_device("keyed://127.0.0.1:7700?key=bridge.key")
    monkeypatch.setenv("CREDENTIALS_DIRECTORY", str(tmp_path))
    check_url("keyed://127.0.0.1:7700?key=bridge.key")
    with pytest.raises(ConfigError, match=f"{tmp_path}/short.key: a bridge key is 64 hex digits"):
        check_url("keyed://127.0.0.1:7700?key=short.key")


def test_the_daemon_refuses_and_counts_what_the_attacker_sends(keyed_bridge, tmp_path):
    """The daemon as its own process (the station's reader process), on the keyed link through the
    attacker: a handshake it spoiled, then forged and replayed frames every 300 records. Its status
    counts each kind, and the daemon keeps running on the authentic frames."""
    from support.station_client import StationClient
    from support.daemon_process import DaemonProcess

    port, key, _ = keyed_bridge

    def inject(n, connections):
        records = connections[-1]
        if n % 300 == 0:
            return altered(records[n - 100], 123.0) + records[n - 200]
        return b""

    relay = Relay(port, inject, tamper_first_answer=True)
    zport = free_tcp_port()
    daemon = DaemonProcess(tmp_path, device=f"keyed://127.0.0.1:{relay.port}?key={key}", endpoint=f"tcp/127.0.0.1:{zport}",
                    station="lab1", extra=("--no-record",))
    client = None
    try:
        end = time.monotonic() + 30
        while client is None:
            try:
                client = StationClient(f"tcp/127.0.0.1:{zport}", daemon.prefix)
            except Exception:
                assert time.monotonic() < end and daemon.proc.poll() is None, daemon.log_text()[-2000:]
                time.sleep(0.2)
        st = client.wait_status(lambda s: s["device"]["connected"] and s["device"]["stats"].get("forged_frames", 0) >= 3
                                and s["device"]["stats"].get("replayed_frames", 0) >= 3, 40, daemon.proc)
        stats = st["device"]["stats"]
        assert stats["auth_failures"] >= 1, stats                 # the spoiled handshake
        assert stats["frames"] >= 900 and daemon.proc.poll() is None
        assert "proof was not made with the station key" in daemon.log_text() or \
            "hung up on our answer" in daemon.log_text()
    finally:
        if client is not None:
            client.close()
        daemon.terminate()
        relay.close()
