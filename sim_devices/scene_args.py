"""Command-line options shared by ``hapticalign sim xr``, ``sim scene`` and ``demo``: the scenario and zenoh.

The same options with the same values build the same Scenario in every process (same seed, same
world), and the same zenoh config through the shared builder (loopback only by default).
"""
from __future__ import annotations

import argparse

from hapticalign.errors import ConfigError
from hapticalign.zenoh_config import build_config

NOISE_PROFILES = ("low", "default", "field", "legacy", "none")


def _indices(text: str) -> tuple[int, ...]:
    if not text:
        return ()
    try:
        return tuple(int(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated press indices, got {text!r}") from None


def _seconds_range(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LO,HI in seconds, got {text!r}") from None
    if not 0 < lo <= hi:
        raise argparse.ArgumentTypeError(f"expected 0 < LO <= HI, got {text!r}")
    return lo, hi


# One default profile for every simulated device and the demo: the measured error structure.
DEFAULT_NOISE = "field"


def add_scenario_arguments(parser: argparse.ArgumentParser, *, default_noise: str = DEFAULT_NOISE) -> None:
    g = parser.add_argument_group("scenario (the same values give the same world in every process)")
    g.add_argument("--seed", type=int, default=1, help="scenario seed (default 1)")
    g.add_argument("--placement", choices=("desk", "paper"), default="desk", help="device placement profile")
    g.add_argument("--presses", type=int, default=8, help="presses in the script (default 8)")
    g.add_argument("--noise", choices=NOISE_PROFILES, default=default_noise,
                   help=f"measurement noise profile (default {default_noise})")
    g.add_argument("--move-s", type=_seconds_range, default=(1.0, 2.0), metavar="LO,HI",
                   help="seconds the user takes from one press to the next, drawn in [LO, HI] (default 1,2)")
    g.add_argument("--moving", type=_indices, default=(), metavar="I,J", help="presses made while moving")
    g.add_argument("--untracked", type=_indices, default=(), metavar="I,J", help="presses with the hand occluded")
    g.add_argument("--gross", type=_indices, default=(), metavar="I,J",
                   help="presses whose fingertip sample carries a gross 1-3 cm tracking error")


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("zenoh")
    g.add_argument("--station", default="default", help="station name: keys under hapticalign/<station>")
    g.add_argument("--zenoh-config", default=None, metavar="FILE", help="a zenoh JSON5 config file")
    g.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", help="e.g. tcp/127.0.0.1:7447")
    g.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="default: tcp/127.0.0.1:0 (loopback only)")
    g.add_argument("--convention", choices=("openxr", "unity"), default="openxr", help="world convention of the XR app")


def add_app_arguments(parser: argparse.ArgumentParser) -> None:
    """What the simulated XR app says about its world (``world_id`` on every HMD sample)."""
    g = parser.add_argument_group("the XR app's world").add_mutually_exclusive_group()
    g.add_argument("--anchor-id", default=None, metavar="ID",
                   help="the app's persisted spatial anchor: its id is the world_id of every HMD sample, at every "
                        "launch (default: a new world_id per launch, as an app without an anchor)")
    g.add_argument("--no-world-id", action="store_true", help="send no world_id (an app that does not say its world)")
    b = parser.add_argument_group("a knock of the Touch (the drift watch's case, docs/daemon.md)")
    b.add_argument("--bump-at-press", type=int, default=None, metavar="I",
                   help="the Touch is knocked between press I-1 and press I (0-based): from then on the headset's "
                        "fingertips land --bump-mm off for the same stylus motion (default: no knock)")
    b.add_argument("--bump-mm", type=_vector_mm, default=(0.0, 10.0, 0.0), metavar="X,Y,Z",
                   help="the knock: the Touch's shift in the world, mm, internal axes x forward, y left, z up (default 0,10,0)")


def _vector_mm(text: str) -> tuple[float, float, float]:
    try:
        v = tuple(float(x) for x in text.split(","))
    except ValueError:
        v = ()
    if len(v) != 3 or not all(abs(x) < 1000.0 for x in v):
        raise argparse.ArgumentTypeError(f"expected X,Y,Z in mm (three numbers under 1 m), got {text!r}")
    return v


def bump_from_args(args, scenario):
    """``--bump-at-press``: (scenario time s of the knock, the Touch's shift in internal {W}, m), or None.
    The knock comes halfway between the press before and the press itself."""
    import numpy as np

    i = getattr(args, "bump_at_press", None)
    if i is None:
        return None
    times = scenario.press_times_s
    if not 0 <= i < len(times):
        raise ConfigError(f"--bump-at-press: {i} is not a press of the script (0…{len(times) - 1})")
    t = 0.0 if i == 0 else 0.5 * (float(times[i - 1]) + float(times[i]))
    return t, np.asarray(args.bump_mm, dtype=float) * 1e-3


def noise_profile(name: str):
    from hapticalign.sim_devices.physical.noise import NoiseProfile

    try:
        return {"low": NoiseProfile.low, "default": NoiseProfile.default, "field": NoiseProfile.field,
                "legacy": NoiseProfile.legacy, "none": NoiseProfile.noise_free}[name]()
    except KeyError:
        raise ConfigError(f"noise: {name!r} is not one of {', '.join(NOISE_PROFILES)}") from None


def scenario_from_args(args):
    from hapticalign.sim_devices.physical.scenario import Scenario

    return Scenario(
        args.seed,
        placement=args.placement,
        n_presses=args.presses,
        move_s=tuple(getattr(args, "move_s", (1.0, 2.0))),
        noise=noise_profile(args.noise),
        moving_press_indices=args.moving,
        untracked_press_indices=args.untracked,
        gross_press_indices=args.gross,
    )


def zenoh_config_from_args(args):
    return build_config(args.zenoh_config, connect=args.connect, listen=args.listen)


def open_session(conf):
    """``zenoh.open`` with its failure (an endpoint in use, a bad address) as a ConfigError naming it."""
    import zenoh

    try:
        return zenoh.open(conf)
    except Exception as exc:  # zenoh raises ZError with the endpoint and the OS reason in the text
        raise ConfigError(f"zenoh: cannot open a session: {str(exc).split(' at /')[0]}") from None
