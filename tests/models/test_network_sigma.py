"""The network's σ calibration (models/network/sigma.py) against errors worked out by hand."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hapticalign.errors import InputError
from hapticalign.models.network import sigma


def _dataset(n=8, test_every=2):
    truth_t = np.tile([0.5, 0.1, -0.3], (n, 1))
    truth_q = np.tile(Rotation.from_euler("z", 30, degrees=True).as_quat(), (n, 1))
    test = np.arange(n) % test_every == 0
    return {"truth_position_W": truth_t, "truth_quat_W": truth_q, "test": test, "group": np.arange(n) // 2,
            "meta": {"noise_profile": "field", "profile": "desk", "split": "group"}}


def test_sigma_is_the_per_axis_rmse_on_the_test_split_only():
    ds = _dataset()
    seen = []

    def predict(idx):
        seen.append(idx)
        # test samples: +3 mm / -3 mm in x alternately, 4 mm in y, nothing in z; a turn of 1° about
        # world z, then of -2° about world x on every second one (left-multiplied: R_est = R_err⁻¹ R_true
        # for an error δθ with R_true = exp(δθ) R_est)
        pos = ds["truth_position_W"][idx].copy()
        pos[:, 0] += np.where(np.arange(len(idx)) % 2 == 0, 0.003, -0.003)
        pos[:, 1] += 0.004
        dtheta = np.zeros((len(idx), 3))
        dtheta[:, 2] = 1.0
        dtheta[1::2] = [-2.0, 0.0, 0.0]
        rot = Rotation.from_rotvec(np.radians(dtheta)).inv() * Rotation.from_quat(ds["truth_quat_W"][idx])
        return pos, rot

    cal = sigma.calibrate(predict, ds, source="hand.npz")
    np.testing.assert_array_equal(seen[0], [0, 2, 4, 6])   # the test split, never a training sample
    np.testing.assert_allclose(cal["position_m"], [0.003, 0.004, 0.0], atol=1e-12)
    # rotation vectors (0,0,1), (-2,0,0), (0,0,1), (-2,0,0) degrees: RMS per axis sqrt(2), 0, sqrt(1/2)
    np.testing.assert_allclose(cal["rotation_deg"], [np.sqrt(2.0), 0.0, np.sqrt(0.5)], atol=1e-9)
    assert cal["samples"] == 4 and cal["groups"] == 4 and cal["calibration_data"] == "hand.npz"
    assert cal["calibration_noise_profile"] == "field" and cal["calibration_split"] == "group"


def test_a_dataset_without_test_samples_is_refused_by_name():
    ds = _dataset()
    ds["test"][:] = False
    with pytest.raises(InputError, match="empty.npz: no test samples"):
        sigma.calibrate(lambda idx: None, ds, source="empty.npz")
