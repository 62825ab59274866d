"""Live replay: a recorded session played back in real time to an unmodified daemon (``hapticalign sim replay``).

The recording's raw streams go out the way the devices sent them:

- the stylus through the simulated Touch (``sim_devices.touch.SimTouch``) on a real pty, at the
  recorded rate: at replay time t it sends the recorded state that the daemon had on its host
  clock at recording time H0 + t (device time mapped with the recording's min-delay offset);
- the HMD and fingertip samples on ``<prefix>/xr/hmd`` / ``<prefix>/xr/fingertip`` (and the
  recorded ``sim/truth`` / ``xr/ground_truth``) at their recorded arrival times relative to H0,
  with their own source ``t_ns``, converted from internal {W} to the world convention the daemon
  expects (openxr by default), encoding application/json.

Like ``sim scene`` the world is frozen at the first recorded state until released (at once, or
once the daemon's ``<prefix>/alive`` token appears). With ``--compare`` the command also listens to
``<prefix>/base_pose``, replays the file offline (``hapticalign.daemon.replay.session``) and reports the
live pose against the offline one; the live timing (scheduling, loopback transport) differs from
the recorded one by about a millisecond, which can move a sample across a window edge, so live vs
offline is held to ``LIVE_TOLERANCE`` (1 mm, 0.1°), looser than offline vs recorded.
Progress goes to stdout as JSON lines (``event``: ready, released, done, compared).
"""
from __future__ import annotations

import json
import sys
import threading
import time

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import Pose
from hapticalign.daemon.wire.payloads import pose_from_message
from hapticalign.daemon.replay.session import load_session, replay
from hapticalign.daemon.replay.report import Tolerance, difference
from hapticalign.sim_devices import xr_frames

LIVE_TOLERANCE = Tolerance(position_mm=1.0, rotation_deg=0.1)
# A tick samples the script this long after a recorded state's time (ns): safely on the state.
TICK_LEAD_NS = 100_000
XR_TOPICS = {"/xr/hmd": "xr/hmd", "/xr/fingertip": "xr/fingertip", "/sim/truth": "sim/truth", "/xr/ground_truth": "xr/ground_truth"}


class RecordedStylus:
    """The recorded stylus as a SimTouch script: ``stylus_pose(t)``, ``buttons(t)``, ``joints(t)``.

    ``t`` (s) is recording host time minus ``h0_ns``; states are placed at their device time
    mapped onto the recording's host clock with the smallest host-minus-device offset seen.
    """

    def __init__(self, states: list[dict], h0_ns: int):
        if not states:
            raise ValueError("no stylus states to play")
        dev = np.array([int(s["device_time_ns"]) for s in states], dtype=np.int64)
        host = np.array([int(s["host_time_ns"]) for s in states], dtype=np.int64)
        order = np.argsort(dev, kind="stable")
        self._states = [states[i] for i in order]
        dev = dev[order]
        self.offset_ns = int((host[order] - dev).min())
        self._t_ns = dev + self.offset_ns - int(h0_ns)
        self._pos = np.array([s["position"] for s in self._states], dtype=float)
        self._rot = Rotation.from_quat(np.array([s["orientation"] for s in self._states], dtype=float))
        steps = np.diff(dev)
        self.rate_hz = float(1e9 / np.median(steps)) if len(steps) else 1000.0
        self.duration_s = max(float(self._t_ns[-1]) / 1e9, 0.0)
        self.first_t_ns = int(self._t_ns[0])

    def _index(self, t_s: float) -> int:
        i = int(np.searchsorted(self._t_ns, int(round(t_s * 1e9)), side="right")) - 1
        return min(max(i, 0), len(self._states) - 1)

    def stylus_pose(self, t_s: float) -> Pose:
        i = self._index(t_s)
        return Pose(self._rot[i], self._pos[i])

    def buttons(self, t_s: float) -> int:
        return int(self._states[self._index(t_s)].get("buttons", 0))

    def joints(self, t_s: float):
        return self._states[self._index(t_s)].get("joints_rad")


