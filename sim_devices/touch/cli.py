"""``hapticalign sim touch --pty [--link PATH] [--rate 1000] [--seed N] [--faults SPEC] [scenario options]``.

Emulates the Touch on a real pty, driven by the physical-setup simulator's scripted user, and
prints the pty path (then keeps ``--link`` pointing at the current pty across unplug/replug).
Runs until Ctrl-C or SIGTERM, or ``--seconds``; ``--once`` stops at the end of the scenario.
"""
from __future__ import annotations

import signal
import sys
import time

from hapticalign.errors import ConfigError
from hapticalign.sim_devices.scene_args import add_scenario_arguments, scenario_from_args
from hapticalign.sim_devices.timeline import Timeline, TimelineScenario
from hapticalign.sim_devices.touch.faults import __doc__ as FAULTS_DOC
from hapticalign.sim_devices.touch.faults import parse_faults
from hapticalign.sim_devices.touch.pty_touch import CLOCKS, SimTouch
from hapticalign.threads import SignalEvent


def add_arguments(parser) -> None:
    parser.add_argument("--pty", action="store_true", required=True, help="emulate on a pty (the only transport a process can offer here)")
    parser.add_argument("--link", help="keep a symlink at PATH to the current pty (e.g. /tmp/hapticalign-touch)")
    parser.add_argument("--rate", type=float, default=1000.0, help="frames per second (default 1000, the servo rate)")
    parser.add_argument("--faults", default="", help="fault spec, e.g. garbage=0.01,bitflip=0.001,stall=2+0.5,unplug=4+1,eperm")
    parser.add_argument("--clock", default="scenario", choices=CLOCKS,
                        help="device time: scenario time from 0, or the host's monotonic / wall clock (to share time with another process)")
    parser.add_argument("--no-joints", action="store_true", help="send no joint or gimbal angles")
    parser.add_argument("--seconds", type=float, default=None, help="stop after this many seconds")
    parser.add_argument("--once", action="store_true", help="stop at the end of the scenario instead of looping")
    parser.add_argument("--write-log", metavar="PATH",
                        help="at exit, save (monotonic ns after write, first sequence, ticks) per write as .npy (benchmarks)")
    parser.add_argument("--skip-log", metavar="PATH",
                        help="at exit, save (first sequence, ticks) of every run of ticks it skipped for lack of CPU as .npy")
    parser.add_argument("--release-from-stdin", action="store_true",
                        help="hold the scenario at its start until a line on stdin gives the release time (host "
                             "CLOCK_MONOTONIC ns), so another process's simulated headset shares the timeline "
                             "(as `sim xr --release-from-stdin`; the script then repeats unless --once)")
    parser.add_argument("--stats-json", action="store_true", help="at exit, print the emitter's counters as JSON on stderr")
    add_scenario_arguments(parser)
    parser.epilog = FAULTS_DOC
    parser.formatter_class = __import__("argparse").RawDescriptionHelpFormatter


def run(args) -> int:
    if args.rate <= 0:
        raise ConfigError(f"--rate must be > 0, got {args.rate}")
    faults = parse_faults(args.faults)
    scenario = scenario_from_args(args)
    timeline = view = None
    if args.release_from_stdin:
        timeline = Timeline(scenario.duration_s, loop=not args.once)
        view = TimelineScenario(scenario, timeline, 0)
    sim = SimTouch(view or scenario, args.rate, faults, link=args.link, seed=args.seed, clock=args.clock,
                   loop=not args.once and view is None, joints=not args.no_joints)
    if args.write_log:
        sim.write_log = []
    if args.skip_log:
        sim.source.skip_log = []
    done = SignalEvent()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    sim.start()
    if view is not None:
        view.origin_ns = sim.started_ns
    print(sim.pty_path, flush=True)
    if args.link:
        print(f"link {args.link} -> {sim.pty_path}", file=sys.stderr, flush=True)
    if timeline is not None:
        line = sys.stdin.readline()
        try:
            timeline.release(int(line))
        except ValueError:
            sim.stop()
            raise ConfigError(f"sim touch: expected a release time (ns) on stdin, got {line.strip()!r}") from None
    try:
        while not done.wait(0.1):
            if args.seconds is not None and (sim.ticks * sim.source.period_ns) / 1e9 >= args.seconds:
                break
            if not sim.running or (timeline is not None and timeline.finished(time.monotonic_ns())):
                break
    except KeyboardInterrupt:
        pass
    finally:
        sim.stop()
    st = sim.stats()
    if args.write_log:
        import numpy as np
        np.save(args.write_log, np.array(sim.write_log, dtype=np.int64).reshape(-1, 3))
    if args.skip_log:
        import numpy as np
        np.save(args.skip_log, np.array(sim.source.skip_log, dtype=np.int64).reshape(-1, 2))
    if args.stats_json:
        import json
        print(json.dumps(st), file=sys.stderr)
    print(f"sim touch: {st['frames_written']} frames written of {st['ticks']} ticks; {st['ticks_skipped']} ticks skipped "
          f"(starved of CPU, at most {st['max_late_ms']} ms late), {st['frames_dropped']} dropped (pty full or "
          f"unplugged), {st['frames_suppressed']} taken out by faults, {st['unplugs']} unplugs; {st['clock']} clock, "
          f"thread {st['priority']}",
          file=sys.stderr)
    return 0
