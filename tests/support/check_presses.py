"""Check presses built by hand from a known pose, for the drift watch and the refiner's tests:
fᵢ = R_W_D (pᵢ + Rᵢ o) + t_W_D, plus what a test adds (a tracker bias, white noise drawn here, a
device moved, written out as a rotation about a point and a shift), never through the watch's own
prediction. ``calibration()`` is that pose as the estimate the watch starts from."""
import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import Estimate, Pose, Press

R = Rotation.from_euler("z", 90, degrees=True)      # device x → world y


T = np.array([0.45, 0.0, -0.25])                     # 45 cm ahead, 25 cm below the head


O = np.array([0.0, 0.017, -0.036])                   # fingertip in {P}


HEAD = np.zeros(3)


BIAS = np.array([0.004, -0.005, 0.003])              # the tracker's bias this use (m), as research puts it


def calibration():
    return Estimate(pose=Pose(R, T), method="geometric", position_std_m=np.full(3, 1e-3),
                    rotation_std_deg=np.full(3, 0.1), covariance=np.diag([3e-6] * 3 + [1e-6] * 3),
                    extras={"fingertip_offset_P": O.tolist(), "fingertip_offset_std_m": [1e-3] * 3})


def check_press(rng, *, noise_m=0.001, bias=BIAS, turn: Rotation | None = None, pivot_D=np.zeros(3), shift=np.zeros(3)):
    """A press in the Touch's workspace (m, {D}); the device turned by ``turn`` about ``pivot_D`` (a
    point of {D}) and shifted by ``shift`` (m, {W}) since the calibration."""
    p = rng.uniform([-0.08, -0.06, -0.035], [0.08, 0.06, 0.035])
    rp = Rotation.from_rotvec(rng.normal(0, 0.4, 3))
    x_D = p + rp.apply(O)
    if turn is not None:   # the device turned about c: a point x of {D} is now at c + turn(x − c)
        x_D = pivot_D + turn.apply(x_D - pivot_D)
    f = R.apply(x_D) + T + shift + bias + rng.normal(0, noise_m, 3)
    return Press(hmd_position=HEAD, fingertip_position=f, pen_position=p, pen_orientation=rp)
