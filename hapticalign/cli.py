"""The one console script: ``hapticalign <command> [<subcommand>] ...``.

Each command lives in the part that owns it, as a module with ``add_arguments(parser)`` and
``run(args) -> int``. Only the chosen command's module is imported, so ``hapticalign estimate``
never pays for (or depends on) zenoh or torch. To add a command, add one row to ``COMMANDS``.

Exit codes: 0 success, 1 the work ran but some of it failed (e.g. a session got an error), 2 usage
or configuration error.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from hapticalign import __version__
from hapticalign.errors import HapticAlignError

# command -> (module, help) or {subcommand: (module, help)}
COMMANDS: dict[str, object] = {
    "estimate": ("hapticalign.models.estimate_cli", "estimate T_W_D from JSON Lines sessions (offline contract)"),
    "dataset": {"build": ("hapticalign.sim_devices.dataset_cli", "simulate collection sessions into a training dataset")},
    "train": ("hapticalign.models.network.train_cli", "train a network recipe (resumable)"),
    "export": ("hapticalign.models.network.export_cli", "export a checkpoint to ONNX + model card"),
    "device": {"monitor": ("hapticalign.drivers.monitor_cli", "read a stylus device URL and print its frame statistics")},
    "daemon": ("hapticalign.daemon.service.cli", "run the station daemon: stylus + zenoh in, base pose out, sessions to MCAP"),
    "config": {
        "check": ("hapticalign.daemon.operator.config_cli", "validate a daemon TOML file and print the effective configuration"),
        "defaults": ("hapticalign.daemon.operator.config_defaults_cli", "print the default configuration file, every setting documented"),
    },
    "bench": {
        "estimators": ("hapticalign.bench.estimators", "accuracy of each estimator vs the Fisher bound on simulated sessions"),
        "accuracy": ("hapticalign.bench.accuracy", "the paper's tables for every method; regenerates docs/benchmarks.md"),
        "network": ("hapticalign.bench.network", "the shipped networks on fresh held-out sessions vs geometric, their pre-fit and the oracle"),
        "latency": ("hapticalign.bench.latency", "onnxruntime latency and batched throughput of the network"),
        "drivers": ("hapticalign.bench.drivers", "driver layer: 1 kHz pty loss/CPU/latency, random bytes, replug resume"),
        "recorder": ("hapticalign.bench.recorder", "MCAP recording: bytes per minute, write/flush cost, CPU at 1 kHz + 60 + 30 Hz"),
        "soak": ("hapticalign.bench.soak", "fault and soak run: calibrations, unplugs, zenoh restarts, floods, SIGKILL; counts and RSS"),
        "drift": ("hapticalign.bench.drift", "drift watch: check presses flag a bumped device (1 cm / 2°) within N, no false alarm in M"),
        "grip": ("hapticalign.bench.grip", "a known grip (offset to 1 mm) vs the Fisher floor; grip-profile σ honesty over a user's sessions"),
        "sim": ("hapticalign.bench.sim_devices", "what the simulated Touch and headset cost (/proc) and whether they keep time"),
        "daemon": ("hapticalign.bench.daemon", "daemon process under load: states/samples lost, CPU, RSS, press->pose p99, MCAP bytes/min"),
    },
    "sim": {
        "touch": ("hapticalign.sim_devices.touch.cli", "simulated Touch on a pty at 1 kHz driven by a scenario, with fault injection"),
        "xr": ("hapticalign.sim_devices.xr", "simulated headset: HMD + fingertip streams over zenoh from a seeded scenario"),
        "scene": ("hapticalign.sim_devices.scene", "one seeded scene: simulated Touch on a pty + headset on zenoh, shared clock"),
        "sessions": ("hapticalign.sim_devices.physical.cli", "simulated press sessions as `estimate` input lines (+ truth)"),
        "replay": ("hapticalign.sim_devices.replay", "play a recorded session back live: Touch on a pty + headset on zenoh"),
    },
    "demo": ("hapticalign.demo.run", "scene + daemon as separate processes: 8 scripted presses, truth vs estimate"),
    "recording": {"repair": ("hapticalign.daemon.operator.recording_cli", "repair a session MCAP cut short (SIGKILL, power loss), in place or to a copy")},
    "replay": ("hapticalign.daemon.replay.cli", "replay a recorded session through the capture code; compare decisions and pose"),
    "gateway": {"ws": ("hapticalign.gateway.cli", "WebSocket gateway for XR apps without zenoh: the zenoh API's keys and payloads")},
    "status": ("hapticalign.daemon.operator.status_cli", "a station's state, presses, guidance, last pose, device and streams (--watch: live)"),
    "cmd": ("hapticalign.daemon.operator.cmd_cli", "send a station start, finish, cancel or reset over zenoh with its credentials"),
    "keys": ("hapticalign.daemon.operator.keys_cli", "generate a station's zenoh credentials (daemon: 0600; XR apps and operators: 0640)"),
    "collect": ("hapticalign.collect.cli", "collect mode: record stylus, HMD, fingertip and ground truth for training"),
}


def _top_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hapticalign", description="Markerless haptic-device-to-headset alignment.")
    parser.add_argument("--version", action="version", version=f"hapticalign {__version__}")
    rows = []
    for name, entry in COMMANDS.items():
        if isinstance(entry, dict):
            rows += [(f"{name} {sub}", text) for sub, (_, text) in entry.items()]
        else:
            rows.append((name, entry[1]))
    width = max(len(label) for label, _ in rows) + 2   # one column for every description
    parser.epilog = "commands:\n" + "\n".join(f"  {label:<{width}}{text}" for label, text in rows)
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("command", nargs="?", help="one of the commands below")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    top = _top_parser()
    if not argv or argv[0] in ("-h", "--help", "--version"):
        top.parse_args(argv)
        top.print_help()
        return 2 if not argv else 0
    name, rest = argv[0], argv[1:]
    entry = COMMANDS.get(name)
    prog = f"hapticalign {name}"
    if entry is None:
        top.print_usage(sys.stderr)
        print(f"hapticalign: unknown command {name!r}", file=sys.stderr)
        return 2
    if isinstance(entry, dict):
        if not rest or rest[0] not in entry:
            subs = ", ".join(entry)
            print(f"usage: hapticalign {name} {{{subs}}} ...", file=sys.stderr)
            return 0 if rest and rest[0] in ("-h", "--help") else 2
        prog += f" {rest[0]}"
        module_name, text = entry[rest[0]]
        rest = rest[1:]
    else:
        module_name, text = entry
    module = importlib.import_module(module_name)
    parser = argparse.ArgumentParser(prog=prog, description=text)
    module.add_arguments(parser)
    args = parser.parse_args(rest)
    try:
        return int(module.run(args) or 0)
    except HapticAlignError as exc:
        print(f"hapticalign {name}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # A reader such as `| head` closed the pipe: not an error of ours, and no trace.
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
