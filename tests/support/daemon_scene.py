"""Test support for the daemon tests (not a test module): one scene = a seeded Scenario driving the
simulated Touch on a real pty and a small headset feeder on zenoh, both on the host monotonic clock.

The feeder publishes what ``hapticalign sim xr`` publishes (schemas hmd / fingertip, openxr
convention, t_ns on the host monotonic clock, the fingertip showing the hand ``latency`` earlier),
plus test-only faults: a fingertip gap around chosen presses (stale samples) and malformed payloads.
"""
from __future__ import annotations

import json
import threading
import time
import uuid

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import Pose
from hapticalign.sim_devices import xr_frames
from hapticalign.zenoh_config import build_config
from support.daemon_process import DaemonProcess


class HeadsetFeeder:
    """The scenario's HMD (hmd_rate_hz) and fingertip (hand_rate_hz) samples as an XR app sends them
    (``convention``, t_ns on the host monotonic clock), at the scenario time of ``timeline``
    (hapticalign.sim_devices.timeline.Timeline), through a transport's ``_send(kind, message)``.
    Test-only faults: a fingertip gap around chosen presses (stale samples), a world_id on every
    HMD sample, a device moved since the calibration, and samples going on after the timeline."""

    untracked_position = [0.0, 0.0, 0.0]   # what an untracked fingertip sample carries (None: none)

    def __init__(self, scenario, *, timeline, convention: str = "openxr", stale_press_indices=(), gap_s: float = 0.45,
                 seed: int = 1, world_id: str | None = None, run_on: bool = False):
        self.sc = scenario
        self.timeline = timeline
        self.conv = convention
        self.rng = np.random.default_rng(seed)
        self.world_id = world_id      # sent on every HMD sample when set (may be changed while running)
        self.run_on = run_on          # keep publishing (the scenario's last pose) after the timeline ends
        # added to every fingertip sample from when it is set (m, internal {W}): the Touch moved by it
        # (the same stylus motion now puts the fingertip there); may be changed while running
        self.device_moved_m = np.zeros(3)
        self.gaps = [(scenario.press_times_s[i] - gap_s, scenario.press_times_s[i] + gap_s) for i in stale_press_indices]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.sent = {"hmd": 0, "fingertip": 0}
        self.seq = {"hmd": 0, "fingertip": 0}

    def start(self):
        self._thread.start()
        return self

    def stop(self):
        self._stop.set()
        self._thread.join(timeout=2)
        self._close()

    def _send(self, kind: str, msg: dict) -> None:
        raise NotImplementedError

    def _close(self) -> None:
        pass

    def _pose_msg(self, pose, now):
        position, quat = xr_frames.app_pose(pose, self.conv)     # as an XR runtime writes the scene
        return {"t_ns": now, "position": position, "orientation": quat}

    def _emit(self, kind: str, msg: dict) -> None:
        msg["seq"] = self.seq[kind]
        self.seq[kind] += 1
        self._send(kind, msg)
        self.sent[kind] += 1

    def _run(self):
        hmd_dt = int(1e9 / self.sc.noise.hmd_rate_hz)
        hand_dt = int(1e9 / self.sc.noise.hand_rate_hz)
        next_h = next_f = time.monotonic_ns()
        while not self._stop.is_set():
            now = time.monotonic_ns()
            if not self.run_on and self.timeline.finished(now - 1_000_000_000):
                break
            t = self.timeline.scenario_time_s(now)
            if now >= next_h:
                next_h = max(next_h + hmd_dt, now - hmd_dt)
                msg = self._pose_msg(self.sc.measure_hmd(t, self.rng), now)
                if self.world_id is not None:
                    msg["world_id"] = self.world_id
                self._emit("hmd", msg)
            if now >= next_f:
                next_f = max(next_f + hand_dt, now - hand_dt)
                if not any(a <= t <= b for a, b in self.gaps):
                    pose, tracked = self.sc.measure_fingertip(t, self.rng)
                    if tracked and np.any(self.device_moved_m):
                        pose = Pose(pose.rotation, pose.translation + self.device_moved_m)
                    if tracked:
                        msg = {**self._pose_msg(pose, now), "tracked": True, "confidence": 0.9}
                    else:
                        msg = {"t_ns": now, "tracked": False, "confidence": 0.0}
                        if self.untracked_position is not None:
                            msg["position"] = list(self.untracked_position)
                    self._emit("fingertip", msg)
            self._stop.wait(0.002)


