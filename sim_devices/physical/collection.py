"""The paper's collection session (§2.3): the stylus, HMD and fingertip sampled periodically while
the user moves the stylus through varied poses, with the device's pose as the QR code gives it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hapticalign.core import Pose
from hapticalign.errors import InputError
from hapticalign.sim_devices.physical.kinematics import TouchKinematics
from hapticalign.sim_devices.physical.motion import hmd_from_eye, sample_press_targets
from hapticalign.sim_devices.physical.noise import NoiseProfile
from hapticalign.sim_devices.physical.scenario import HEAD_SWAY_HZ, HEAD_SWAY_STD_M
from hapticalign.sim_devices.physical.session import HEAD_POSITION_STD_M, resolve_placement
from hapticalign.sim_devices.physical.trajectory import Trajectory
from hapticalign.sim_devices.physical.user import SimUser, sample_user

# Assumed: the user moves between freely chosen poses in 0.8–1.6 s each.
WAYPOINT_MOVE_S = (0.8, 1.6)


@dataclass
class Collection:
    """Periodic samples (N of them), all measured values as the devices report them.

    ``time_ns`` int64 (device clock, from 0); ``hmd_W`` (N, 3) m; ``hmd_quat_W`` (N, 4) R_W_H;
    ``fingertip_W`` (N, 3) m and ``fingertip_quat_W`` (N, 4) R_W_F, NaN where ``tracked`` is
    False; ``pen_position_D`` (N, 3) m and ``pen_quat_D`` (N, 4): T_D_P. ``truth`` is T_W_D,
    ``truth_qr`` T_W_D as the QR code measured it once; ``fingertip_true_W`` (N, 3) the hand's
    true position at each sample time.
    """

    time_ns: np.ndarray
    hmd_W: np.ndarray
    hmd_quat_W: np.ndarray
    fingertip_W: np.ndarray
    fingertip_quat_W: np.ndarray
    pen_position_D: np.ndarray
    pen_quat_D: np.ndarray
    tracked: np.ndarray
    truth: Pose
    truth_qr: Pose
    user: SimUser
    fingertip_true_W: np.ndarray
    gross: np.ndarray
    noise: NoiseProfile

    def __len__(self) -> int:
        return len(self.time_ns)


def simulate_collection(
    rng: np.random.Generator,
    *,
    placement="paper",
    user: SimUser | None = None,
    duration_s: float = 60.0,
    rate_hz: float = 30.0,
    noise: NoiseProfile | None = None,
) -> Collection:
    """Simulate one §2.3 collection session (see Collection)."""
    if duration_s <= 0 or rate_hz <= 0:
        raise InputError(f"duration_s and rate_hz must be > 0, got {duration_s}, {rate_hz}")
    noise = NoiseProfile.default() if noise is None else noise
    user = sample_user(rng) if user is None else user
    truth = resolve_placement(rng, placement, user)
    kin = TouchKinematics()
    sn = noise.sample_session(rng)
    n_way = int(np.ceil(duration_s / WAYPOINT_MOVE_S[0])) + 1
    waypoints = sample_press_targets(rng, kin, truth, user, n_way, min_separation_m=0.0)
    traj = Trajectory(kin, waypoints[0].joints, waypoints[0].grip)
    for w in waypoints[1:]:
        traj.move(rng.uniform(*WAYPOINT_MOVE_S), w.joints, w.grip)
        if traj.end_time > duration_s + noise.latency_s:
            break

    eye0 = rng.normal(0.0, HEAD_POSITION_STD_M, 3)
    sway_amp = rng.normal(0.0, HEAD_SWAY_STD_M, (3, 3))
    sway_hz = rng.uniform(*HEAD_SWAY_HZ, (3, 3))
    sway_phase = rng.uniform(0, 2 * np.pi, (3, 3))

    def fingertip(t: float) -> Pose:
        return truth @ traj.stylus_pose(t) @ traj.grip(t)

    def hmd(t: float) -> Pose:
        eye = eye0 + (sway_amp * np.sin(2 * np.pi * sway_hz * t + sway_phase)).sum(axis=1)
        return hmd_from_eye(user, eye, fingertip(t).translation)

    # The first samples show the hand before t = 0: start the clock one latency in.
    times = noise.latency_s + np.arange(int(duration_s * rate_hz)) / rate_hz
    n = len(times)
    out = {k: np.full((n, d), np.nan) for k, d in
           (("hmd_W", 3), ("hmd_quat_W", 4), ("fingertip_W", 3), ("fingertip_quat_W", 4),
            ("pen_position_D", 3), ("pen_quat_D", 4), ("fingertip_true_W", 3))}
    tracked = np.ones(n, dtype=bool)
    gross = np.zeros(n, dtype=bool)
    occluded_until = -1.0
    for k, t in enumerate(times):
        T_D_P = traj.stylus_pose(t)
        h = sn.measure_hmd(rng, hmd(t))
        out["pen_position_D"][k], out["pen_quat_D"][k] = T_D_P.translation, T_D_P.quat_xyzw
        out["hmd_W"][k], out["hmd_quat_W"][k] = h.translation, h.quat_xyzw
        out["fingertip_true_W"][k] = fingertip(t).translation
        shown = t - noise.latency_s
        if noise.dropout_rate_hz > 0 and shown >= occluded_until and rng.random() < noise.dropout_rate_hz / rate_hz:
            occluded_until = shown + rng.uniform(*noise.dropout_duration_s)
        if shown < occluded_until:
            tracked[k] = False
            continue
        f, gross[k] = sn.measure_fingertip(rng, fingertip(shown), hmd(shown).translation)
        out["fingertip_W"][k], out["fingertip_quat_W"][k] = f.translation, f.quat_xyzw
    return Collection(
        time_ns=np.round(times * 1e9).astype(np.int64),
        tracked=tracked,
        truth=truth,
        truth_qr=sn.measure_qr(rng, truth, eye0),
        user=user,
        gross=gross,
        noise=noise,
        **out,
    )
