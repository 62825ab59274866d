"""One seeded, time-continuous scripted calibration for the simulated Touch and headset.

The simulated Touch (1 kHz on a pty) and the simulated headset (zenoh) each build
``Scenario(seed, ...)`` with the same arguments and so see the same world: everything is drawn from
``numpy.random.default_rng(seed)`` in a fixed order. Time ``t_s`` runs from 0 to ``duration_s``.

Script: the stylus starts in the inkwell, is lifted out, and visits each press pose on a
minimum-jerk path; for ``hold_s`` centred on each press (button 1 goes down at the press time and
stays down ``button_hold_s``) the hand drifts slowly through the press pose, at
``press_drift_m_s`` at the press itself (a hand pressing a button is not a clamp: a wrong hand-lag
setting then shows in the capture), except for the presses in ``moving_press_indices``, which it
passes through at speed. ``press_drift_m_s=0`` holds it still. Optionally button 2 is tapped ``end_tap_delay_s`` after the last
press's still window (a user does not tap at once; a daemon finishes the session on that tap).
"""
from __future__ import annotations

import numpy as np

from hapticalign.core import Pose
from hapticalign.errors import InputError
from hapticalign.sim_devices.physical.kinematics import TouchKinematics
from scipy.spatial.transform import Rotation

from hapticalign.sim_devices.physical.motion import (PRESS_SEPARATION_M, R_GAZE_VIEW, hmd_from_eye, look_at_many,
                                                     sample_press_targets)

# Peak / mean speed of a minimum-jerk sweep (at its midpoint): 30 s^2 (1 - s)^2 at s = 1/2.
MIN_JERK_PEAK = 1.875
from hapticalign.sim_devices.physical.noise import NoiseProfile
from hapticalign.sim_devices.physical.ticks import TickSamples
from hapticalign.sim_devices.physical.session import HEAD_POSITION_STD_M, HEAD_ROLL_STD_DEG, resolve_placement
from hapticalign.sim_devices.physical.trajectory import Trajectory
from hapticalign.sim_devices.physical.user import SimUser, sample_user

BUTTON_1 = 0x1
BUTTON_2 = 0x2
# Assumed: head sway while pressing (amplitude σ per axis, m; frequencies Hz).
HEAD_SWAY_STD_M = 0.006
HEAD_SWAY_HZ = (0.1, 0.4)
# Joint-space swing (rad) of a press passed at speed, and how long the pass takes (s).
MOVING_SWING_RAD = 0.12
MOVING_PASS_S = 0.35
# Assumed: speed (m/s) of the hand's slow drift through a press, at the press (below the daemon's
# 5 cm/s "moving" limit; a minimum-jerk sweep of ``hold_s``, still at its ends).
PRESS_DRIFT_M_S = 0.02
# Dropouts near a press only when the press is listed as untracked (± this, s).
PRESS_VISIBLE_MARGIN_S = 0.4


