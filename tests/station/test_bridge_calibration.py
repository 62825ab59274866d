"""A whole calibration through the real bridge binary into the daemon, as on a station.

The physical-setup simulator's scripted user is written out as the HD stub's trajectory (stylus
pose as OpenHaptics reports it: column-major, mm; buttons; joint and gimbal angles) on the host
clock, and the simulated headset publishes the same world on the same clock through the station's
credentials (client.json5). The bridge (built against the stub) serves its socket, the daemon
(its own process, with the station's zenoh.json5) reads unix://<socket>. Between two presses the
stub reports HD_COMM_ERROR (the Touch unplugged): the bridge exits 3, is started again as systemd
would, and the daemon finishes the same session. Physical invariant: the estimated T_W_D lies
within a few centimetres and degrees of the simulator's true placement.
"""
import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from hapticalign.daemon.operator.keys import generate
from hapticalign.zenoh_config import free_tcp_port
from support.bridge import needs_cc, sample_line, scenario_samples
from support.daemon_process import DaemonProcess
from support.station_client import open_as_client

pytestmark = [needs_cc, pytest.mark.timeout(240)]
RATE_HZ = 500          # trajectory records; the stub holds each until the next (the bridge runs at 1 kHz)
LEAD_S = 10.0          # the daemon and the bridge come up before the scripted user starts


def _trajectory(samples, release_ns: int, fault_ns: int) -> str:
    lines = [sample_line(release_ns + int(t * 1e9), T, joints=j[:3], gimbal=j[3:], buttons=b) for t, T, j, b in samples]
    lines.append(f"error {fault_ns} 0x0302\n")             # HD_COMM_ERROR: the Touch unplugged
    return "".join(lines)


