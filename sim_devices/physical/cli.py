"""``hapticalign sim sessions``: simulated press sessions as ``hapticalign estimate`` input lines.

Session i is drawn from ``numpy.random.default_rng([seed, i])``, so any one session can be
regenerated alone. World values are written in ``--world`` (default openxr, the estimate default);
``--truth FILE`` writes T_W_D per session, line for line, in the same convention, with the
indices of the presses that got a gross fingertip error.
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from hapticalign.errors import ConfigError

NOISE = ("default", "field", "legacy", "low", "none")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--count", type=int, default=10, help="number of sessions (default 10)")
    parser.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    parser.add_argument("--placement", choices=("desk", "paper"), default="desk", help="placement profile (default desk)")
    parser.add_argument("--noise", choices=NOISE, default="field", help="measurement noise profile: field (default: the measured error structure; 'default' is the same), legacy (before issue 19), low, none")
    parser.add_argument("--presses", type=int, default=None, help="presses per session (default: random 6–9)")
    parser.add_argument("--cluster-radius", type=float, default=None, metavar="M",
                        help="clustered mode: all fingertips within M metres of one point (paper §3.4)")
    parser.add_argument("--gross", type=int, default=0, help="gross fingertip errors (1–3 cm) per session")
    parser.add_argument("--world", choices=("openxr", "unity", "internal"), default="openxr",
                        help="world convention of the output (default openxr)")
    parser.add_argument("--truth", default=None, metavar="FILE", help="write each session's true T_W_D here (JSON Lines)")
    parser.add_argument("--out", default="-", metavar="FILE", help="sessions output (default stdout)")


def run(args) -> int:
    from hapticalign.sim_devices.physical import NoiseProfile, simulate_press_session

    if args.count < 0:
        raise ConfigError(f"--count: must be ≥ 0, got {args.count}")
    if args.presses is not None and not 1 <= args.presses <= 50:
        raise ConfigError(f"--presses: must be within 1…50, got {args.presses}")
    noise = NoiseProfile.named(args.noise)
    out = sys.stdout if args.out == "-" else open(args.out, "w", encoding="utf-8")
    truth = open(args.truth, "w", encoding="utf-8") if args.truth else None
    try:
        for i in range(args.count):
            s = simulate_press_session(
                np.random.default_rng([args.seed, i]), placement=args.placement, noise=noise,
                n_presses=args.presses, cluster_radius_m=args.cluster_radius, gross_errors=args.gross,
            )
            out.write(json.dumps(s.to_json(args.world)) + "\n")
            if truth is not None:
                truth.write(json.dumps({**s.truth_json(args.world), "gross_indices": s.gross_indices}) + "\n")
    finally:
        if out is not sys.stdout:
            out.close()
        if truth is not None:
            truth.close()
    return 0
