"""The daemon as its unit runs it, where this machine allows (root, unshare, setpriv): a private
/tmp (PrivateTmp=yes), an unprivileged uid, no groups but the bridge socket's (DynamicUser=yes,
SupplementaryGroups=hapticalign), the station's keys from a credentials folder only it may read
(LoadCredential=). The bridge (against the HD stub) serves a socket as hapticalign-bridge@.socket
makes it: under /run, root:<group>, 0660.

The recipe's route works; the two routes the issue found broken do not: a socket under /tmp is
not there for the daemon, and without the socket's group it is refused."""
import grp
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from hapticalign.daemon.operator.keys import generate
from hapticalign.zenoh_config import build_config, free_tcp_port
from support.bridge import needs_cc, pose_mm, sample_line
from support.paths import REPO

SERVICE_UID = 65534   # stands in for the dynamic user


def _sandbox_ok() -> bool:
    if os.geteuid() != 0 or not shutil.which("unshare") or not shutil.which("setpriv") or not os.access("/run", os.W_OK):
        return False
    r = subprocess.run(["unshare", "--mount", "--propagation", "private", "sh", "-c", "mount -t tmpfs tmpfs /tmp"],
                       capture_output=True, timeout=20)
    return r.returncode == 0


def _under_tmp(path) -> bool:
    return Path(os.path.realpath(path)).is_relative_to("/tmp")


# The unit's private /tmp hides whatever lies under the host's /tmp, as it would hide a service
# installed there (the recipe installs under /opt). A checkout or venv under /tmp (where CI may
# clone) is bound back into the private /tmp at its own path, as an install elsewhere would be seen.
_UNDER_TMP = sorted({str(p) for p in (REPO, Path(sys.prefix).resolve())
                     if _under_tmp(p)})

pytestmark = [needs_cc, pytest.mark.timeout(180),
              pytest.mark.skipif(not _sandbox_ok(), reason="needs root, unshare --mount and setpriv (the unit's sandbox)")]


def _free_gid() -> int:
    used = {g.gr_gid for g in grp.getgrall()}
    return next(g for g in range(64990, 60000, -1) if g not in used)


@pytest.fixture
def station(tmp_path):
    run = Path(tempfile.mkdtemp(prefix="hapticalign-test-", dir="/run"))
    os.chmod(run, 0o755)                                   # DirectoryMode=0755
    yield run
    shutil.rmtree(run, ignore_errors=True)


def _serve(bridge, sock: Path, tmp_path: Path, gid: int):
    traj = tmp_path / "trajectory.txt"
    traj.write_text(sample_line(time.monotonic_ns(), pose_mm(np.eye(3), (1.0, 2.0, 3.0))))
    p = subprocess.Popen([str(bridge), "--listen", str(sock)], env={**os.environ, "HDSTUB_TRAJECTORY": str(traj)},
                         stderr=subprocess.DEVNULL)
    end = time.monotonic() + 10
    while not sock.exists():
        assert time.monotonic() < end and p.poll() is None
        time.sleep(0.02)
    os.chown(sock, 0, gid)                                 # SocketUser=root, SocketGroup=hapticalign
    os.chmod(sock, 0o660)                                  # SocketMode=0660
    return p


