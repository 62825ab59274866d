"""``hapticalign demo --restart``: after the calibration, the daemon is started again on the same
state directory and must publish the stored calibration at once, ``restored: true``, the same pose (to 1e-9 m and
in the quaternion).

The scene (Touch and headset) is gone by then, so the new daemon waits for its device. The
calibration was bound to the world the scene's app said (its anchor's ``world_id``): the restored
pose is held until a headset confirms that world, so this process stands in for the XR app
launched again that found its anchor, and publishes HMD samples with the same ``world_id`` (a
headset at rest, 1.6 m up). A calibration made without a ``world_id`` is published as soon as it
is read. The new daemon listens on a zenoh endpoint of its own and this process connects to it.
"""
from __future__ import annotations

import json
import subprocess
import sys
import threading
import time

from hapticalign.processes import stop_process
from hapticalign.sim_devices.scene_args import open_session
from hapticalign.zenoh_config import build_config, loopback_endpoint


def restart_check(daemon_args: list[str], env: dict, prefix: str, final: dict, log_path, timeout_s: float) -> dict:
    """Run the daemon (``hapticalign daemon`` arguments, ``--connect`` replaced by a fresh
    ``--listen``) until its restored base_pose arrives; compare it with ``final``."""
    args = list(daemon_args)
    if "--connect" in args:
        i = args.index("--connect")
        del args[i:i + 2]
    import zenoh

    endpoint = loopback_endpoint()
    got: list[dict] = []
    arrived = threading.Event()
    out = {"ok": False, "endpoint": endpoint}
    with open_session(build_config(connect=[endpoint], listen=[])) as session:
        def on_pose(sample):
            try:
                msg = json.loads(sample.payload.to_bytes())
            except ValueError:
                return
            got.append(msg)
            if msg.get("restored"):
                arrived.set()

        sub = session.declare_subscriber(f"{prefix}/base_pose", on_pose)
        world_id = final.get("world_id")
        hmd = session.declare_publisher(f"{prefix}/xr/hmd", encoding=zenoh.Encoding.APPLICATION_JSON) if world_id else None
        seq = 0
        t0 = time.monotonic()
        with open(log_path, "w") as log:
            proc = subprocess.Popen([sys.executable, "-m", "hapticalign", *args, "--listen", endpoint],
                                    stdout=log, stderr=subprocess.STDOUT, text=True, env=env)
        try:
            # the first put may go out before this subscriber has met the new daemon: ask the queryable too
            while not arrived.wait(0.2) and time.monotonic() - t0 < timeout_s and proc.poll() is None:
                if hmd is not None:   # the app again, in its anchor's world
                    hmd.put(json.dumps({"t_ns": time.monotonic_ns(), "position": [0.0, 1.6, 0.0],
                                        "orientation": [0.0, 0.0, 0.0, 1.0], "seq": seq, "world_id": world_id}))
                    seq += 1
                for r in session.get(f"{prefix}/base_pose", timeout=0.5):
                    if r.ok is not None:
                        msg = json.loads(r.ok.payload.to_bytes())
                        if msg.get("restored"):
                            got.append(msg)
                            arrived.set()
        finally:
            code, _ = stop_process(proc, 5.0)
            sub.undeclare()
            if hmd is not None:
                hmd.undeclare()
    restored = next((m for m in got if m.get("restored")), None)
    out["seconds"] = round(time.monotonic() - t0, 2)
    out["daemon_exit"] = code
    if restored is None:
        out["error"] = f"no restored base_pose within {timeout_s:g} s (daemon log {log_path})"
        return out
    # the same pose up to the last bits of a quaternion read back from its decimal text (scipy renormalises it)
    diff = max(max(abs(a - b) for a, b in zip(restored["position"], final["position"])),
               max(abs(a - b) for a, b in zip(restored["orientation"], final["orientation"])))
    same = diff < 1e-9
    out["max_difference"] = diff
    out.update(ok=bool(same and restored["session_id"] == final["session_id"] and code == 0),
               same_pose=same, session_id=restored["session_id"], age_s=restored.get("age_s"),
               world_id=restored.get("world_id"))
    if not out["ok"]:
        out["error"] = "the restored calibration is not the one just made" if not same else f"daemon exit {code}"
    return out
