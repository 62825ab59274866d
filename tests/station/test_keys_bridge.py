"""`hapticalign keys` writes the keyed link's station key beside the zenoh credentials: 0600, 64
hex digits (32 bytes from the CSPRNG), read as it is by the bridge's C key loader, and kept across
a re-install, where a station keyed before bridge keys existed gets one without new zenoh passwords."""
import grp
import os
import stat
import subprocess
import sys
import time

import numpy as np

from hapticalign.daemon.operator.keys import generate
from hapticalign.zenoh_config import free_tcp_port
from support.bridge import needs_cc, pose_mm, sample_line


def _group():
    return grp.getgrgid(os.getgid()).gr_name


def test_keys_writes_a_bridge_key_only_the_service_reads(tmp_path):
    r = subprocess.run([sys.executable, "-m", "hapticalign", "keys", "--station", "lab1", "--dir", str(tmp_path / "k"),
                        "--group", _group()], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    key = tmp_path / "k" / "bridge.key"
    assert f"wrote {key}" in r.stdout
    assert stat.S_IMODE(key.stat().st_mode) == 0o600
    text = key.read_text()
    assert text.endswith("\n") and len(text.strip()) == 64 and int(text, 16) > 0
    # kept on a re-install; a station from before bridge keys gets one, its zenoh files untouched
    client = (tmp_path / "k" / "client.json5").read_text()
    r = subprocess.run([sys.executable, "-m", "hapticalign", "keys", "--station", "lab1", "--dir", str(tmp_path / "k"),
                        "--group", _group()], capture_output=True, text=True, timeout=60)
    assert f"kept {key}" in r.stdout and key.read_text() == text
    key.unlink()
    generate(tmp_path / "k", "lab1", group=_group())
    assert (tmp_path / "k" / "client.json5").read_text() == client
    assert key.read_text() != text and len(key.read_text().strip()) == 64


@needs_cc
def test_the_bridge_reads_the_key_keys_wrote(tmp_path, bridge):
    paths = generate(tmp_path / "k", "lab1", group=_group())
    traj = tmp_path / "trajectory.txt"
    traj.write_text(sample_line(time.monotonic_ns(), pose_mm(np.eye(3), (0.0, 0.0, 0.0))))
    env = {**os.environ, "HDSTUB_TRAJECTORY": str(traj)}
    bad = tmp_path / "bad.key"
    bad.write_text("not a key\n")
    r = subprocess.run([str(bridge), "--tcp", "127.0.0.1:1", "--key", str(bad)], env=env, capture_output=True, text=True,
                       timeout=20)
    assert r.returncode == 1 and f"the key file {bad} must hold 64 hex digits" in r.stderr
    p = subprocess.Popen([str(bridge), "--tcp", f"127.0.0.1:{free_tcp_port()}", "--key", str(paths["bridge.key"])],
                         env=env, stderr=subprocess.PIPE, text=True)
    time.sleep(0.5)
    assert p.poll() is None
    p.terminate()
    assert p.wait(10) == 0
    assert "readers refused" in p.stderr.read()