def _daemon(run: Path, tmp_path: Path, url: str, groups: list[int]):
    """hapticalign daemon in a private /tmp, as SERVICE_UID with only ``groups``; (process, client config)."""
    port = free_tcp_port()
    keys = tmp_path / "keys"
    generate(keys, "lab1", port=port, group=grp.getgrgid(os.getgid()).gr_name)
    creds = run / "credentials"                            # LoadCredential=: the service user's, 0400
    creds.mkdir(mode=0o700)
    for name in ("zenoh.json5", "zenoh-users"):
        shutil.copy(keys / name, creds / name)
        os.chown(creds / name, SERVICE_UID, -1)
        os.chmod(creds / name, 0o400)
    os.chown(creds, SERVICE_UID, -1)
    records = run / "records"                              # StateDirectory=, 0750
    records.mkdir(mode=0o750)
    os.chown(records, SERVICE_UID, SERVICE_UID)
    conf = run / "lab1.toml"
    conf.write_text(f'[device]\nurl = "{url}"\n')
    os.chmod(conf, 0o644)
    groups_arg = ["--groups", ",".join(map(str, groups))] if groups else ["--clear-groups"]
    hold = run / "hold"                                    # this checkout, when under /tmp, kept across the tmpfs
    binds_out = " && ".join(f"mkdir -p {hold}/{i} && mount --bind {p} {hold}/{i}" for i, p in enumerate(_UNDER_TMP))
    binds_in = " && ".join(f"mkdir -p {p} && mount --bind {hold}/{i} {p}" for i, p in enumerate(_UNDER_TMP))
    inner = " ".join([
        *([binds_out, "&&"] if binds_out else []),
        "mount -t tmpfs -o mode=1777 tmpfs /tmp &&", *([binds_in, "&&"] if binds_in else []),
        "exec setpriv", f"--reuid {SERVICE_UID} --regid {SERVICE_UID}",
        *groups_arg, "--inh-caps=-all --bounding-set=-all --no-new-privs",
        sys.executable, "-m hapticalign daemon", f"--config {conf} --station lab1 --record-dir {records}",
        f"--zenoh-config {creds / 'zenoh.json5'}"])
    log = open(tmp_path / "daemon.log", "w")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("HAPTICALIGN_", "NOTIFY_SOCKET"))}
    p = subprocess.Popen(["unshare", "--mount", "--propagation", "private", "sh", "-c", inner], stdout=log,
                         stderr=subprocess.STDOUT, env={**env, "PYTHONDONTWRITEBYTECODE": "1", "HOME": "/"})
    log.close()
    return p, keys / "client.json5"


def _status(proc, client: Path, tmp_path: Path, pred, timeout=40.0) -> dict:
    end = time.monotonic() + timeout
    session = None
    last = None
    try:
        while time.monotonic() < end:
            assert proc.poll() is None, (tmp_path / "daemon.log").read_text()[-3000:]
            if session is None:
                try:
                    session = zenoh.open(build_config(client))
                except Exception:
                    time.sleep(0.3)
                    continue
            for r in session.get("hapticalign/lab1/status", timeout=2.0):
                if r.ok is not None:
                    last = json.loads(r.ok.payload.to_bytes())
            if last is not None and pred(last):
                return last
            time.sleep(0.3)
    finally:
        if session is not None:
            session.close()
    raise AssertionError(f"status never matched: {last and last['device']}\n" + (tmp_path / "daemon.log").read_text()[-3000:])


def _stop(*procs):
    for p in procs:
        if p.poll() is None:
            p.terminate()
        p.wait(15)


def test_the_recipe_route_reaches_the_bridge_as_the_units_user(bridge, station, tmp_path):
    gid = _free_gid()
    sock = station / "touch.sock"
    b = _serve(bridge, sock, tmp_path, gid)
    d, client = _daemon(station, tmp_path, f"unix://{sock}", [gid])
    try:
        st = _status(d, client, tmp_path, lambda s: s["device"]["connected"])
        assert st["zenoh"]["authenticated"] is True
        # the process really is the unit's identity: unprivileged, only the socket's group
        ids = {ln.split(":")[0]: ln.split()[1:] for ln in Path(f"/proc/{d.pid}/status").read_text().splitlines()
               if ln.startswith(("Uid:", "Groups:"))}
        assert ids["Uid"][0] == str(SERVICE_UID) and ids["Groups"] == [str(gid)]
    finally:
        _stop(d, b)


def test_a_socket_under_tmp_is_not_there_for_the_daemon(bridge, station, tmp_path):
    gid = _free_gid()
    sock = tmp_path / "touch.sock"                          # what the old recipe did: /tmp on the host
    b = _serve(bridge, sock, tmp_path, gid)
    d, client = _daemon(station, tmp_path, f"unix://{sock}", [gid])
    try:
        st = _status(d, client, tmp_path, lambda s: "no such device" in str(s["device"].get("reason")))
        assert st["device"]["connected"] is False
    finally:
        _stop(d, b)


def test_without_the_sockets_group_the_daemon_is_refused(bridge, station, tmp_path):
    gid = _free_gid()
    sock = station / "touch.sock"
    b = _serve(bridge, sock, tmp_path, gid)
    d, client = _daemon(station, tmp_path, f"unix://{sock}", [])
    try:
        st = _status(d, client, tmp_path, lambda s: "permission denied" in str(s["device"].get("reason")))
        assert st["device"]["connected"] is False and "SupplementaryGroups=hapticalign" in st["device"]["reason"]
    finally:
        _stop(d, b)
