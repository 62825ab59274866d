"""``hapticalign dataset build``: simulate collection sessions (or read recorded ones) and write a
training dataset (.npz). Here, above the models part, because it drives the simulator."""
from __future__ import annotations

import time

from hapticalign.models.network import dataset
from hapticalign.models.network import mcap_source
from hapticalign.sim_devices import training_data
from hapticalign.sim_devices.physical.noise import PROFILES as NOISE_PROFILES

# What a dataset's meta says about the simulator's geometry (it changed with issue 19; a model
# trained before says nothing): the bench and the model cards tell the two apart by it.
SIMULATOR_GEOMETRY = "{D} at the OpenHaptics origin; presses in the usable box"


def add_arguments(p) -> None:
    p.add_argument("--source", choices=("collections", "presses"), default="collections",
                   help="collections: simulated §2.3 collection sessions; presses: long simulated press sessions [collections]")
    p.add_argument("--presses", type=int, default=60, help="presses per session with --source presses [60]")
    p.add_argument("--profile", choices=training_data.PROFILES, default="paper",
                   help="paper: one user, the paper's placement × 74 biases; desk: new placement + user per group")
    p.add_argument("--groups", type=int, default=74, help="collection sessions (base configurations); paper: 74")
    p.add_argument("--samples-per-group", type=int, default=10000, help="samples per configuration (paper: 10,000)")
    p.add_argument("--augmentation", choices=training_data.AUGMENTATIONS, default="shift",
                   help="paper profile: shift = one recording, each bias added to it (the paper's way); "
                        "sessions = a separate simulated collection per biased placement [shift]")
    p.add_argument("--duration", type=float, default=120.0, help="seconds of stylus motion per collection session")
    p.add_argument("--split", choices=("random", "group"), default=None,
                   help="random: the paper's 4:1 over samples; group: whole configurations held out (default per profile)")
    p.add_argument("--label", choices=("qr", "true"), default=None,
                   help="training label: the QR-measured pose (paper) or the true one (default per profile)")
    p.add_argument("--gross-fraction", type=float, default=0.0,
                   help="fraction of samples given 1-3 fingertip errors of 1-3 cm (augmentation) [0]")
    p.add_argument("--noise", choices=NOISE_PROFILES, default=NOISE_PROFILES[0],
                   help=f"the simulator's noise profile [{NOISE_PROFILES[0]}, its default]")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output .npz (keep it under data/ or runs/, git-ignored)")
    p.add_argument("--no-progress", action="store_true")
    mcap_source.add_arguments(p)  # --recordings: collect-mode MCAP recordings (issue 6)


def run(args) -> int:
    split = args.split or ("random" if args.profile == "paper" else "group")
    label = args.label or ("qr" if args.profile == "paper" else "true")
    if args.source == "presses":
        src = training_data.SimulatedPressSource(groups=args.groups, presses=args.presses, seed=args.seed, profile=args.profile,
                                                 noise=args.noise)
        label = "true"
    else:
        src = training_data.SimulatorSource(profile=args.profile, groups=args.groups, seed=args.seed, duration_s=args.duration,
                                            augmentation=args.augmentation, noise=args.noise)
    src = mcap_source.source_from_args(args) or src
    t0 = time.time()
    ds = dataset.build(src, args.samples_per_group, seed=args.seed, split=split, label=label,
                       gross_fraction=args.gross_fraction,
                       meta={"source": f"simulator {args.source}", "profile": args.profile, "duration_s": args.duration,
                             "augmentation": args.augmentation if args.profile == "paper" and args.source == "collections" else None,
                             "presses_per_session": args.presses if args.source == "presses" else None,
                             "noise_profile": args.noise, "geometry": SIMULATOR_GEOMETRY},
                       progress=not args.no_progress)
    ds["meta"].update(mcap_source.provenance(args))
    path = dataset.save_dataset(ds, args.out)
    print(f"wrote {path}: {ds['meta']['samples']} samples from {ds['meta']['groups']} collections "
          f"({int(ds['test'].sum())} test, split={split}, label={label}) in {time.time() - t0:.1f} s")
    return 0
