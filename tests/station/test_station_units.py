"""The shipped units, rules and install hold to the station recipe (docs/service.md, README):

  Touch --USB--> hapticalign-bridge@S.service (OpenHaptics; groups dialout, plugdev; no network)
        --frames--> /run/hapticalign/S/touch.sock (hapticalign-bridge@S.socket: root:hapticalign 0660)
        --unix://--> hapticalign@S.service (group hapticalign; zenoh keys through LoadCredential)

Statically: every route the recipe documents is reachable under each unit's sandbox (PrivateTmp,
ProtectSystem, ProtectHome, DeviceAllow, ReadWritePaths, RuntimeDirectory, IPAddressAllow,
RestrictAddressFamilies, SupplementaryGroups, file modes), from the files `make install` stages.
Then `systemd-analyze verify` and `security` (at most 2.0) for both services where installed.
"""
import re
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from hapticalign.daemon.operator.keys import KEYS_ROOT, daemon_config
from support.paths import REPO

ROOT = REPO
SYSTEMD = ROOT / "systemd"
ANALYZE = shutil.which("systemd-analyze")
STATION = "lab1"


def unit(name: str) -> dict[str, list[str]]:
    """KEY -> every value it is given (repeatable keys keep their order), %i = STATION."""
    out: dict[str, list[str]] = {}
    for line in (SYSTEMD / name).read_text().splitlines():
        line = line.strip()
        if not line or line.startswith(("#", ";", "[")):
            continue
        key, _, value = line.partition("=")
        out.setdefault(key.strip(), []).append(value.strip().replace("%i", STATION))
    return out


def words(u: dict, key: str) -> list[str]:
    return [w for v in u.get(key, []) for w in v.split()]


def one(u: dict, key: str) -> str:
    assert len(u.get(key, [])) == 1, (key, u.get(key))
    return u[key][0]


DAEMON, BRIDGE, SOCKET = unit("hapticalign@.service"), unit("hapticalign-bridge@.service"), unit("hapticalign-bridge@.socket")
HIDDEN_BY_SANDBOX = ("/tmp/", "/var/tmp/", "/home/", "/root/", "/run/user/")   # PrivateTmp=, ProtectHome=


