"""The simulated headset: HMD pose and index-fingertip samples over zenoh, as the XR app sends them.

Samples come from the Scenario's measurement models (``measure_hmd``, ``measure_fingertip``:
noise, hand-tracking latency, occlusion dropouts, gross outliers are all the physical
simulator's) at the NoiseProfile's rates (HMD ``hmd_rate_hz``, hand ``hand_rate_hz``). This
module adds what the XR app and the network add:

- the app's own clock: ``t_ns`` is host CLOCK_MONOTONIC + ``source_offset_ns`` (a seeded offset
  by default), so the daemon has to synchronise clocks the way it must with a real headset;
- a transport delay per app frame (uniform in ``transport_delay_s``, assumed 1–4 ms on a LAN),
  published in capture order: the HMD and fingertip samples an app captures in one frame (within
  1 ms of each other) go out together, as an app's update loop sends them (``frame_delay_ns``);
- untracked frames: while the tracker has lost the hand the app still sends a sample, with
  ``tracked: false``, confidence 0 and the joint snapped to the origin (what trackers do);
- the world convention of the app (``openxr`` default, or ``unity``), metres;
- the app's world: every HMD sample carries ``world_id``, the id of the world its origin belongs
  to. An app without a spatial anchor gets a new origin at each launch and says so with a new id
  per launch (``sim-xr-<random>``); one that persists an anchor (``anchor_id``) sends that id at
  every launch. ``restart_app()`` is the app started again: a new per-launch id (the anchor's
  stays) and a new clock epoch. ``send_world_id=False``: an app that sends none.

Keys (``<prefix>`` = ``hapticalign/<station>``): ``<prefix>/xr/hmd``, ``<prefix>/xr/fingertip``
and, with ``publish_truth``, ``<prefix>/sim/truth`` (the scenario's true T_W_D, ``"sim": true``,
also served by a queryable). Encoding application/json on every sample.
"""
from __future__ import annotations

import json
import logging
import time
import uuid

import numpy as np

from hapticalign.core import Pose
from hapticalign.sim_devices import xr_frames
from hapticalign.sim_devices.worker import SimWorker, sleep_until_due
from hapticalign.sim_devices.xr_samples import SampleStream
from hapticalign.errors import ConfigError
from hapticalign.threads import SignalEvent

log = logging.getLogger(__name__)

JSON = "application/json"
DEFAULT_TRANSPORT_DELAY_S = (0.001, 0.004)  # assumed: Wi-Fi/LAN one-way delay of a small UDP/TCP sample
TRUTH_PERIOD_S = 1.0
_MASK64 = (1 << 64) - 1


def key_prefix(station: str = "default") -> str:
    return f"hapticalign/{station}"


def _rates(scenario) -> tuple[float, float]:
    noise = getattr(scenario, "noise", None)
    hmd = float(getattr(noise, "hmd_rate_hz", 60.0))
    hand = float(getattr(noise, "hand_rate_hz", 30.0))
    return hmd, hand


def pose_message(pose_W: Pose, *, t_ns: int, convention: str, seq: int | None = None, sim: bool = False,
                 world_id: str | None = None) -> dict:
    """An hmd-shaped message (schema ``hapticalign.xr.Hmd``) for a pose in internal {W}."""
    position, quat = xr_frames.app_pose(pose_W, convention)
    msg = {"t_ns": int(t_ns), "position": position, "orientation": quat}
    if seq is not None:
        msg["seq"] = int(seq)
    if sim:
        msg["sim"] = True
    if world_id is not None:
        msg["world_id"] = str(world_id)
    return msg


def launch_world_id() -> str:
    """A new world id for one launch of an app without an anchor (its XR session's id)."""
    return f"sim-xr-{uuid.uuid4().hex[:12]}"


def fingertip_message(pose_W: Pose | None, tracked: bool, *, t_ns: int, convention: str, seq: int) -> dict:
    """A fingertip message (schema ``hapticalign.xr.Fingertip``); untracked joints sit at the origin."""
    if pose_W is None or not tracked:
        return {"t_ns": int(t_ns), "position": [0.0, 0.0, 0.0], "tracked": False, "confidence": 0.0, "seq": int(seq)}
    position, quat = xr_frames.app_pose(pose_W, convention)
    return {
        "t_ns": int(t_ns),
        "position": position,
        "orientation": quat,
        "tracked": True,
        "confidence": 1.0,
        "seq": int(seq),
    }


