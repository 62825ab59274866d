"""One calibration session as the estimators see it: 6–9 presses (paper §2.2, §2.4, §3.4, §3.5)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hapticalign.core import Press, Pose
from hapticalign.errors import InputError
from hapticalign.sim_devices.physical.kinematics import TouchKinematics
from hapticalign.sim_devices.physical.motion import PRESS_SEPARATION_M, hmd_from_eye, sample_press_targets
from hapticalign.sim_devices.physical.noise import NoiseProfile
from hapticalign.sim_devices.physical.placement import sample_placement
from hapticalign.sim_devices.physical.user import SimUser, sample_user
from hapticalign.sim_devices.xr_frames import app_pose, app_position

# Assumed: the head stays near the origin (paper §2.3): σ of the session's head position and of
# its movement between presses (m), σ of the head roll (deg).
HEAD_POSITION_STD_M = 0.02
HEAD_MOVE_STD_M = 0.015
HEAD_ROLL_STD_DEG = 2.0
# Assumed: time between presses (s) and the device-to-host clock offset range (ns).
PRESS_INTERVAL_S = (1.5, 4.0)


@dataclass
class SimSession:
    """A simulated session: the presses as measured plus everything true behind them.

    ``truth`` is T_W_D; ``true_fingertips_W`` (N, 3) the true fingertip positions in {W} (m);
    ``true_pen_rotations`` R_D_P per press as it was (the presses carry the reported one);
    ``gross_indices`` the presses given a gross fingertip error; ``true_grips`` T_P_F per press;
    ``true_hmd`` T_W_H per press; ``joints`` (N, 6) the Touch joints at each press.
    """

    presses: list[Press]
    truth: Pose
    user: SimUser
    true_fingertips_W: np.ndarray
    gross_indices: list[int]
    noise: NoiseProfile
    true_grips: list[Pose] = field(default_factory=list)
    true_hmd: list[Pose] = field(default_factory=list)
    joints: np.ndarray | None = None
    true_pen_rotations: list = field(default_factory=list)

    def to_json(self, convention: str = "internal") -> dict:
        """The session as one ``hapticalign estimate`` input object, world values in ``convention``
        (internal, openxr or unity); the pen pose stays in {D}."""
        out = []
        for p in self.presses:
            d = p.to_json()
            d["hmd_position"] = app_position(p.hmd_position, convention)
            if p.fingertip_orientation is not None:
                d["fingertip_position"], d["fingertip_orientation"] = app_pose(
                    Pose(p.fingertip_orientation, p.fingertip_position), convention)
            else:
                d["fingertip_position"] = app_position(p.fingertip_position, convention)
            out.append(d)
        return {"presses": out}

    def truth_json(self, convention: str = "internal") -> dict:
        """T_W_D as ``{"position", "orientation"}`` in ``convention``."""
        position, quat = app_pose(self.truth, convention)
        return {"position": position, "orientation": quat}


def resolve_placement(rng: np.random.Generator, placement, user: SimUser) -> Pose:
    if isinstance(placement, Pose):
        return placement
    if isinstance(placement, str):
        return sample_placement(rng, placement, user=user)
    raise InputError(f"placement: expected 'desk', 'paper' or a Pose, got {type(placement).__name__}")


def simulate_press_session(
    rng: np.random.Generator,
    *,
    placement="desk",
    user: SimUser | None = None,
    n_presses: int | None = None,
    noise: NoiseProfile | None = None,
    cluster_radius_m: float | None = None,
    gross_errors: int = 0,
    gross_error_m: tuple[float, float] = (0.01, 0.03),
    min_separation_m: float = PRESS_SEPARATION_M,
) -> SimSession:
    """Simulate one calibration session; see SimSession. Deterministic for a given rng state."""
    noise = NoiseProfile.default() if noise is None else noise
    user = sample_user(rng) if user is None else user
    truth = resolve_placement(rng, placement, user)
    n = int(rng.integers(6, 10)) if n_presses is None else int(n_presses)
    if n < 1:
        raise InputError(f"n_presses: must be ≥ 1, got {n}")
    if not 0 <= gross_errors <= n:
        raise InputError(f"gross_errors: must be within 0…{n}, got {gross_errors}")
    kin = TouchKinematics()
    targets = sample_press_targets(
        rng, kin, truth, user, n, min_separation_m=min_separation_m, cluster_radius_m=cluster_radius_m
    )
    sn = noise.sample_session(rng)
    forced = set(int(i) for i in rng.choice(n, size=gross_errors, replace=False)) if gross_errors else set()
    eye0 = rng.normal(0.0, HEAD_POSITION_STD_M, 3)
    t_ns = int(rng.integers(1, 10**12))
    host_offset_ns = int(rng.integers(-(10**9), 10**9))
    presses, hmds, gross = [], [], []
    for i, tgt in enumerate(targets):
        eye = eye0 + rng.normal(0.0, HEAD_MOVE_STD_M, 3)
        f_true = tgt.T_W_F.translation
        hmd_true = hmd_from_eye(user, eye, f_true, np.radians(rng.normal(0.0, HEAD_ROLL_STD_DEG)))
        hmd_meas = sn.measure_hmd(rng, hmd_true)
        f_meas, was_gross = sn.measure_fingertip(rng, tgt.T_W_F, hmd_true.translation)
        pos = f_meas.translation
        if i in forced:
            pos = pos + sn.gross_error(rng, gross_error_m)
            was_gross = True
        if was_gross:
            gross.append(i)
        t_ns += int(rng.uniform(*PRESS_INTERVAL_S) * 1e9)
        presses.append(Press(
            hmd_position=hmd_meas.translation,
            fingertip_position=pos,
            pen_position=tgt.T_D_P.translation.copy(),
            # the device reports the gimbal through its potentiometers' gain errors
            pen_orientation=kin.rotations(sn.reported_joints(tgt.joints))[0],
            fingertip_orientation=f_meas.rotation,
            device_time_ns=t_ns,
            host_time_ns=t_ns + host_offset_ns,
        ))
        hmds.append(hmd_true)
    return SimSession(
        presses=presses,
        truth=truth,
        user=user,
        true_fingertips_W=np.array([t.T_W_F.translation for t in targets]),
        gross_indices=gross,
        noise=noise,
        true_grips=[t.grip for t in targets],
        true_hmd=hmds,
        joints=np.array([t.joints for t in targets]),
        true_pen_rotations=[t.T_D_P.rotation for t in targets],
    )
