"""The paper's collection session (§2.3): the stylus, HMD and fingertip sampled periodically while
the user moves the stylus through varied poses, with the device's pose as the QR code gives it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hapticalign.core import CollectionSamples
from hapticalign.errors import InputError
from hapticalign.sim_devices.physical.kinematics import TouchKinematics
from hapticalign.sim_devices.physical.motion import R_GAZE_VIEW, look_at_many, sample_press_targets
from hapticalign.sim_devices.physical.noise import NoiseProfile
from hapticalign.sim_devices.physical.scenario import HEAD_SWAY_HZ, HEAD_SWAY_STD_M
from hapticalign.sim_devices.physical.session import HEAD_POSITION_STD_M, resolve_placement
from hapticalign.sim_devices.physical.trajectory import Trajectory
from hapticalign.sim_devices.physical.user import SimUser, sample_user

# Assumed: the user moves between freely chosen poses in 0.8–1.6 s each.
WAYPOINT_MOVE_S = (0.8, 1.6)


@dataclass
class Collection(CollectionSamples):
    """A simulated collection (``CollectionSamples``; ``time_ns`` on the device clock, from 0), plus
    what only a simulation knows: the user, ``fingertip_true_W`` (N, 3) the hand's true position at
    each sample time, ``gross`` (N,) which samples got a gross tracking error, and the noise profile.
    """

    user: SimUser
    fingertip_true_W: np.ndarray
    gross: np.ndarray
    noise: NoiseProfile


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

    def world(t: np.ndarray):
        """Pen T_D_P (its rotation as the device reports it: the gimbal's gain errors), fingertip
        T_W_F and HMD T_W_H at the times, all true, vectorised."""
        q, off, r_pf = traj.sample(t)
        p_dp, r_dp = kin.positions(q), kin.rotations(q)
        r_dp_reported = kin.rotations(sn.reported_joints(q)) if np.any(sn.gimbal_gain) else r_dp
        f_pos = truth.apply(p_dp + r_dp.apply(off))
        f_rot = truth.rotation * r_dp * r_pf
        eye = eye0 + (sway_amp[None] * np.sin(2 * np.pi * sway_hz[None] * t[:, None, None] + sway_phase[None])).sum(axis=2)
        h_rot = look_at_many(eye, f_pos)
        return p_dp, r_dp_reported, f_pos, f_rot, eye + h_rot.apply(user.hmd_offset_H), h_rot * R_GAZE_VIEW

    # The first samples show the hand before t = 0: start the clock one latency in.
    times = noise.latency_s + np.arange(int(round(duration_s * rate_hz))) / rate_hz
    n = len(times)
    p_dp, r_dp, f_true, _, h_pos, h_rot = world(times)
    # each hand sample shows the hand one latency earlier, the latency drawn per sample
    latency = noise.sample_latency(rng, n) if noise.latency_std_s > 0 else noise.latency_s
    _, _, f_shown, f_rot_shown, h_shown, _ = world(times - latency)
    h_meas, h_rot_meas = sn.measure_hmds(rng, h_pos, h_rot)
    f_meas, f_rot_meas, gross = sn.measure_fingertips(rng, f_shown, f_rot_shown, h_shown)
    tracked = _tracked_mask(rng, times - latency, noise)
    f_meas[~tracked] = np.nan
    f_quat = f_rot_meas.as_quat()
    f_quat[~tracked] = np.nan
    return Collection(
        time_ns=np.round(times * 1e9).astype(np.int64),
        tracked=tracked,
        truth=truth,
        truth_qr=sn.measure_qr(rng, truth, eye0),
        user=user,
        gross=gross & tracked,
        noise=noise,
        hmd_W=h_meas,
        hmd_quat_W=h_rot_meas.as_quat(),
        fingertip_W=f_meas,
        fingertip_quat_W=f_quat,
        pen_position_D=p_dp,
        pen_quat_D=r_dp.as_quat(),
        fingertip_true_W=f_true,
    )


def _tracked_mask(rng: np.random.Generator, shown_s: np.ndarray, noise: NoiseProfile) -> np.ndarray:
    """False where the hand is occluded: dropouts start as a Poisson process and last 0.1–0.5 s."""
    tracked = np.ones(len(shown_s), dtype=bool)
    if noise.dropout_rate_hz <= 0 or len(shown_s) == 0:
        return tracked
    t = shown_s[0] + rng.exponential(1.0 / noise.dropout_rate_hz)
    while t < shown_s[-1]:
        dur = rng.uniform(*noise.dropout_duration_s)
        tracked[(shown_s >= t) & (shown_s < t + dur)] = False
        t += dur + rng.exponential(1.0 / noise.dropout_rate_hz)
    return tracked
