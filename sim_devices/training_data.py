"""Simulated training data for the network: collection sessions and long press sessions from the
physical-setup simulator, as ``hapticalign.models.network.dataset`` sources (``collections()``
yields ``(group, collection)``; the layout is in that module's docstring). The models part only
builds, stores and loads datasets; generating sessions from the simulator lives here, above it.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Iterator

import numpy as np

from hapticalign.core import Pose
from hapticalign.errors import ConfigError
from hapticalign.models.network.dataset import PressStream
from hapticalign.sim_devices import physical
from hapticalign.sim_devices.physical.user import paper_grip

PROFILES = ("paper", "desk")
AUGMENTATIONS = ("shift", "sessions")


@dataclass
class SimulatorSource:
    """Simulated collection sessions from ``hapticalign.sim_devices.physical``.

    ``paper``: the paper's protocol — one user, the paper's base placement and its 74 translation
    biases (§2.3). ``augmentation`` says how a bias enters:

    * ``shift`` (the paper's way): one collection at the base placement, recorded once with one QR
      measurement; each bias is added to that recording's fingertip positions and to both labels
      (the device moves, the headset stays), so the 74 configurations share one noise realisation.
    * ``sessions`` (ours, stricter): a separate collection per biased placement, each with its own
      noise and its own QR measurement.

    ``desk``: a new desk placement (with yaw) and a new simulated user per group.

    ``noise``: the simulator's noise profile by name (``physical.NoiseProfile.named``; ``field``,
    the simulator's default, unless told otherwise). Geometry is always the simulator's current
    one ({D} at the OpenHaptics origin, presses and waypoints in the usable box).
    """

    profile: str = "paper"
    groups: int = 74
    seed: int = 0
    duration_s: float = 120.0
    rate_hz: float = 30.0
    augmentation: str = "shift"
    noise: str = "field"

    def __post_init__(self) -> None:
        if self.augmentation not in AUGMENTATIONS:
            raise ConfigError(f"augmentation must be one of {', '.join(AUGMENTATIONS)}, got {self.augmentation!r}")
        physical.NoiseProfile.named(self.noise)  # a clear error for an unknown name, before any simulation

    def collections(self) -> Iterator[tuple[int, object]]:
        rng = np.random.default_rng([self.seed, PROFILES.index(self.profile)])
        user = paper_user(self.seed)
        if self.profile == "paper" and self.augmentation == "shift":
            col = physical.simulate_collection(
                rng, placement=physical.paper_base_placement(), user=user, duration_s=self.duration_s,
                rate_hz=self.rate_hz, noise=physical.NoiseProfile.named(self.noise),
            )
            for g in range(self.groups):
                yield g, shifted_collection(col, physical.PAPER_BIASES[g % len(physical.PAPER_BIASES)])
            return
        for g in range(self.groups):
            if self.profile == "paper":
                placement = physical.sample_placement(rng, "paper", g % len(physical.PAPER_BIASES))
            else:
                user = physical.sample_user(rng)
                placement = physical.sample_placement(rng, "desk", None, user=user)
            col = physical.simulate_collection(
                rng, placement=placement, user=user, duration_s=self.duration_s, rate_hz=self.rate_hz,
                noise=physical.NoiseProfile.named(self.noise),
            )
            yield g, col


def shifted_collection(col, bias_W):
    """``col`` with the device moved by ``bias_W`` (m, {W}): fingertip positions and both labels
    shifted, the headset's samples and the stylus in {D} unchanged (the paper's augmentation)."""
    b = np.asarray(bias_W, dtype=float)

    def move(pose):
        return Pose(pose.rotation, pose.translation + b)

    return replace(col, fingertip_W=np.asarray(col.fingertip_W, dtype=float) + b, truth=move(col.truth),
                   truth_qr=move(col.truth_qr))


@dataclass
class SimulatedPressSource:
    """Long simulated press sessions (``presses`` still presses each, at spread-out places), one per
    group, each with a new ``desk`` placement and a new user (``paper``: the paper's user at its
    placement moved by each of the 74 biases in turn, as the accuracy bench's ``paper`` protocol
    draws them, with fresh noise per session): what a lab that records its own
    calibration sessions against a reference pose would train on. Samples are then drawn from each
    session's presses like from a collection's stream. Labels are the true pose (no QR here).
    Each session has its own noise realisation (session bias, error field) under the ``noise``
    profile, so a group split holds out users, placements and noise fields together."""

    groups: int = 1000
    presses: int = 60
    seed: int = 0
    profile: str = "desk"
    noise: str = "field"

    def __post_init__(self) -> None:
        physical.NoiseProfile.named(self.noise)

    def collections(self) -> Iterator[tuple[int, object]]:
        rng = np.random.default_rng([self.seed, 11])
        noise = physical.NoiseProfile.named(self.noise)
        for g in range(self.groups):
            if self.profile == "paper":   # the paper's one user at its placement and 74 biases, in turn
                placement = physical.sample_placement(rng, "paper", g % len(physical.PAPER_BIASES))
                user = paper_user(0)
            else:
                placement, user = "desk", None
            sim = physical.simulate_press_session(rng, placement=placement, user=user, n_presses=self.presses,
                                                  min_separation_m=0.0, noise=noise)
            yield g, PressStream.from_presses(sim.presses, sim.truth)


def paper_user(seed: int = 0):
    """The one simulated user of the ``paper`` profile (the paper collected from a single user);
    the accuracy benchmark's ``paper`` protocol uses the same user. Its grip rotation is the one
    fitted to the paper's Table 8 (``user.PAPER_GRIP_ROTVEC_DEG``)."""
    return paper_grip(physical.sample_user(np.random.default_rng([seed, 101])))
