"""One simulated scene: a seeded Scenario driving the simulated Touch on a pty and the simulated
headset on zenoh together, in one process, on one clock (``hapticalign sim scene``).

Both devices sample the same Scenario through one Timeline, so what the stylus does on the pty and
what the headset sees on zenoh is the same world at the same host instant. The world stays frozen
at scenario time 0 (stylus in the inkwell, no presses) until the scene is released: at once, or
with ``--wait-for-daemon`` once the daemon's liveliness token ``<prefix>/alive`` appears plus a
settle time for its device reader to attach. The scenario's true T_W_D is published on
``<prefix>/sim/truth`` (``"sim": true``; also a queryable).

Progress goes to stdout as one JSON object per line (``event``: ready, released, stats every
second, done) so a supervising process (``hapticalign demo``, tests) can follow it.
"""
from __future__ import annotations

import json
import os
import sys
import threading
import time

from hapticalign.sim_devices import xr_frames
from hapticalign.sim_devices.timeline import Timeline, TimelineScenario
from hapticalign.sim_devices.xr import SimHeadset, install_stop_signals, key_prefix


STATS_EVERY_S = 1.0


class Scene:
    """Touch (pty) + headset (zenoh) from one Scenario; ``start()``, ``release()``, ``stop()``."""

    def __init__(self, scenario, session, *, prefix: str = "hapticalign/default", link: str | None = None,
                 convention: str = "openxr", seed: int = 0, touch_rate_hz: float = 1000.0,
                 touch_clock: "str | int" = "scenario", touch_faults=None, publish_truth: bool = True,
                 anchor_id: str | None = None, send_world_id: bool = True, device_bump=None) -> None:
        from hapticalign.sim_devices.touch import SimTouch

        self.scenario = scenario
        self.prefix = prefix
        self.timeline = Timeline(scenario.duration_s)
        self._touch_view = TimelineScenario(scenario, self.timeline, time.monotonic_ns())
        self.touch = SimTouch(self._touch_view, touch_rate_hz, touch_faults, link=link, seed=seed,
                              clock=touch_clock, loop=False)
        self.headset = SimHeadset(scenario, session, prefix=prefix, convention=convention, seed=seed,
                                  timeline=self.timeline, publish_truth=publish_truth, anchor_id=anchor_id,
                                  send_world_id=send_world_id, device_bump=device_bump)
        self.convention = convention

    def start(self) -> "Scene":
        self.touch.start()
        # The Touch counts its own time from its start: pin the view's origin to it exactly.
        self._touch_view.origin_ns = self.touch.started_ns
        self.headset.start()
        return self

    def release(self) -> int:
        return self.timeline.release()

    def finished(self, linger_s: float = 0.0) -> bool:
        return self.timeline.finished(time.monotonic_ns() - int(linger_s * 1e9))

    def stop(self) -> None:
        self.headset.stop()
        self.touch.stop()

    def describe(self) -> dict:
        """What a supervisor needs: where the Touch is, the keys, the truth and the press script."""
        position, quat = xr_frames.app_pose(self.scenario.truth, self.convention)
        return {
            "pty": self.touch.pty_path,
            "link": self.touch.link,
            "prefix": self.prefix,
            "convention": self.convention,
            "truth": {"position": position, "orientation": quat},
            "truth_internal": self.scenario.truth.to_json(),
            "press_times_s": [float(t) for t in self.scenario.press_times_s],
            "duration_s": float(self.scenario.duration_s),
            "seed": int(getattr(self.scenario, "seed", 0)),
            "noise": getattr(getattr(self.scenario, "noise", None), "name", None),
            # the user's true fingertip point in {P} (simulation truth): what the demo's oracle fit uses
            "fingertip_offset_P": [float(v) for v in self.scenario.user.fingertip_offset_P],
            "world_id": self.headset.world_id,
            "bump": None if self.headset.device_bump is None else
            {"t_s": self.headset.device_bump[0], "shift_m": self.headset.device_bump[1].tolist()},
        }

    def stats(self) -> dict:
        return {"touch": self.touch.stats(), "headset": self.headset.stats()}

    def __enter__(self) -> "Scene":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def wait_for_liveliness(session, key: str, timeout_s: float, stop: threading.Event | None = None) -> bool:
    """True once a liveliness token on ``key`` exists (already or later), False on timeout/stop."""
    seen = threading.Event()

    def on_token(sample) -> None:
        if str(sample.kind).endswith("PUT"):
            seen.set()

    sub = session.liveliness().declare_subscriber(key, on_token, history=True)
    try:
        deadline = time.monotonic() + timeout_s
        while not seen.is_set() and time.monotonic() < deadline:
            if stop is not None and stop.is_set():
                return False
            seen.wait(0.05)
        return seen.is_set()
    finally:
        sub.undeclare()