class Scenario:
    """See the module docstring. All poses are true unless a method says ``measure``."""

    def __init__(
        self,
        seed: int,
        *,
        placement="desk",
        n_presses: int = 8,
        noise: NoiseProfile | None = None,
        moving_press_indices=(),
        untracked_press_indices=(),
        gross_press_indices=(),
        user: SimUser | None = None,
        cluster_radius_m: float | None = None,
        min_separation_m: float = PRESS_SEPARATION_M,
        hold_s: float = 0.5,
        button_hold_s: float = 0.15,
        move_s: tuple[float, float] = (1.0, 2.0),
        lead_in_s: float = 1.0,
        end_tap: bool = True,
        end_tap_delay_s: float = 1.5,
        press_drift_m_s: float = PRESS_DRIFT_M_S,
    ) -> None:
        self.seed = int(seed)
        rng = np.random.default_rng(self.seed)
        self.noise = NoiseProfile.default() if noise is None else noise
        self.n_presses = int(n_presses)
        for name, idx in (("moving_press_indices", moving_press_indices),
                          ("untracked_press_indices", untracked_press_indices),
                          ("gross_press_indices", gross_press_indices)):
            bad = [i for i in idx if not 0 <= int(i) < self.n_presses]
            if bad:
                raise InputError(f"{name}: {bad} outside 0…{self.n_presses - 1}")
        if button_hold_s >= hold_s:
            raise InputError(f"button_hold_s ({button_hold_s}) must be shorter than hold_s ({hold_s})")
        self.moving_press_indices = tuple(sorted(int(i) for i in moving_press_indices))
        self.untracked_press_indices = tuple(sorted(int(i) for i in untracked_press_indices))
        self.gross_press_indices = tuple(sorted(int(i) for i in gross_press_indices))
        self.button_hold_s = float(button_hold_s)
        self.kin = TouchKinematics()
        self.user = sample_user(rng) if user is None else user
        self.truth: Pose = resolve_placement(rng, placement, self.user)
        self.targets = sample_press_targets(
            rng, self.kin, self.truth, self.user, self.n_presses,
            min_separation_m=min_separation_m, cluster_radius_m=cluster_radius_m,
        )
        self.session_noise = self.noise.sample_session(rng)

        self.press_drift_m_s = float(press_drift_m_s)
        # drift directions from a stream of their own, so the rest of the world is the same with or without
        drift_rng = np.random.default_rng([self.seed, 0xD41F7])
        traj = Trajectory(self.kin, self.kin.home_joints_rad, self.user.grip)
        traj.hold(lead_in_s)
        press_times = []
        for i, tgt in enumerate(self.targets):
            if i in self.moving_press_indices:
                swing = self._swing(rng, tgt.joints)
                traj.move(rng.uniform(*move_s), tgt.joints - swing, tgt.grip)
                press_times.append(traj.end_time + MOVING_PASS_S / 2)
                traj.move(MOVING_PASS_S, tgt.joints + swing)
            else:
                drift = self._drift(drift_rng, tgt.joints, press_drift_m_s * hold_s / MIN_JERK_PEAK / 2)
                traj.move(rng.uniform(*move_s), tgt.joints - drift, tgt.grip)
                press_times.append(traj.end_time + hold_s / 2)
                traj.move(hold_s, tgt.joints + drift)
        self.press_times_s = np.array(press_times)
        traj.hold(end_tap_delay_s)
        self.end_tap_time_s = traj.end_time if end_tap else None
        traj.hold(0.5 + (self.button_hold_s if end_tap else 0.0))
        self.trajectory = traj
        self.duration_s = traj.end_time

        self._eye0 = rng.normal(0.0, HEAD_POSITION_STD_M, 3)
        self._sway_amp = rng.normal(0.0, HEAD_SWAY_STD_M, (3, 3))
        self._sway_hz = rng.uniform(*HEAD_SWAY_HZ, (3, 3))
        self._sway_phase = rng.uniform(0, 2 * np.pi, (3, 3))
        self._roll = np.radians(rng.normal(0.0, HEAD_ROLL_STD_DEG))
        self._dropouts = self._draw_dropouts(rng)
        self._gross_vectors = {i: self.session_noise.gross_error(rng) for i in self.gross_press_indices}
        self._bounces = self._draw_bounces(rng)
        # where a docked stylus sits in {D}: the simulated Touch flags the inkwell there
        self.inkwell_position_m = self.kin.forward(self.kin.home_joints_rad).translation

    # -- script construction -------------------------------------------------------------------
    def _swing(self, rng: np.random.Generator, q: np.ndarray) -> np.ndarray:
        for _ in range(200):
            d = np.zeros(6)
            v = rng.normal(size=3)
            d[:3] = v / np.linalg.norm(v) * MOVING_SWING_RAD
            if self.kin.reachable(np.vstack([q - d, q + d])).all():
                return d
        raise InputError("could not find a reachable fast pass through a moving press")

    def _drift(self, rng: np.random.Generator, q: np.ndarray, half_m: float) -> np.ndarray:
        """Arm-joint offset d (rad) moving the stylus ``half_m`` (m) in a random direction: the
        drift runs q - d -> q + d, through the press pose q halfway. Zero for ``half_m`` 0."""
        d = np.zeros(6)
        if half_m <= 0:
            return d
        p0 = self.kin.forward(q).translation
        for _ in range(200):
            v = rng.normal(size=3)
            d[:3] = v / np.linalg.norm(v) * 1e-3
            step = np.linalg.norm(self.kin.forward(q + d).translation - p0)
            if step > 1e-7:
                d[:3] *= half_m / step            # small: linear in the joints
                if self.kin.reachable(np.vstack([q - d, q + d])).all():
                    return d.copy()
        raise InputError("could not find a reachable drift through a press")

    def _draw_dropouts(self, rng: np.random.Generator) -> list[tuple[float, float]]:
        out = []
        rate = self.noise.dropout_rate_hz
        if rate > 0:
            t = rng.exponential(1.0 / rate)
            while t < self.duration_s:
                dur = rng.uniform(*self.noise.dropout_duration_s)
                near = np.abs(self.press_times_s - np.clip(self.press_times_s, t, t + dur)) < PRESS_VISIBLE_MARGIN_S
                if not near.any():
                    out.append((t, t + dur))
                t += dur + rng.exponential(1.0 / rate)
        for i in self.untracked_press_indices:
            tp = self.press_times_s[i]
            out.append((tp - PRESS_VISIBLE_MARGIN_S, tp + PRESS_VISIBLE_MARGIN_S))
        return sorted(out)

    def _draw_bounces(self, rng: np.random.Generator) -> list[tuple[float, np.ndarray]]:
        """Per button edge: (edge time s, the extra level toggles in the bounce after it, s).

        A bounce of U(button_bounce_s) after each edge, 1–4 toggles at random times within it
        (an even number, so the level settles where the edge put it). Drawn only when modelled,
        so that profiles without bounce keep their random streams."""
        lo, hi = self.noise.button_bounce_s
        if hi <= 0:
            return []
        edges = list(self.press_times_s) + list(self.press_times_s + self.button_hold_s)
        if self.end_tap_time_s is not None:
            edges += [self.end_tap_time_s, self.end_tap_time_s + self.button_hold_s]
        out = []
        for t in sorted(edges):
            dur = rng.uniform(lo, hi)
            k = 2 * int(rng.integers(1, 3))
            out.append((float(t), np.sort(t + rng.uniform(0.0, dur, k))))
        return out

    def _bounced(self, t_s: float) -> bool:
        """Whether the level at t is flipped by a bounce (an odd number of toggles passed)."""
        for t0, toggles in self._bounces:
            if t0 <= t_s < toggles[-1]:
                return bool(np.sum(toggles <= t_s) % 2)
        return False

    # -- truth ---------------------------------------------------------------------------------
    @property
    def true_fingertips_W(self) -> np.ndarray:
        """(N, 3) true fingertip positions (m, {W}) at the presses."""
        return np.array([t.T_W_F.translation for t in self.targets])

    @property
    def dropouts(self) -> list[tuple[float, float]]:
        """Intervals (s) in which the hand is occluded (in the hand's own time, before latency)."""
        return list(self._dropouts)

    def joints(self, t_s: float) -> np.ndarray:
        """Touch joints (rad, (waist, shoulder, elbow, yaw, pitch, roll)) at t."""
        return self.trajectory.joints(t_s)

    def stylus_pose(self, t_s: float) -> Pose:
        """T_D_P (m) at t."""
        return self.trajectory.stylus_pose(t_s)

    def reported_stylus_pose(self, t_s: float) -> Pose:
        """T_D_P as the device reports it at t: the rotation through the gimbal's gain errors."""
        q = self.trajectory.joints(t_s)
        if not np.any(self.session_noise.gimbal_gain):
            return self.kin.forward(q)
        return self.kin.forward(self.session_noise.reported_joints(q))

    def sample_ticks(self, times_s, joints: bool = True) -> TickSamples:
        """``reported_stylus_pose``, ``buttons`` and ``joints`` at many times (s) at once, batched
        (one ``Rotation`` for all of them): what the simulated Touch sends, a block of ticks a turn."""
        t = np.asarray(times_s, dtype=float)
        q = self.trajectory.joints_at(t)
        q_reported = self.session_noise.reported_joints(q) if np.any(self.session_noise.gimbal_gain) else q
        return TickSamples(self.kin.positions(q_reported), self.kin.rotation_matrices(q_reported),
                           self.buttons_at(t), q if joints else None)

    def buttons_at(self, times_s) -> np.ndarray:
        """``buttons`` at many times (s) at once: (N,) bit masks."""
        t = np.asarray(times_s, dtype=float)
        b1 = np.any((self.press_times_s[None, :] <= t[:, None]) &
                    (t[:, None] < self.press_times_s[None, :] + self.button_hold_s), axis=1)
        tap = self.end_tap_time_s
        b2 = np.zeros(len(t), bool) if tap is None else (tap <= t) & (t < tap + self.button_hold_s)
        if self._bounces and len(t):
            flipped = np.zeros(len(t), bool)
            decided = np.zeros(len(t), bool)      # the first bounce window holding t decides, as in _bounced
            lo, hi = t.min(), t.max()
            for t0, toggles in self._bounces:
                if t0 > hi or toggles[-1] <= lo:
                    continue                      # no tick of this block in its window
                inside = ~decided & (t0 <= t) & (t < toggles[-1])
                flipped[inside] = (np.sum(toggles[None, :] <= t[inside, None], axis=1) % 2).astype(bool)
                decided |= inside
            near_tap = np.zeros(len(t), bool) if tap is None else (
                (np.abs(t - tap) < 0.05) | (np.abs(t - tap - self.button_hold_s) < 0.05))
            b2 = np.where(flipped & near_tap, ~b2, b2)
            b1 = np.where(flipped & ~near_tap, ~b1, b1)
        return np.where(b1, BUTTON_1, 0) | np.where(b2, BUTTON_2, 0)

    def buttons(self, t_s: float) -> int:
        """Button bitmask at t: bit 0 = button 1 (each press), bit 1 = button 2 (end tap); with the
        profile's contact bounce after each edge."""
        mask = 0
        b1 = bool(np.any((self.press_times_s <= t_s) & (t_s < self.press_times_s + self.button_hold_s)))
        b2 = self.end_tap_time_s is not None and self.end_tap_time_s <= t_s < self.end_tap_time_s + self.button_hold_s
        if self._bounces and self._bounced(t_s):
            near_tap = self.end_tap_time_s is not None and (
                abs(t_s - self.end_tap_time_s) < 0.05 or abs(t_s - self.end_tap_time_s - self.button_hold_s) < 0.05)
            if near_tap:
                b2 = not b2
            else:
                b1 = not b1
        if b1:
            mask |= BUTTON_1
        if b2:
            mask |= BUTTON_2
        return mask

    def fingertip_pose_true(self, t_s: float) -> Pose:
        """T_W_F at t."""
        return self.truth @ self.trajectory.stylus_pose(t_s) @ self.trajectory.grip(t_s)

    def eye_position(self, t_s: float) -> np.ndarray:
        sway = self._sway_amp * np.sin(2 * np.pi * self._sway_hz * t_s + self._sway_phase)
        return self._eye0 + sway.sum(axis=1)

    def hmd_pose(self, t_s: float) -> Pose:
        """T_W_H at t: the head near the origin, looking at the fingertip."""
        return hmd_from_eye(self.user, self.eye_position(t_s), self.fingertip_pose_true(t_s).translation, self._roll)

    def true_poses_at(self, times_s) -> tuple[np.ndarray, Rotation, np.ndarray, Rotation]:
        """``fingertip_pose_true`` and ``hmd_pose`` at many times (s) at once: fingertip positions
        (N, 3) and rotations R_W_F, HMD positions (N, 3) and rotations R_W_H, all {W}, true."""
        t = np.asarray(times_s, dtype=float)
        q, grip_offset, R_P_F = self.trajectory.sample(t)
        R_D_P = Rotation.from_matrix(self.kin.rotation_matrices(q))
        f_pos = self.truth.apply(self.kin.positions(q) + R_D_P.apply(grip_offset))
        f_rot = self.truth.rotation * R_D_P * R_P_F
        eye = self._eye0 + (self._sway_amp[None] * np.sin(2 * np.pi * self._sway_hz[None] * t[:, None, None]
                                                             + self._sway_phase[None])).sum(axis=2)
        gaze = look_at_many(eye, f_pos) * Rotation.from_rotvec([self._roll, 0.0, 0.0])
        return f_pos, f_rot, eye + gaze.apply(self.user.hmd_offset_H), gaze * R_GAZE_VIEW

    def measure_hmds_at(self, times_s, rng: np.random.Generator) -> tuple[np.ndarray, Rotation]:
        """``measure_hmd`` at many times (s) at once (the session noise's batched draw)."""
        _, _, h_pos, h_rot = self.true_poses_at(times_s)
        return self.session_noise.measure_hmds(rng, h_pos, h_rot)

    def measure_fingertips_at(self, times_s, rng: np.random.Generator) -> tuple[np.ndarray, Rotation, np.ndarray]:
        """``measure_fingertip`` at many times (s) at once: positions (N, 3), rotations, tracked (N,).
        Each sample shows the hand one latency earlier (drawn per sample); untracked rows are NaN."""
        t = np.asarray(times_s, dtype=float)
        n = len(t)
        tracked = np.array([self.is_tracked(ti) for ti in t.tolist()], dtype=bool)
        latency = self.noise.sample_latency(rng, n) if self.noise.latency_std_s > 0 else np.full(n, self.noise.latency_s)
        shown = t - latency
        f_pos, f_rot, h_pos, _ = self.true_poses_at(shown)
        pos, rot, _ = self.session_noise.measure_fingertips(rng, f_pos, f_rot, h_pos)
        for i, vec in self._gross_vectors.items():
            pos[np.abs(shown - self.press_times_s[i]) < PRESS_VISIBLE_MARGIN_S] += vec
        pos[~tracked] = np.nan
        return pos, rot, tracked

    # -- measurements --------------------------------------------------------------------------
    def is_tracked(self, t_s: float) -> bool:
        """Whether the hand tracker sees the hand in the frame it delivers at t (latency applied)."""
        shown = t_s - self.noise.latency_s
        return not any(a <= shown < b for a, b in self._dropouts)

    def measure_hmd(self, t_s: float, rng: np.random.Generator) -> Pose:
        """T_W_H as the headset reports it at t."""
        return self.session_noise.measure_hmd(rng, self.hmd_pose(t_s))

    def measure_fingertip(self, t_s: float, rng: np.random.Generator) -> tuple[Pose | None, bool]:
        """T_W_F as hand tracking reports it at t: the hand at t − latency, with its errors.

        Returns (None, False) while the hand is occluded.
        """
        if not self.is_tracked(t_s):
            return None, False
        # the latency varies per sample (mean noise.latency_s); is_tracked uses the mean
        shown = t_s - (self.noise.sample_latency(rng) if self.noise.latency_std_s > 0 else self.noise.latency_s)
        pose, _ = self.session_noise.measure_fingertip(rng, self.fingertip_pose_true(shown), self.hmd_pose(shown).translation)
        for i, vec in self._gross_vectors.items():
            tp = self.press_times_s[i]
            if abs(shown - tp) < PRESS_VISIBLE_MARGIN_S:
                pose = Pose(pose.rotation, pose.translation + vec)
        return pose, True
