"""Drift watch: is the calibration still right? A sequential test on check presses. No threads, no I/O.

After a calibration every button-1 press outside a session is a check press: the fingertip the
headset tracks, fᵢ (internal {W}, m), against the one the calibration predicts from the stylus,

    f̂ᵢ = R_W_D (pᵢ + Rᵢ o) + t_W_D        (pᵢ, Rᵢ: T_D_P; o: the fingertip offset in {P}).

Its squared Mahalanobis distance dᵢ² = rᵢᵀ Sᵢ⁻¹ rᵢ, r = f − f̂, with Sᵢ the fingertip noise of the
geometric estimator's model (white part scaled by the calibration's variance factor, plus the
shared bias) plus the calibration's own uncertainty carried to the press (J Σ Jᵀ, J = [−[R x]×, I]
over the pose covariance, and R Rᵢ diag(σ_o²) Rᵢᵀ Rᵀ for the offset). While the calibration holds,
d² follows χ²₃ (mean 3).

That distance carries the calibration's own error and the tracker's bias, several mm that stay the
same press after press; a bump of 1 cm hides in them. So a second distance compares each check
press with the first ``baseline`` check presses: uᵢ = rᵢ − r̄₀ (r̄₀ their mean), whose covariance
is the white part, the bias field's variation between places and the calibration's error carried
to a place other than the baseline's: Wᵢ + W̄/n₀ + σ_field²·I + (Jᵢ − J̄₀) Σ (Jᵢ − J̄₀)ᵀ; a bump after the baseline shows in it against mm, not cm.

The distance to the calibration feeds a one-sided CUSUM (Page): Sₖ = max(0, Sₖ₋₁ + min(dₖ², cap) − k)
with reference ``k``, alarm at Sₖ > ``h``; the cap keeps one gross hand-tracking glitch (a press of
5 cm) from raising the alarm on its own (9: about χ²₃ at 97 %). The residuals against the baseline
feed a multivariate CUSUM (Crosier 1988) on their whitened vectors zᵢ = Lᵢ⁻¹uᵢ (LᵢLᵢᵀ their
covariance): Cₖ = ‖Vₖ₋₁ + zₖ‖, Vₖ = 0 if Cₖ ≤ ``kv`` else (Vₖ₋₁ + zₖ)(1 − kv/Cₖ), alarm at
‖Vₖ‖ > ``hv``: a moved device shifts every press the same way, which adds up in V while the noise
of single presses, pointing anywhere, does not. ‖V‖ is a Mahalanobis length; a glitch's zₖ is
capped at √cap. The defaults are those measured in ``hapticalign bench drift`` (docs/benchmarks.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hapticalign.core import Estimate, Press
from hapticalign.models.estimators.noise import FingertipNoiseModel
from hapticalign.stylus import FINGERTIP_OFFSET_PRIOR_STD_M, NOMINAL_FINGERTIP_OFFSET_P

DEFAULT_K = 8.0
DEFAULT_H = 20.0
DEFAULT_CAP = 9.0
DEFAULT_BASELINE = 15
DEFAULT_KV = 1.0
DEFAULT_HV = 5.0
GUIDANCE = ("device moved or tracking degraded: the check presses no longer agree with the calibration; "
            "check the Touch's place and the headset's tracking, then recalibrate (the next button-1 press "
            "starts a session)")


def _finite(x: float, cap: float) -> float:
    return x if math.isfinite(x) else cap


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


@dataclass
class CheckResult:
    """One check press: its residual (m), distances² to the calibration (d2) and to the baseline
    (d2_rel, None until it exists), the larger CUSUM after it and the alarm."""

    residual_m: float
    d2: float
    d2_rel: float | None
    cusum: float
    alarm: bool


class DriftWatch:
    """CUSUM on the Mahalanobis distance of check presses against one calibration ``est`` (internal {W})."""

    def __init__(self, est: Estimate, *, noise: FingertipNoiseModel | None = None, k: float = DEFAULT_K,
                 h: float = DEFAULT_H, cap: float = DEFAULT_CAP, baseline: int = DEFAULT_BASELINE,
                 kv: float = DEFAULT_KV, hv: float = DEFAULT_HV):
        self.R = est.pose.rotation.as_matrix()
        self.t = np.asarray(est.pose.translation, dtype=float)
        extras = est.extras or {}
        self.o = np.asarray(extras.get("fingertip_offset_P", NOMINAL_FINGERTIP_OFFSET_P), dtype=float)
        self.o_std = np.asarray(extras.get("fingertip_offset_std_m", FINGERTIP_OFFSET_PRIOR_STD_M), dtype=float)
        self.o_std = np.where(np.isfinite(self.o_std), self.o_std, FINGERTIP_OFFSET_PRIOR_STD_M)
        cov = est.covariance
        self.cov6 = np.zeros((6, 6)) if cov is None or not np.all(np.isfinite(cov)) else np.asarray(cov, dtype=float)
        self.white_scale = max(1.0, float(extras.get("variance_factor") or 1.0))
        self.noise = noise or FingertipNoiseModel()
        self.k, self.h, self.cap = float(k), float(h), float(cap)
        self.baseline = max(1, int(baseline))
        self.kv, self.hv = float(kv), float(hv)
        self._v = np.zeros(3)
        self._base_r: list[np.ndarray] = []
        self._base_w: list[np.ndarray] = []
        self._base_j: list[tuple[np.ndarray, np.ndarray]] = []
        # (r̄₀, W̄/n₀, J̄₀, Ḡ₀) once the baseline is in
        self._mean: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self.cusum_abs = 0.0
        self.cusum_rel = 0.0
        self.cusum = 0.0
        self.checks = 0
        self.alarm = False
        self.alarm_at: int | None = None
        self.last: CheckResult | None = None

    def predicted(self, press: Press) -> np.ndarray:
        """f̂ in {W} (m) for a press's stylus pose."""
        x = self.R @ (np.asarray(press.pen_position, dtype=float) + press.pen_orientation.as_matrix() @ self.o)
        return x + self.t

    def white(self, press: Press) -> np.ndarray:
        """W (3×3, m²): the fingertip's independent noise at this press."""
        f = np.asarray(press.fingertip_position, dtype=float)
        h = np.asarray(press.hmd_position, dtype=float)
        return self.noise.white_covariances(h[None], f[None])[0] * self.white_scale

    def jacobians(self, press: Press) -> tuple[np.ndarray, np.ndarray]:
        """(J 3×6 over the pose's δθ, δt; G = R Rᵢ 3×3 over the offset): how the calibration's
        errors move this press's predicted fingertip."""
        rp = press.pen_orientation.as_matrix()
        x = self.R @ (np.asarray(press.pen_position, dtype=float) + rp @ self.o)
        return np.hstack([-_skew(x), np.eye(3)]), self.R @ rp

    def _carried(self, j: np.ndarray, g: np.ndarray) -> np.ndarray:
        return j @ self.cov6 @ j.T + g @ np.diag(self.o_std**2) @ g.T

    def covariance(self, press: Press) -> np.ndarray:
        """S (3×3, m²): fingertip noise plus the calibration's uncertainty at this press."""
        f = np.asarray(press.fingertip_position, dtype=float)
        return self.white(press) + self.noise.bias_covariance(f[None]) + self._carried(*self.jacobians(press))

    def check(self, press: Press) -> CheckResult:
        """Feed one check press; the alarm, once raised, stays until a new calibration."""
        r = np.asarray(press.fingertip_position, dtype=float) - self.predicted(press)
        d2 = _finite(float(r @ np.linalg.solve(self.covariance(press), r)), self.cap)
        w = self.white(press)
        d2_rel = None
        if self._mean is not None:
            u = r - self._mean[0]
            # the tracker's smooth bias field differs between two places of the workspace: once more its
            # variance; the calibration's error moves a press elsewhere than the baseline's: (J − J̄₀) Σ (J − J̄₀)ᵀ
            field = np.eye(3) * self.noise.bias_field_std_m**2
            j, g = self.jacobians(press)
            moved = self._carried(j - self._mean[2], g - self._mean[3])
            z = np.linalg.solve(np.linalg.cholesky(w + self._mean[1] + field + moved), u)
            d2_rel = _finite(float(z @ z), self.cap)
            if not np.all(np.isfinite(z)) or d2_rel > self.cap:
                z = (z / np.sqrt(d2_rel) if np.all(np.isfinite(z)) else np.zeros(3)) * np.sqrt(self.cap)
            c = float(np.linalg.norm(self._v + z))
            self._v = np.zeros(3) if c <= self.kv else (self._v + z) * (1.0 - self.kv / c)
            self.cusum_rel = float(np.linalg.norm(self._v))
        elif d2 < self.cap:   # a gross glitch does not make the baseline
            self._base_r.append(r)
            self._base_w.append(w)
            self._base_j.append(self.jacobians(press))
            if len(self._base_r) == self.baseline:
                n = len(self._base_r)
                self._mean = (np.mean(self._base_r, axis=0), np.sum(self._base_w, axis=0) / n**2,
                              np.mean([a for a, _ in self._base_j], axis=0), np.mean([b for _, b in self._base_j], axis=0))
        self.checks += 1
        self.cusum_abs = max(0.0, self.cusum_abs + min(d2, self.cap) - self.k)
        self.cusum = max(self.cusum_abs / self.h, self.cusum_rel / self.hv)   # 1: the alarm
        if not self.alarm and self.cusum > 1.0:
            self.alarm, self.alarm_at = True, self.checks
        self.last = CheckResult(float(np.linalg.norm(r)), d2, d2_rel, self.cusum, self.alarm)
        return self.last

    def status_json(self) -> dict:
        """The status message's ``drift`` object (docs/zenoh-api.md)."""
        last = self.last
        return {
            "checks": self.checks,
            "cusum": round(self.cusum, 3),
            "cusum_calibration": round(self.cusum_abs, 3),
            "cusum_baseline": None if self._mean is None else round(self.cusum_rel, 3),
            "threshold": 1.0,
            "alarm": self.alarm,
            "alarm_at_check": self.alarm_at,
            "last_residual_m": None if last is None else round(last.residual_m, 5),
            "last_d2": None if last is None else round(last.d2, 3),
            "last_d2_baseline": None if last is None or last.d2_rel is None else round(last.d2_rel, 3),
            "guidance": GUIDANCE if self.alarm else "",
        }