def _emit(event: str, **fields) -> None:
    print(json.dumps({"event": event, **fields}), flush=True)


# --- `hapticalign sim scene` ---------------------------------------------------------------------


def add_arguments(parser) -> None:
    from hapticalign.sim_devices.scene_args import add_app_arguments, add_scenario_arguments, add_zenoh_arguments

    add_scenario_arguments(parser)
    add_zenoh_arguments(parser)
    add_app_arguments(parser)
    parser.add_argument("--link", default=None, metavar="PATH", help="keep a symlink to the Touch's pty at PATH")
    parser.add_argument("--touch-clock", default="scenario", choices=("scenario", "monotonic", "wall"),
                        help="the simulated Touch's device clock (default: its own, from 0)")
    parser.add_argument("--wait-for-daemon", type=float, default=None, metavar="S",
                        help="hold the world still until <prefix>/alive appears (give up after S seconds)")
    parser.add_argument("--settle", type=float, default=1.0, metavar="S",
                        help="seconds between the daemon appearing and the first movement (default 1)")
    parser.add_argument("--linger", type=float, default=1.0, metavar="S", help="keep running S seconds after the script")
    parser.add_argument("--no-truth", action="store_true", help="do not publish <prefix>/sim/truth")
    parser.add_argument("--nice", type=int, default=0, metavar="N",
                        help="lower this process's CPU priority by N: the simulated devices stand in for external "
                             "hardware and should not starve the daemon on a busy machine")


def run(args) -> int:
    from hapticalign.sim_devices.scene_args import bump_from_args, open_session, scenario_from_args, zenoh_config_from_args

    if args.nice:
        os.nice(args.nice)
    scenario = scenario_from_args(args)
    conf = zenoh_config_from_args(args)
    stop = install_stop_signals()
    prefix = key_prefix(args.station)
    with open_session(conf) as session:
        scene = Scene(scenario, session, prefix=prefix, link=args.link, convention=args.convention, seed=args.seed,
                      touch_clock=args.touch_clock, publish_truth=not args.no_truth, anchor_id=args.anchor_id,
                      send_world_id=not args.no_world_id, device_bump=bump_from_args(args, scenario))
        scene.start()
        try:
            _emit("ready", **scene.describe())
            if args.wait_for_daemon is not None:
                if not wait_for_liveliness(session, f"{prefix}/alive", args.wait_for_daemon, stop):
                    if not stop.is_set():
                        print(f"sim scene: no daemon on {prefix}/alive within {args.wait_for_daemon} s",
                              file=sys.stderr, flush=True)
                        _emit("done", ok=False, reason="no daemon", **scene.stats())
                        return 1
                    return 0
            if stop.wait(args.settle):
                return 0
            _emit("released", at_ns=scene.release())
            next_stats = time.monotonic() + STATS_EVERY_S
            while not stop.wait(0.05):
                if scene.finished(args.linger):
                    break
                if time.monotonic() >= next_stats:
                    _emit("stats", **scene.stats())   # a supervisor can tell a starved device while it runs
                    next_stats += STATS_EVERY_S
            _emit("done", ok=True, **scene.stats())
        finally:
            scene.stop()
    return 0
