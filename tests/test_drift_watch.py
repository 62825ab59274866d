"""The drift watch (daemon/drift_watch.py) on check presses built by hand from a known pose:
fᵢ = R_W_D (pᵢ + Rᵢ o) + t_W_D, with noise drawn here at the noise model's own σ."""
import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import Estimate, Pose, Press
from hapticalign.daemon.drift_watch import DriftWatch

R = Rotation.from_euler("z", 90, degrees=True)      # device x → world y
T = np.array([0.45, 0.0, -0.25])                     # 45 cm ahead, 25 cm below the head
O = np.array([0.0, 0.017, -0.036])                   # fingertip in {P}
HEAD = np.zeros(3)


def _cal():
    return Estimate(pose=Pose(R, T), method="geometric", position_std_m=np.full(3, 1e-3),
                    rotation_std_deg=np.full(3, 0.1), covariance=np.diag([3e-6] * 3 + [1e-6] * 3),
                    extras={"fingertip_offset_P": O.tolist(), "fingertip_offset_std_m": [1e-3] * 3})


def _press(rng, shift=np.zeros(3), noise_m=0.003):
    p = rng.uniform([-0.15, -0.05, -0.08], [0.15, 0.15, 0.08])   # inside the Touch's workspace (m, {D})
    rp = Rotation.from_rotvec(rng.normal(0, 0.4, 3))
    f = R.apply(p + rp.apply(O)) + T + shift + rng.normal(0, noise_m, 3)
    return Press(hmd_position=HEAD, fingertip_position=f, pen_position=p, pen_orientation=rp)


def test_exact_presses_are_near_zero_and_never_alarm():
    rng = np.random.default_rng(3)
    w = DriftWatch(_cal())
    for _ in range(100):
        r = w.check(_press(rng, noise_m=0.0))
        assert r.d2 < 1e-12 and r.residual_m < 1e-9
    assert not w.alarm and w.status_json()["checks"] == 100 and w.status_json()["guidance"] == ""


def test_a_3_cm_move_is_flagged_within_a_few_presses_and_stays_flagged():
    rng = np.random.default_rng(4)
    w = DriftWatch(_cal())
    for _ in range(30):
        w.check(_press(rng))
    assert not w.alarm, w.status_json()
    for n in range(1, 11):
        if w.check(_press(rng, shift=np.array([0.0, 0.03, 0.0]))).alarm:
            break
    assert w.alarm and n <= 4, (n, w.status_json())
    assert w.alarm_at == 30 + n and "device moved or tracking degraded" in w.status_json()["guidance"]
    w.check(_press(rng))
    assert w.alarm


def test_one_gross_glitch_alone_does_not_alarm():
    rng = np.random.default_rng(5)
    w = DriftWatch(_cal())
    for i in range(40):
        w.check(_press(rng, shift=np.array([0.05, 0.0, 0.0]) if i == 20 else np.zeros(3)))
    assert not w.alarm, w.status_json()