class SimHeadset(SimWorker):
    """Publishes a Scenario's HMD and fingertip streams on an open zenoh session.

    ``timeline`` (hapticalign.sim_devices.timeline.Timeline) is the scene's shared clock; without
    one, scenario time starts when ``start()`` is called. Thread: one publisher thread.
    """

    def __init__(
        self,
        scenario,
        session,
        *,
        prefix: str = "hapticalign/default",
        convention: str = "openxr",
        seed: int = 0,
        timeline=None,
        hmd_rate_hz: float | None = None,
        hand_rate_hz: float | None = None,
        source_offset_ns: int | None = None,
        transport_delay_s: tuple[float, float] = DEFAULT_TRANSPORT_DELAY_S,
        publish_truth: bool = False,
        anchor_id: str | None = None,
        send_world_id: bool = True,
        device_bump=None,
    ) -> None:
        from hapticalign.sim_devices.timeline import Timeline

        xr_frames.check_convention(convention)  # InputError early for an unknown convention
        self.scenario = scenario
        self.session = session
        self.prefix = prefix.rstrip("/")
        self.convention = convention
        # one generator per stream, so each stream's draws do not depend on how the two interleave
        self._rngs = {"hmd": np.random.default_rng([seed, 1]), "fingertip": np.random.default_rng([seed, 2])}
        self._delay_key = int(np.random.default_rng([seed, 3]).integers(0, 2**63))
        default_hmd, default_hand = _rates(scenario)
        self.hmd_rate_hz = float(hmd_rate_hz or default_hmd)
        self.hand_rate_hz = float(hand_rate_hz or default_hand)
        if self.hmd_rate_hz <= 0 or self.hand_rate_hz <= 0:
            raise ValueError("rates must be > 0 Hz")
        lo, hi = transport_delay_s
        if not 0 <= lo <= hi:
            raise ValueError(f"transport_delay_s must be (min, max) with 0 <= min <= max, got {transport_delay_s}")
        self.transport_delay_s = (float(lo), float(hi))
        # A headset's clock has nothing to do with the host's: a seeded offset of minutes to hours.
        self.source_offset_ns = int(np.random.default_rng([seed, 7]).integers(60, 36_000) * 1_000_000_000
                                    if source_offset_ns is None else source_offset_ns)
        self._own_timeline = timeline is None
        self.timeline = timeline or Timeline(float(getattr(scenario, "duration_s", 60.0)))
        self.publish_truth = publish_truth
        if anchor_id is not None and not (isinstance(anchor_id, str) and 1 <= len(anchor_id) <= 200):
            raise ValueError(f"anchor_id must be a string of 1-200 characters, got {anchor_id!r}")
        self.anchor_id = anchor_id
        self.send_world_id = bool(send_world_id)
        # (scenario time s, shift m in internal {W}): the Touch knocked then; later fingertips land shifted
        self.device_bump = None if device_bump is None else (float(device_bump[0]), np.asarray(device_bump[1], dtype=float))
        self.launch_id = launch_world_id()   # this launch's world (an app without an anchor)
        self.app_restarts = 0
        self._init_worker()
        self._pubs: dict = {}
        self._queryable = None
        self.counts = {"hmd": 0, "fingertip": 0, "fingertip_untracked": 0, "truth": 0, "late_ms_max": 0.0,
                       "dropped_late": 0}

    # --- lifecycle -----------------------------------------------------------------------------

    thread_name = "sim-xr"

    def _on_start(self) -> None:
        import zenoh

        enc = zenoh.Encoding.APPLICATION_JSON
        self._pubs = {
            "hmd": self.session.declare_publisher(f"{self.prefix}/xr/hmd", encoding=enc),
            "fingertip": self.session.declare_publisher(f"{self.prefix}/xr/fingertip", encoding=enc),
        }
        if self.publish_truth:
            key = f"{self.prefix}/sim/truth"
            self._pubs["truth"] = self.session.declare_publisher(key, encoding=enc)
            self._queryable = self.session.declare_queryable(key, self._answer_truth)
        if self._own_timeline:
            self.timeline.release()

    def _on_stop(self) -> None:
        for obj in [*self._pubs.values(), self._queryable]:
            if obj is not None:
                try:
                    obj.undeclare()
                except Exception:  # session already closed: nothing left to undeclare
                    pass
        self._pubs, self._queryable = {}, None

    @property
    def world_id(self) -> str | None:
        """What the HMD samples say now: the anchor's id, else this launch's; None when not sent."""
        if not self.send_world_id:
            return None
        return self.anchor_id if self.anchor_id is not None else self.launch_id

    def restart_app(self, clock_jump_ns: int = 0) -> str | None:
        """The XR app is started again: a new per-launch world (an anchor's id stays) and its clock
        a new epoch, ``clock_jump_ns`` away. Returns the world_id sent from now on."""
        self.launch_id = launch_world_id()
        self.source_offset_ns += int(clock_jump_ns)
        self.app_restarts += 1
        return self.world_id

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def stats(self) -> dict:
        return dict(self.counts, hmd_rate_hz=self.hmd_rate_hz, hand_rate_hz=self.hand_rate_hz,
                    source_offset_ns=self.source_offset_ns, convention=self.convention, world_id=self.world_id,
                    app_restarts=self.app_restarts)

    # --- samples -------------------------------------------------------------------------------

    def truth_message(self) -> dict:
        return pose_message(self.scenario.truth, t_ns=time.monotonic_ns() + self.source_offset_ns,
                            convention=self.convention, sim=True)

    def _answer_truth(self, query) -> None:
        import zenoh

        try:
            query.reply(query.key_expr, json.dumps(self.truth_message()).encode(), encoding=zenoh.Encoding.APPLICATION_JSON)
        except Exception:
            log.exception("sim/truth query could not be answered")

    def _measure(self, kind: str):
        """The batched measurement of ``kind`` at host times (ns): positions, rotations, tracked."""
        rng = self._rngs[kind]

        def measure(host_ns: np.ndarray):
            t = np.array([self.timeline.scenario_time_s(int(h)) for h in host_ns.tolist()])
            if kind == "hmd":
                pos, rot = self.scenario.measure_hmds_at(t, rng)
                return pos, rot, np.ones(len(t), dtype=bool)
            pos, rot, tracked = self.scenario.measure_fingertips_at(t, rng)
            if self.device_bump is not None:
                pos[t >= self.device_bump[0]] += self.device_bump[1]
            return pos, rot, tracked

        return measure

    def frame_delay_ns(self, capture_ns: int) -> float:
        """The send delay of the app frame captured at host ``capture_ns`` (ns): uniform in
        ``transport_delay_s``, one per frame, shared by the samples captured within the same
        millisecond (the HMD's and the fingertip's of one update), drawn from the seed by the
        frame's time so the two streams agree however they interleave."""
        lo, hi = self.transport_delay_s
        x = ((capture_ns + 500_000) // 1_000_000 * 0x9E3779B97F4A7C15 + self._delay_key) & _MASK64
        x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64     # splitmix64's finaliser
        x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _MASK64
        x ^= x >> 31
        return (lo + (hi - lo) * (x / 2.0**64)) * 1e9

    def _message(self, kind: str, seq: int, host_ns: int, position, quat, tracked: bool) -> bytes:
        t_ns = host_ns + self.source_offset_ns
        if kind == "hmd":
            msg = {"t_ns": t_ns, "position": position, "orientation": quat, "seq": seq}
            if self.world_id is not None:
                msg["world_id"] = self.world_id
        elif tracked:
            msg = {"t_ns": t_ns, "position": position, "orientation": quat, "tracked": True, "confidence": 1.0, "seq": seq}
        else:
            msg = fingertip_message(None, False, t_ns=t_ns, convention=self.convention, seq=seq)
        return json.dumps(msg, separators=(",", ":")).encode()

    def _run(self) -> None:
        start = time.monotonic_ns()
        epoch = lambda: self.timeline.release_ns  # noqa: E731  (samples drawn before the release are redone)
        delay = self.frame_delay_ns
        streams = [SampleStream(kind, int(1e9 / rate), start, self._measure(kind), self.convention, epoch, delay)
                   for kind, rate in (("hmd", self.hmd_rate_hz), ("fingertip", self.hand_rate_hz))]
        for st in streams:
            st.prepare()
        next_truth = start
        stop = self._stop
        while not stop.is_set():
            now = time.monotonic_ns()
            for st in streams:
                for seq, host, position, quat, tracked in st.due(now):
                    if not self._publish(st.kind, self._message(st.kind, seq, host, position, quat, tracked)):
                        return
                    self.counts["fingertip_untracked"] += not tracked
                    self.counts["late_ms_max"] = max(self.counts["late_ms_max"], (now - host) / 1e6)
            if self.publish_truth and next_truth <= now:
                if not self._publish("truth", json.dumps(self.truth_message()).encode()):
                    return
                next_truth = now + int(TRUTH_PERIOD_S * 1e9)
            self.counts["dropped_late"] = sum(st.dropped_late for st in streams)
            for st in streams:
                st.prepare()
            wake = min(st.next_due_ns() for st in streams)
            sleep_until_due(stop, min(wake, next_truth) if self.publish_truth else wake)

    def _publish(self, kind: str, payload: bytes) -> bool:
        """Put one sample; False when the session is closing under us (stop quietly)."""
        try:
            self._pubs[kind].put(payload)
        except Exception as exc:
            if not self._stop.is_set():
                log.error("sim xr: publish on %s failed: %s", kind, exc)
            return False
        self.counts[kind] += 1
        return True


# --- `hapticalign sim xr` ------------------------------------------------------------------------


def add_arguments(parser) -> None:
    from hapticalign.sim_devices.scene_args import add_app_arguments, add_scenario_arguments, add_zenoh_arguments

    add_scenario_arguments(parser)
    add_zenoh_arguments(parser)
    add_app_arguments(parser)
    parser.add_argument("--truth", action="store_true", help="also publish <prefix>/sim/truth (simulation only)")
    parser.add_argument("--loop", action="store_true", help="repeat the script until stopped")
    parser.add_argument("--linger", type=float, default=1.0, metavar="S", help="keep publishing S seconds after the script")
    parser.add_argument("--release-from-stdin", action="store_true",
                        help="hold the scene at its start until a line on stdin gives the release time "
                             "(host CLOCK_MONOTONIC ns), so another process's simulated Touch shares the timeline")
    parser.add_argument("--stats-out", default=None, metavar="FILE", help="write the publication counts as JSON here at the end")


def run(args) -> int:
    import sys
    from pathlib import Path


    from hapticalign.sim_devices.scene_args import bump_from_args, open_session, scenario_from_args, zenoh_config_from_args
    from hapticalign.sim_devices.timeline import Timeline

    scenario = scenario_from_args(args)
    conf = zenoh_config_from_args(args)
    stop = install_stop_signals()
    timeline = Timeline(scenario.duration_s, loop=args.loop)
    with open_session(conf) as session:
        headset = SimHeadset(scenario, session, prefix=key_prefix(args.station), convention=args.convention,
                             seed=args.seed, timeline=timeline, publish_truth=args.truth, anchor_id=args.anchor_id,
                             send_world_id=not args.no_world_id, device_bump=bump_from_args(args, scenario))
        headset.start()
        if args.release_from_stdin:
            print("ready", flush=True)
            line = sys.stdin.readline()
            try:
                timeline.release(int(line))
            except ValueError:
                headset.stop()
                raise ConfigError(f"sim xr: expected a release time (ns) on stdin, got {line.strip()!r}") from None
        else:
            timeline.release()
        print(f"sim xr: publishing {headset.prefix}/xr/hmd at {headset.hmd_rate_hz:g} Hz (world_id {headset.world_id}) and "
              f"{headset.prefix}/xr/fingertip at {headset.hand_rate_hz:g} Hz for {scenario.duration_s:.1f} s",
              file=sys.stderr, flush=True)
        try:
            while not stop.wait(0.05):
                if timeline.finished(time.monotonic_ns() - int(args.linger * 1e9)):
                    break
        finally:
            headset.stop()
        print(f"sim xr: done: {json.dumps(headset.stats())}", file=sys.stderr)
        if args.stats_out:
            Path(args.stats_out).write_text(json.dumps(headset.stats()))
    return 0


def install_stop_signals() -> SignalEvent:
    """A flag set by SIGTERM or SIGINT (hapticalign.threads.SignalEvent), so a simulator ends cleanly under a supervisor or Ctrl-C."""
    import signal

    stop = SignalEvent()

    def handler(signum, frame):
        stop.set()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
    return stop
