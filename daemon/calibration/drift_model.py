"""What the drift watch assumes about the error of a tracked fingertip between check presses, and
the covariance of a run of check presses' residuals against one calibration. No threads, no I/O.

A check press's residual r = f − f̂ (internal {W}, m; f the tracked fingertip, f̂ the fingertip the
calibration predicts from the stylus) is, while the device stays put,

    r = c + J δξ + G δo + g(f − h) + w

* ``c`` (3): the tracker's bias shared by every press of this use of the headset (a hand model too
  small or too large for the user shifts every point; research: group bias 4–6 mm RMS per axis);
* ``δξ`` (6): the calibration's own error, (δθ rad, left-multiplied in {W}; δt m), prior: the
  estimate's 6×6 covariance; J = [−[x]×, I] with x = R_W_D (p + R_D_P o) the press's lever from
  the device origin in {W};
* ``δo`` (3): the error of the fingertip offset o in {P}, prior its σ; G = R_W_D R_D_P;
* ``g``: the tracker's smooth error field, a function of the HMD→fingertip vector f − h (research:
  lens-distortion-like, about 10 mm RMS over a Touch-sized workspace, correlated over 0.1–0.3 m):
  a zero-mean Gaussian field, σ_field per axis, squared-exponential correlation averaged over
  lengths uniform in ``field_length_m`` (0.1–0.15 m: see ``TrackerError``);
* ``w``: what is new at each press: the tracker's jitter (research: repeated touches agree to
  under 1 mm; across / along the view ray) and the grip's variation on the button (assumed 1.5 mm).

``c``, ``δξ`` and ``δo`` are the nuisance β = (c, δξ, δo) with prior P; the residuals of n presses
stacked are Gaussian with covariance K = A P Aᵀ + K_field ⊗ I₃ + blockdiag(Wᵢ), A = [I, J, G] per
press. The watch uses this K to predict each press from the earlier ones (drift_watch.py).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hapticalign.errors import ConfigError

_MIN_RAY_M = 0.02
_LENGTHS = 9   # lengths averaged over for the field's correlation


def skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


@dataclass(frozen=True)
class TrackerError:
    """The fingertip's error as the drift watch models it (metres, 1σ, {W}); see the module doc.

    Defaults: research (shared/research/physical-facts.md, Abdlkarim et al. 2023, Quest 2 against
    motion capture) for the jitter (about 1 mm), the shared bias (4–6 mm RMS per axis: 6 mm), the
    field (10 mm RMS as a vector, so 5.77 mm per axis); its correlation length the short end of the
    research's 0.1–0.3 m (0.1–0.15 m): a model that thinks the field smoother than it is predicts
    presses too well and raises false alarms (``bench drift``: a session whose field varied over
    0.115 m alarmed with 0.1–0.3 m assumed, and not with 0.1–0.15 m), while one that thinks it
    rougher only learns it more slowly. The grip's variation per press assumed (1.5 mm per axis,
    as the simulated user's)."""

    white_across_m: float = 0.0008
    white_along_m: float = 0.0010
    grip_jitter_m: float = 0.0015
    bias_std_m: float = 0.006
    field_std_m: float = 0.010 / np.sqrt(3.0)
    field_length_m: tuple[float, float] = (0.1, 0.15)

    def __post_init__(self) -> None:
        for name in ("white_across_m", "white_along_m", "grip_jitter_m", "bias_std_m", "field_std_m"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ConfigError(f"drift tracker error {name}: must be ≥ 0 metres, got {v!r}")
        lo, hi = self.field_length_m
        if not (0 < lo <= hi and np.isfinite(hi)):
            raise ConfigError(f"drift tracker error field_length_m: must be 0 < lo ≤ hi metres, got {self.field_length_m!r}")
        if self.white_across_m + self.white_along_m + self.grip_jitter_m <= 0:
            raise ConfigError("drift tracker error: some independent error per press is needed (all three are 0)")

    @classmethod
    def from_settings(cls, drift) -> "TrackerError":
        """The model the ``[drift]`` settings describe (``config.DriftConfig``: mm, and the field as a
        vector RMS, per axis that / √3), in SI."""
        return cls(white_across_m=drift.jitter_across_mm * 1e-3, white_along_m=drift.jitter_along_mm * 1e-3,
                   grip_jitter_m=drift.grip_jitter_mm * 1e-3, bias_std_m=drift.bias_mm * 1e-3,
                   field_std_m=drift.field_rms_mm * 1e-3 / np.sqrt(3.0),
                   field_length_m=(drift.field_length_min_m, drift.field_length_max_m))

    def white(self, hmd_W: np.ndarray, fingertip_W: np.ndarray) -> np.ndarray:
        """W (3×3, m²): the error new at this press, the view ray's jitter plus the grip's."""
        ray = np.asarray(fingertip_W, dtype=float) - np.asarray(hmd_W, dtype=float)
        n = float(np.linalg.norm(ray))
        if n < _MIN_RAY_M:   # no usable view direction: the larger σ every way
            return np.eye(3) * (max(self.white_across_m, self.white_along_m) ** 2 + self.grip_jitter_m**2)
        u = ray / n
        uu = np.outer(u, u)
        return (self.white_along_m**2 * uu + self.white_across_m**2 * (np.eye(3) - uu)
                + self.grip_jitter_m**2 * np.eye(3))

    def field(self, rel_a: np.ndarray, rel_b: np.ndarray) -> np.ndarray:
        """(N, M) covariance of the field per axis (m²) between HMD→fingertip vectors (N, 3), (M, 3)."""
        a, b = np.atleast_2d(rel_a), np.atleast_2d(rel_b)
        d2 = np.sum((a[:, None, :] - b[None, :, :]) ** 2, axis=-1)
        ell = np.linspace(*self.field_length_m, _LENGTHS)
        return self.field_std_m**2 * np.mean(np.exp(-0.5 * d2[..., None] / ell**2), axis=-1)


class ResidualModel:
    """The prior P of the nuisance β = (c, δξ, δo) for one calibration, and K for stacked presses.

    ``cal_cov``: the estimate's 6×6 covariance (None or not finite: 1 cm and 1° per axis);
    ``o_std``: the offset's σ (m, {P}); ``inflate``: the calibration's covariance and the offset's
    variance are multiplied by it (an estimate that claims too little costs the watch false alarms;
    one that claims too much only a little power, as the presses pin the nuisance down)."""

    def __init__(self, tracker: TrackerError, cal_cov: np.ndarray | None, o_std: np.ndarray, inflate: float = 2.0):
        self.tracker = tracker
        if cal_cov is None or not np.all(np.isfinite(cal_cov)):
            cal_cov = np.diag([np.radians(1.0) ** 2] * 3 + [0.01**2] * 3)
        p = np.zeros((12, 12))
        p[:3, :3] = np.eye(3) * tracker.bias_std_m**2
        p[3:9, 3:9] = np.asarray(cal_cov, dtype=float) * inflate
        p[9:, 9:] = np.diag(np.asarray(o_std, dtype=float) ** 2) * inflate
        self.P = p

    @staticmethod
    def design(x_W: np.ndarray, g: np.ndarray) -> np.ndarray:
        """A (3×12) = [I, J, G] for a press with lever x_W (m, {W}) and G = R_W_D R_D_P."""
        return np.hstack([np.eye(3), -skew(x_W), np.eye(3), g])

    def cov(self, a1: np.ndarray, rel1: np.ndarray, a2: np.ndarray, rel2: np.ndarray) -> np.ndarray:
        """Cross covariance (3N×3M, m²) of two runs of presses (designs (N,3,12), (M,3,12); HMD→
        fingertip vectors (N,3), (M,3)), without the independent part."""
        nuis = np.reshape(a1, (-1, 12)) @ self.P @ np.reshape(a2, (-1, 12)).T
        return nuis + np.kron(self.tracker.field(rel1, rel2), np.eye(3))