def xr_payload(topic: str, msg: dict, convention: str) -> bytes:
    """A recorded (internal-{W}) XR sample as the XR app sends it on zenoh, in ``convention``."""
    out: dict = {"t_ns": int(msg["source_time_ns"])}
    ori = msg.get("orientation")
    if ori is not None:
        out["position"], out["orientation"] = xr_frames.app_pose(Pose.from_quat(msg["position"], ori), convention)
    else:
        out["position"] = xr_frames.app_position(msg["position"], convention)
    if topic == "/xr/fingertip":
        out["tracked"] = bool(msg.get("tracked", True))
        if msg.get("confidence") is not None:
            out["confidence"] = float(msg["confidence"])
    elif topic == "/sim/truth":
        out["sim"] = True
    if msg.get("seq") is not None:
        out["seq"] = int(msg["seq"])
    return json.dumps(out, separators=(",", ":")).encode()


class LiveReplay:
    """Touch (pty) + XR streams (zenoh) from one recording; ``start()``, ``release()``, ``finished()``, ``stop()``."""

    def __init__(self, recording, session, *, prefix: str = "hapticalign/default", link: str | None = None,
                 convention: str = "openxr", rate_hz: float | None = None):
        from hapticalign.sim_devices.timeline import Timeline, TimelineScenario
        from hapticalign.sim_devices.touch import SimTouch

        xr_frames.check_convention(convention)
        self.recording = recording
        self.session = session
        self.prefix = prefix.rstrip("/")
        self.convention = convention
        states = [m.message for m in recording.messages("/stylus/state")]
        xr = [m for m in recording.messages(list(XR_TOPICS))]
        h0 = min([int(states[0]["host_time_ns"])] + [m.log_time_ns for m in xr[:1]]) if states else 0
        self.script = RecordedStylus(states, h0)
        # (recording host ns - H0, topic, payload), in arrival order
        self._xr = [(m.log_time_ns - h0, m.topic, xr_payload(m.topic, m.message, convention)) for m in xr]
        end_s = max(self.script.duration_s, (self._xr[-1][0] / 1e9) if self._xr else 0.0)
        self.timeline = Timeline(max(end_s, 1e-3))
        self._view = TimelineScenario(self.script, self.timeline, time.monotonic_ns())
        self.touch = SimTouch(self._view, rate_hz or self.script.rate_hz, link=link, loop=False)
        self._pubs: dict = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.sent = {t: 0 for t in XR_TOPICS}
        self.late_ms_max = 0.0

    def start(self) -> "LiveReplay":
        import zenoh

        self.touch.start()
        self._view.origin_ns = self.touch.started_ns
        enc = zenoh.Encoding.APPLICATION_JSON
        for topic in {t for _, t, _ in self._xr}:
            self._pubs[topic] = self.session.declare_publisher(f"{self.prefix}/{XR_TOPICS[topic]}", encoding=enc)
        self._thread = threading.Thread(target=self._run, name="sim-replay-xr", daemon=True)
        self._thread.start()
        return self

    def release(self) -> int:
        """Start playback on the Touch's tick grid, so tick k sends recorded state k at its own time.

        Without the alignment each state would go out up to one period late (the next tick), a
        shift of the press time against the XR samples the daemon would see as a different window.
        """
        period = self.touch.source.period_ns
        base = self._view.origin_ns - self.script.first_t_ns - TICK_LEAD_NS
        m = -(-(time.monotonic_ns() - base) // period)
        return self.timeline.release(base + m * period)

    def finished(self, linger_s: float = 0.0) -> bool:
        return self.timeline.finished(time.monotonic_ns() - int(linger_s * 1e9))

    def _run(self) -> None:
        self.timeline.wait_released()
        r = self.timeline.release_ns
        for offset, topic, payload in self._xr:
            due = r + offset
            while True:
                wait = (due - time.monotonic_ns()) / 1e9
                if wait <= 0 or self._stop.wait(min(wait, 0.05)):
                    break
            if self._stop.is_set():
                return
            self.late_ms_max = max(self.late_ms_max, (time.monotonic_ns() - due) / 1e6)
            try:
                self._pubs[topic].put(payload)
                self.sent[topic] += 1
            except Exception:
                if not self._stop.is_set():
                    raise
                return

    def stop(self) -> None:
        self._stop.set()
        self.timeline.release()  # wake the publisher if it still waits for the release
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for p in self._pubs.values():
            try:
                p.undeclare()
            except Exception:
                pass
        self._pubs = {}
        self.touch.stop()

    def stats(self) -> dict:
        return {"touch": self.touch.stats(), "xr_sent": dict(self.sent), "xr_late_ms_max": round(self.late_ms_max, 2),
                "touch_rate_hz": round(self.script.rate_hz, 1), "duration_s": round(self.timeline.duration_s, 3)}

    def __enter__(self) -> "LiveReplay":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def compare(live_base_pose: dict | None, offline, tolerance: Tolerance = LIVE_TOLERANCE) -> dict:
    """The live daemon's final base_pose message against an offline ReplayReport."""
    out = {"live": live_base_pose is not None, "offline": offline.estimate is not None,
           "tolerance": {"position_mm": tolerance.position_mm, "rotation_deg": tolerance.rotation_deg}}
    if live_base_pose is None or offline.estimate is None:
        out["ok"] = (live_base_pose is None) == (offline.estimate is None or offline.state != "finished")
        out["difference"] = None
        return out
    live = pose_from_message(live_base_pose, convention=live_base_pose.get("convention", "internal"))
    d = difference(live, offline.estimate.pose)
    out.update(difference=d, live_n_presses=live_base_pose.get("n_presses"), offline_n_presses=offline.to_json()["accepted"],
               ok=d["position_mm"] <= tolerance.position_mm and d["rotation_deg"] <= tolerance.rotation_deg
               and live_base_pose.get("n_presses") == offline.to_json()["accepted"])
    return out


# --- `hapticalign sim replay` ---------------------------------------------------------------------


def _emit(event: str, **fields) -> None:
    print(json.dumps({"event": event, **fields}), flush=True)


def add_arguments(parser) -> None:
    from hapticalign.sim_devices.scene_args import add_zenoh_arguments

    parser.add_argument("session", metavar="SESSION.mcap", help="a session recorded by the daemon")
    add_zenoh_arguments(parser)
    parser.add_argument("--link", default=None, metavar="PATH", help="keep a symlink to the Touch's pty at PATH")
    parser.add_argument("--rate", type=float, default=None, metavar="HZ", help="Touch rate (default: the recorded one)")
    parser.add_argument("--wait-for-daemon", type=float, default=None, metavar="S",
                        help="hold the first recorded state until <prefix>/alive appears (give up after S seconds)")
    parser.add_argument("--settle", type=float, default=1.0, metavar="S", help="seconds between the daemon appearing and playback")
    parser.add_argument("--linger", type=float, default=1.0, metavar="S", help="keep running S seconds after the recording")
    parser.add_argument("--compare", action="store_true",
                        help="listen to <prefix>/base_pose and compare the live result with offline replay (exit 1 beyond 1 mm / 0.1°)")


def run(args) -> int:
    import zenoh

    from hapticalign.sim_devices.scene import wait_for_liveliness
    from hapticalign.sim_devices.scene_args import zenoh_config_from_args
    from hapticalign.sim_devices.xr import install_stop_signals, key_prefix

    rec = load_session(args.session)
    for w in rec.warnings:
        print(f"hapticalign sim replay: warning: {w}", file=sys.stderr, flush=True)
    prefix = key_prefix(args.station)
    stop = install_stop_signals()
    finals: list[dict] = []
    with zenoh.open(zenoh_config_from_args(args)) as session:
        sub = None
        if args.compare:
            def on_pose(sample):
                try:
                    msg = json.loads(sample.payload.to_bytes())
                except ValueError:
                    return
                if msg.get("final"):
                    finals.append(msg)
            sub = session.declare_subscriber(f"{prefix}/base_pose", on_pose)
        player = LiveReplay(rec, session, prefix=prefix, link=args.link, convention=args.convention, rate_hz=args.rate)
        player.start()
        try:
            _emit("ready", pty=player.touch.pty_path, link=player.touch.link, prefix=prefix, duration_s=player.timeline.duration_s)
            if args.wait_for_daemon is not None:
                if not wait_for_liveliness(session, f"{prefix}/alive", args.wait_for_daemon, stop):
                    if not stop.is_set():
                        print(f"sim replay: no daemon on {prefix}/alive within {args.wait_for_daemon} s", file=sys.stderr, flush=True)
                        _emit("done", ok=False, reason="no daemon", **player.stats())
                        return 1
                    return 0
            if stop.wait(args.settle):
                return 0
            _emit("released", at_ns=player.release())
            while not stop.wait(0.05):
                if player.finished(args.linger):
                    break
            _emit("done", ok=True, **player.stats())
        finally:
            player.stop()
            if sub is not None:
                sub.undeclare()
    if not args.compare:
        return 0
    result = compare(finals[-1] if finals else None, replay(rec))
    _emit("compared", **result)
    return 0 if result["ok"] else 1
