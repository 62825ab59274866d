"""The physical-setup simulator: a seeded model of the Touch, the user, hand tracking and placements.

Used by the device simulators, the dataset builder and the benchmarks. Parameters and their sources
are listed in docs/simulation.md.
"""
from hapticalign.sim_devices.physical.collection import Collection, simulate_collection
from hapticalign.sim_devices.physical.kinematics import (
    PUBLISHED_WORKSPACE_MM,
    TouchKinematics,
    from_openhaptics_joints,
    to_openhaptics_joints,
)
from hapticalign.sim_devices.physical.noise import NoiseProfile, SessionNoise
from hapticalign.sim_devices.physical.placement import PAPER_BIASES, paper_base_placement, sample_placement
from hapticalign.sim_devices.physical.scenario import BUTTON_1, BUTTON_2, Scenario
from hapticalign.sim_devices.physical.session import SimSession, simulate_press_session
from hapticalign.sim_devices.physical.user import SimUser, sample_user

__all__ = [
    "BUTTON_1",
    "BUTTON_2",
    "Collection",
    "Scenario",
    "simulate_collection",
    "PAPER_BIASES",
    "PUBLISHED_WORKSPACE_MM",
    "NoiseProfile",
    "SessionNoise",
    "SimSession",
    "SimUser",
    "TouchKinematics",
    "paper_base_placement",
    "sample_placement",
    "sample_user",
    "simulate_press_session",
    "from_openhaptics_joints",
    "to_openhaptics_joints",
]