class XrFeeder(HeadsetFeeder):
    """``HeadsetFeeder`` over zenoh: on ``<prefix>/xr/hmd`` and ``<prefix>/xr/fingertip``."""

    def __init__(self, scenario, prefix: str, endpoint: str, **kw):
        import zenoh

        super().__init__(scenario, **kw)
        self.prefix = prefix
        self.session = zenoh.open(build_config(connect=[endpoint]))
        # BLOCK, not zenoh's default DROP: the tests count the daemon's sequence gaps, and with a
        # flood of payloads on the same session a busy machine's send queue would otherwise drop a
        # good sample here, before it ever reached the daemon
        block = zenoh.CongestionControl.BLOCK
        self._pubs = {kind: self.session.declare_publisher(f"{prefix}/xr/{kind}", encoding="application/json",
                                                           congestion_control=block) for kind in ("hmd", "fingertip")}

    def _send(self, kind: str, msg: dict) -> None:
        self._pubs[kind].put(json.dumps(msg))

    def _close(self) -> None:
        self.session.close()

    def put_raw(self, key_suffix: str, payload: bytes) -> None:
        import zenoh

        # BLOCK: the test counts every malformed payload, so none may be dropped on the way
        self.session.put(f"{self.prefix}/{key_suffix}", payload, encoding="application/json",
                         congestion_control=zenoh.CongestionControl.BLOCK)


def status_of(client) -> dict:
    """The daemon's status by query through a ``StationClient``; {} while the daemon does not answer (starting)."""
    try:
        ok, st = client.get("status")
    except AssertionError:
        return {}
    return st if ok else {}


# ----------------------------------------------------------------------------- the daemon and a client of it

# The daemon runs at any rate; 250 Hz keeps these tests honest on a loaded 2-core machine, where a
# starved 1 kHz simulator overruns the pty. `hapticalign bench daemon` runs the 1 kHz case.
TOUCH_HZ = 250.0


def start_daemon(tmp_path, link, endpoint, toml=""):
    station = "t" + uuid.uuid4().hex[:8]
    return DaemonProcess(tmp_path, device=str(link), endpoint=endpoint, station=station, toml=toml), f"hapticalign/{station}"


def wait_ready(client, daemon, timeout=20.0):
    """Until the daemon answers on zenoh and reads the simulated Touch."""
    end = time.monotonic() + timeout
    st = None
    while time.monotonic() < end:
        assert daemon.proc.poll() is None, daemon.log_text()[-3000:]
        try:
            replies = list(client.session.get(f"{client.prefix}/status", timeout=1.0))
        except Exception:
            replies = []
        if replies and replies[0].ok is not None:
            st = json.loads(replies[0].ok.payload.to_bytes())
            streams = st["streams"]
            if (st["device"]["connected"] and streams["stylus"]["received"] > 10
                    and streams["hmd"]["received"] > 5 and streams["fingertip"]["received"] > 5):
                return st
        time.sleep(0.1)
    raise AssertionError(f"daemon never came up with the simulated Touch: {st and (st['device'], st['streams'])}\n" + daemon.log_text()[-3000:])


class Resting:
    """The stylus lying still out of the inkwell, no buttons, forever."""

    duration_s = float("inf")

    def stylus_pose(self, t):
        return Pose(Rotation.from_euler("x", 30, degrees=True), np.array([0.02, 0.05, -0.03]))

    def buttons(self, t):
        return 0