def test_calibration_through_the_bridge_survives_an_unplug(tmp_path, bridge):
    from hapticalign.sim_devices.physical.noise import NoiseProfile
    from hapticalign.sim_devices.physical.scenario import Scenario
    from hapticalign.sim_devices.timeline import Timeline
    from hapticalign.sim_devices.xr import SimHeadset

    scenario = Scenario(1, placement="desk", n_presses=8, noise=NoiseProfile.low())
    press = scenario.press_times_s
    # the unplug: in the widest gap between presses 2..5, so no press falls into the outage
    gaps = [(press[i + 1] - press[i], i) for i in range(1, 4)]
    _, i = max(gaps)
    t_fault = (press[i] + press[i + 1]) / 2 + 0.1
    samples = scenario_samples(scenario, RATE_HZ)
    release_ns = time.monotonic_ns() + int(LEAD_S * 1e9)
    traj = tmp_path / "trajectory.txt"
    traj.write_text(_trajectory(samples, release_ns, release_ns + int(t_fault * 1e9)))
    assert time.monotonic_ns() < release_ns - 6e9, "writing the trajectory took too long"

    port = free_tcp_port()
    keys = tmp_path / "keys"
    import grp

    generate(keys, "lab1", port=port, group=grp.getgrgid(os.getgid()).gr_name)
    sock = tmp_path / "run" / "touch.sock"
    sock.parent.mkdir()
    env = {**os.environ, "HDSTUB_TRAJECTORY": str(traj)}

    def start_bridge(n):
        log = open(tmp_path / f"bridge{n}.log", "w")
        p = subprocess.Popen([str(bridge), "--listen", str(sock)], env=env, stderr=log)
        log.close()
        return p

    bridges = [start_bridge(1)]
    daemon = DaemonProcess(tmp_path, device=f"unix://{sock}", endpoint=f"tcp/127.0.0.1:{port}", station="lab1",
                    extra=("--zenoh-config", str(keys / "zenoh.json5"), "--convention", "internal"))
    session = headset = None
    statuses, poses = [], []
    try:
        session = open_as_client(keys / "client.json5", daemon)
        subs = [session.declare_subscriber("hapticalign/lab1/status", lambda s: statuses.append(json.loads(s.payload.to_bytes()))),
                session.declare_subscriber("hapticalign/lab1/base_pose", lambda s: poses.append(json.loads(s.payload.to_bytes())))]
        # the operator at the station: one line per press, with the station's credentials
        watch_log = open(tmp_path / "watch.log", "w")
        watch = subprocess.Popen([sys.executable, "-m", "hapticalign", "status", "--station", "lab1", "--watch",
                                  "--zenoh-config", str(keys / "client.json5")], stdout=watch_log, stderr=subprocess.STDOUT)
        watch_log.close()
        timeline = Timeline(scenario.duration_s)
        timeline.release(at_ns=release_ns)
        headset = SimHeadset(scenario, session, prefix="hapticalign/lab1", convention="internal", seed=1, timeline=timeline)
        headset.start()

        # the unplug: the bridge exits non-zero; started again (systemd: Restart=always), the session goes on
        assert bridges[0].wait(timeout=LEAD_S + t_fault + 20) == 3
        assert "HD_COMM_ERROR" in (tmp_path / "bridge1.log").read_text()
        before = [s for s in statuses if s.get("session_id")]
        assert before, "no session had started before the unplug"
        session_id = before[-1]["session_id"]
        accepted_before = before[-1]["presses"]["accepted"]
        time.sleep(0.3)
        bridges.append(start_bridge(2))

        end = time.monotonic() + scenario.duration_s + 30
        while time.monotonic() < end and not any(s["state"] == "finished" for s in statuses[-3:]):
            assert daemon.proc.poll() is None, daemon.log_text()[-3000:]
            time.sleep(0.2)
        final = [s for s in statuses if s["state"] == "finished"]
        assert final, f"never finished: {statuses[-1] if statuses else None}\n{daemon.log_text()[-3000:]}"
        st = final[-1]
        assert st["session_id"] == session_id                      # the same session, across the unplug
        assert st["presses"]["accepted"] >= 6 and st["presses"]["accepted"] > accepted_before >= 2
        assert st["device"]["stats"].get("reconnects", 0) >= 1
        assert any(not s["device"]["connected"] for s in statuses if s.get("session_id") == session_id)
        pose = [p for p in poses if p["final"]][-1]
        assert pose["convention"] == "internal" and pose["session_id"] == session_id
        # physical invariant: the estimate is the simulator's true placement of the Touch, to a few cm / degrees
        from scipy.spatial.transform import Rotation

        truth = scenario.truth
        err_mm = np.linalg.norm(np.asarray(pose["position"]) - truth.translation) * 1000
        err_deg = np.degrees((Rotation.from_quat(pose["orientation"]) * truth.rotation.inv()).magnitude())
        print(f"bridge calibration: {st['presses']['accepted']} accepted, error {err_mm:.2f} mm / {err_deg:.2f} deg")
        assert err_mm < 30 and err_deg < 5, (err_mm, err_deg)
        for s in subs:
            s.undeclare()
        time.sleep(1.0)
        watch.terminate()
        watch.wait(10)
        lines = (tmp_path / "watch.log").read_text().splitlines()
        accepted = [ln for ln in lines if " press accepted (" in ln]
        rejected = [ln for ln in lines if " press REJECTED: " in ln]
        assert len(accepted) == st["presses"]["accepted"], lines
        assert len(rejected) == st["presses"]["rejected"], lines
        assert accepted[-1].split(" press accepted (")[1].startswith(f"{st['presses']['accepted']} of ")
        assert any(f"session {session_id} finished" in ln for ln in lines), lines
        gone = [i for i, ln in enumerate(lines) if " device GONE (" in ln]
        back = [i for i, ln in enumerate(lines) if ln.endswith(" device connected")]
        assert gone and back and gone[0] < back[-1], lines          # the operator saw the unplug and the return
    finally:
        if headset is not None:
            headset.stop()
        if session is not None:
            session.close()
        for b in bridges:
            if b.poll() is None:
                b.terminate()
                b.wait(10)
        daemon.terminate()