@pytest.fixture(scope="module")
def staged(tmp_path_factory):
    """`make install-groups install-files install-keys` into a staging root (the recipe's install)."""
    import grp
    import os

    make = shutil.which("make")
    if make is None:
        pytest.skip("make not installed")
    root = tmp_path_factory.mktemp("root")
    group = grp.getgrgid(os.getgid()).gr_name
    res = subprocess.run([make, "-s", "install-groups", "install-files", "install-keys", f"DESTDIR={root}",
                          f"STATION={STATION}", f"HAPTICALIGN={Path(sys.executable).with_name('hapticalign')}",
                          f"KEYS_GROUP={group}"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    return root


def test_the_daemon_reaches_the_bridges_socket_under_its_sandbox(staged):
    sock = one(SOCKET, "ListenStream")
    assert sock == f"/run/hapticalign/{STATION}/touch.sock"
    # the installed station file reads exactly that socket, and config check accepts it
    conf = staged / "etc/hapticalign" / f"{STATION}.toml"
    assert f'url = "unix://{sock}"' in conf.read_text().splitlines()
    r = subprocess.run([sys.executable, "-m", "hapticalign", "config", "check", "--no-env", str(conf)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    # not in a place the daemon's sandbox replaces or hides
    assert one(DAEMON, "PrivateTmp") == "yes" and not sock.startswith(HIDDEN_BY_SANDBOX)
    assert "InaccessiblePaths" not in DAEMON and "TemporaryFileSystem" not in DAEMON
    # ProtectSystem=strict makes /run read-only for the daemon: connecting needs no write to the
    # file system (the kernel checks write permission on the socket inode, not the mount), and
    # the daemon owns nothing there: no RuntimeDirectory= that would replace the socket's folder
    assert "RuntimeDirectory" not in DAEMON and "RuntimeDirectory" not in BRIDGE
    assert not any(p.startswith("/run/hapticalign") for p in words(DAEMON, "ReadWritePaths"))
    # who may connect: the socket's group, rw; the folder lets anyone traverse to it
    mode = int(one(SOCKET, "SocketMode"), 8)
    assert mode & 0o060 == 0o060 and mode & 0o007 == 0
    assert int(one(SOCKET, "DirectoryMode"), 8) & 0o001
    assert one(SOCKET, "SocketGroup") in words(DAEMON, "SupplementaryGroups")
    assert "AF_UNIX" in words(DAEMON, "RestrictAddressFamilies")
    # that group exists on an installed station
    sysusers = (staged / "usr/lib/sysusers.d/hapticalign.conf").read_text().split("\n")
    assert f"g {one(SOCKET, 'SocketGroup')} -" in sysusers
    # and the daemon's unit starts with the socket
    assert f"hapticalign-bridge@{STATION}.socket" in words(DAEMON, "Wants") + words(DAEMON, "Requires")
    assert f"hapticalign-bridge@{STATION}.service" == one(SOCKET, "Service")


def test_the_touch_belongs_to_the_bridge_not_the_daemon(staged):
    rules = (staged / "etc/udev/rules.d/99-hapticalign-touch.rules").read_text()
    station_rules = (staged / f"etc/udev/rules.d/99-hapticalign-{STATION}.rules").read_text()
    active = [ln for ln in (rules + station_rules).splitlines() if ln.strip() and not ln.startswith("#")]
    touch_tty = [ln for ln in active if 'SUBSYSTEM=="tty"' in ln and 'ATTRS{idVendor}=="2988"' in ln and "GROUP=" in ln]
    assert touch_tty and all('GROUP="dialout"' in ln and 'MODE="0660"' in ln for ln in touch_tty)
    hid = [ln for ln in active if 'SUBSYSTEM=="hidraw"' in ln]
    assert hid and all('GROUP="plugdev"' in ln for ln in hid)
    wants = re.findall(r'SYSTEMD_WANTS}\+="([^"]+)"', "\n".join(active))
    assert wants and set(wants) == {f"hapticalign-bridge@{STATION}.service"}   # hotplug starts the bridge only
    # the bridge's unit may open those nodes
    assert {"dialout", "plugdev"} <= set(words(BRIDGE, "SupplementaryGroups"))
    assert one(BRIDGE, "DevicePolicy") == "closed"
    allowed = {v.split()[0] for v in BRIDGE["DeviceAllow"]}
    assert {"char-ttyACM", "char-hidraw", "char-usb_device"} <= allowed
    assert all(v.split()[1] == "rw" for v in BRIDGE["DeviceAllow"])
    # the daemon is not in the Touch's groups: it cannot open the Touch's closed protocol port
    assert not {"dialout", "plugdev"} & set(words(DAEMON, "SupplementaryGroups"))
    # the bridge needs no network: its output is the socket systemd passes (LISTEN_FDS)
    assert one(BRIDGE, "PrivateNetwork") == "yes" and words(BRIDGE, "RestrictAddressFamilies") == ["AF_UNIX"]
    assert f"hapticalign-bridge@{STATION}.socket" in words(BRIDGE, "Requires")
    assert one(BRIDGE, "Restart") == "always" and one(BRIDGE, "StartLimitIntervalSec") == "0"


def test_the_daemon_gets_the_station_keys_and_only_loopback(staged):
    creds = dict(v.split(":", 1) for v in DAEMON["LoadCredential"])
    keydir = KEYS_ROOT / STATION
    assert creds == {"zenoh.json5": str(keydir / "zenoh.json5"), "zenoh-users": str(keydir / "zenoh-users")}
    assert "--zenoh-config %d/zenoh.json5" in one(DAEMON, "ExecStart")
    # the daemon's zenoh config names its dictionary relative to itself: both land in %d
    assert daemon_config(STATION, 7447, "x")["transport"]["auth"]["usrpwd"]["dictionary_file"] == "zenoh-users"
    # the staged keys: the service's secrets 0600 root, the XR group's client file 0640
    staged_keys = staged / "etc/hapticalign/keys" / STATION
    assert stat.S_IMODE(staged_keys.stat().st_mode) == 0o750
    for name, mode in (("zenoh.json5", 0o600), ("zenoh-users", 0o600), ("client.json5", 0o640)):
        assert stat.S_IMODE((staged_keys / name).stat().st_mode) == mode, name
    # zenoh listens on loopback, which is all the unit's IP filter admits
    endpoints = daemon_config(STATION, 7447, "x")["listen"]["endpoints"]
    assert all(e.startswith("tcp/127.0.0.1:") for e in endpoints)
    assert DAEMON["IPAddressDeny"] == ["any"] and DAEMON["IPAddressAllow"] == ["localhost"]
    # hapticalign on PATH for the operator
    assert (staged / "usr/local/bin/hapticalign").is_symlink()


def _instances(tmp_path: Path) -> list[Path]:
    """The units with ExecStart pointing at this checkout's programs (verify checks they exist)."""
    script = Path(sys.executable).with_name("hapticalign")
    out = []
    for name in ("hapticalign@.service", "hapticalign-bridge@.service", "hapticalign-bridge@.socket"):
        text = (SYSTEMD / name).read_text().replace("/opt/hapticalign/bin/hapticalign_bridge", "/bin/true")
        text = text.replace("/opt/hapticalign/bin/hapticalign", str(script))
        p = tmp_path / name.replace("@.", f"@{STATION}.")
        p.write_text(text)
        out.append(p)
    return out


@pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze not installed on this machine")
def test_units_verify_and_rate_at_most_2(tmp_path):
    units = _instances(tmp_path)
    res = subprocess.run([ANALYZE, "verify", *map(str, units)], capture_output=True, text=True, timeout=120)
    problems = [ln for ln in (res.stdout + res.stderr).splitlines() if "hapticalign" in ln]
    assert res.returncode == 0 and not problems, res.stdout + res.stderr
    for u in units[:2]:
        res = subprocess.run([ANALYZE, "security", "--offline=yes", "--threshold=20", str(u)], capture_output=True,
                             text=True, timeout=120)
        m = re.search(r"Overall exposure level for \S+: ([0-9.]+)", res.stdout + res.stderr)
        assert m and float(m.group(1)) <= 2.0 and res.returncode == 0, res.stdout[-2000:] + res.stderr


@pytest.mark.skipif(shutil.which("cc") is None or shutil.which("make") is None, reason="no C compiler or make")
def test_make_install_bridge_builds_the_sdk_target_and_installs_it(tmp_path):
    """`make install` builds the bridge with the SDK's `make bridge` (-lHD from OH_LIB); here the HD
    stub stands in for the SDK's headers and library."""
    from support.bridge import BRIDGE_DIR, build_stub_bridge

    build_stub_bridge(tmp_path / "stub")                      # the stub libHD.so, as the SDK's lib
    root = tmp_path / "root"
    res = subprocess.run(["make", "-s", "install-bridge", f"DESTDIR={root}", "SVC_PREFIX=/srv/ha",
                          f"OH_INCLUDE={BRIDGE_DIR / 'hdstub'}", f"OH_LIB={tmp_path / 'stub' / 'hdstub'}",
                          f"BRIDGE_BUILD={tmp_path / 'build'}"], cwd=ROOT, capture_output=True, text=True, timeout=180)
    assert res.returncode == 0, res.stdout + res.stderr
    installed = root / "srv/ha/bin/hapticalign_bridge"
    assert installed.is_file() and stat.S_IMODE(installed.stat().st_mode) == 0o755
    # without the SDK it says so and installs nothing
    res = subprocess.run(["make", "-s", "install-bridge", f"DESTDIR={tmp_path / 'root2'}", "OH_INCLUDE=/nonexistent"],
                         cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and "no OpenHaptics SDK" in res.stdout and not (tmp_path / "root2").exists()
