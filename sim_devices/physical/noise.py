"""Measurement models: hand tracking of the fingertip, HMD tracking, QR ground truth.

Hand tracking (fingertip position and orientation, in {W}): white jitter whose σ along the
HMD→fingertip ray exceeds the σ across it (depth is what a head-mounted camera sees worst), a
spatially smooth systematic bias fixed per user/session (Abdlkarim et al. 2023: much of the error
is lens-distortion-like, not white), a latency (the sample at t shows the hand at t − latency),
occlusion dropouts, and rare gross errors of 1–3 cm (paper Fig. 8b, §3.5).
HMD tracking: small white error. QR ground truth: ±2.5 mm position fluctuation, 1 % size error
(paper §2.3). Which figure is sourced and which assumed is listed in docs/simulation.md.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.integrate import trapezoid
from scipy.spatial.transform import Rotation

from hapticalign.core import Pose


@dataclass(frozen=True)
class NoiseProfile:
    """Every measurement-error parameter (SI units; angles in degrees where the name says _deg)."""

    fingertip_sigma_across_m: float = 0.002
    fingertip_sigma_along_m: float = 0.006
    fingertip_bias_std_m: float = 0.003          # constant part of the bias, per axis, per session
    fingertip_bias_field_m: float = 0.002        # amplitude of the smooth, position-dependent part
    bias_length_scale_m: float = 0.25            # wavelength of the smooth part
    fingertip_rot_sigma_deg: float = 4.0         # white orientation error, per axis
    fingertip_rot_bias_deg: float = 3.0          # per-session orientation bias, per axis
    latency_s: float = 0.040
    hand_rate_hz: float = 30.0
    dropout_rate_hz: float = 0.3                 # occlusion events per second
    dropout_duration_s: tuple[float, float] = (0.1, 0.5)
    gross_error_prob: float = 0.01               # per measurement
    gross_error_m: tuple[float, float] = (0.01, 0.03)
    hmd_sigma_m: float = 0.0005
    hmd_rot_sigma_deg: float = 0.1
    hmd_rate_hz: float = 60.0
    qr_position_m: float = 0.0025                # ± fluctuation, uniform per axis
    qr_size_error: float = 0.01                  # ± relative size error → range error along the view ray
    qr_rot_sigma_deg: float = 0.3
    qr_distance_m: float = 0.30                  # "very close range" when the QR is captured

    @classmethod
    def default(cls) -> "NoiseProfile":
        return cls()

    @classmethod
    def low(cls) -> "NoiseProfile":
        """About 1 mm of white fingertip error, nothing systematic, no dropouts or gross errors."""
        return cls(
            fingertip_sigma_across_m=0.0005, fingertip_sigma_along_m=0.001,
            fingertip_bias_std_m=0.0, fingertip_bias_field_m=0.0,
            fingertip_rot_sigma_deg=1.0, fingertip_rot_bias_deg=0.0,
            dropout_rate_hz=0.0, gross_error_prob=0.0,
            hmd_sigma_m=0.0002, hmd_rot_sigma_deg=0.05,
        )

    @classmethod
    def noise_free(cls) -> "NoiseProfile":
        """Perfect measurements: no error, no latency, no dropouts, exact ground truth."""
        return cls(
            fingertip_sigma_across_m=0.0, fingertip_sigma_along_m=0.0,
            fingertip_bias_std_m=0.0, fingertip_bias_field_m=0.0,
            fingertip_rot_sigma_deg=0.0, fingertip_rot_bias_deg=0.0,
            latency_s=0.0, dropout_rate_hz=0.0, gross_error_prob=0.0,
            hmd_sigma_m=0.0, hmd_rot_sigma_deg=0.0,
            qr_position_m=0.0, qr_size_error=0.0, qr_rot_sigma_deg=0.0,
        )

    def replace(self, **changes) -> "NoiseProfile":
        return replace(self, **changes)

    def fingertip_white_covariance(self, hmd_W, fingertip_W) -> np.ndarray:
        """The white part of the fingertip position error (3×3, m², {W}) for one HMD/fingertip pair."""
        ray = np.asarray(fingertip_W, dtype=float) - np.asarray(hmd_W, dtype=float)
        n = float(np.linalg.norm(ray))
        u = ray / n if n > 1e-9 else np.array([1.0, 0.0, 0.0])
        a2, l2 = self.fingertip_sigma_across_m**2, self.fingertip_sigma_along_m**2
        return a2 * np.eye(3) + (l2 - a2) * np.outer(u, u)

    def fingertip_bias_covariance(self) -> np.ndarray:
        """Covariance (3×3, m², {W}) of the systematic fingertip error over sessions.

        Within one session the constant part is shared by every press and the smooth part is
        correlated over ``bias_length_scale_m``: it does not average out over presses. Per axis
        the variance is fingertip_bias_std_m² + fingertip_bias_field_m².
        """
        return (self.fingertip_bias_std_m**2 + self.fingertip_bias_field_m**2) * np.eye(3)

    def fingertip_bias_joint_covariance(self, hmd_W, fingertip_W) -> np.ndarray:
        """Covariance (3N×3N, m², {W}) of the systematic fingertip error over N samples of one session.

        The exact second moment of ``SessionNoise.bias_at`` over sessions: the constant part is
        shared by every sample (fingertip_bias_std_m² per axis); the smooth part, a sum of k
        sinusoids of the HMD→fingertip vector r with Gaussian amplitudes, random phases and
        wavevectors uniform in direction with magnitude κ·u (κ = 2π / bias_length_scale_m,
        u ~ U(0.7, 1.3)), has covariance fingertip_bias_field_m² · E_u[sinc(κ u |rᵢ − rⱼ|)] per axis.
        """
        rel = np.asarray(fingertip_W, dtype=float) - np.asarray(hmd_W, dtype=float)
        d = np.linalg.norm(rel[:, None, :] - rel[None, :, :], axis=-1)
        u = np.linspace(0.7, 1.3, 61)  # np.sinc is sin(πx)/(πx)
        sinc = np.sinc((2 * np.pi / self.bias_length_scale_m) * d[..., None] * u / np.pi)
        field = trapezoid(sinc, u, axis=-1) / (u[-1] - u[0])
        scalar = self.fingertip_bias_std_m**2 + self.fingertip_bias_field_m**2 * field
        return np.kron(scalar, np.eye(3))

    def sample_session(self, rng: np.random.Generator) -> "SessionNoise":
        """Draw this session's systematic errors (the bias field) once."""
        k = 4
        dirs = rng.normal(size=(k, 3))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        amp = rng.normal(0.0, self.fingertip_bias_field_m / np.sqrt(k / 2), size=(k, 3))
        return SessionNoise(
            profile=self,
            bias_offset_m=rng.normal(0.0, self.fingertip_bias_std_m, 3),
            bias_wavevectors=dirs * (2 * np.pi / self.bias_length_scale_m) * rng.uniform(0.7, 1.3, (k, 1)),
            bias_amplitudes_m=amp,
            bias_phases=rng.uniform(0, 2 * np.pi, k),
            rot_bias=Rotation.from_rotvec(np.radians(rng.normal(0.0, self.fingertip_rot_bias_deg, 3))),
        )


def _random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


@dataclass(frozen=True)
class SessionNoise:
    """One session's realised systematic errors plus the draws of its random ones."""

    profile: NoiseProfile
    bias_offset_m: np.ndarray
    bias_wavevectors: np.ndarray
    bias_amplitudes_m: np.ndarray
    bias_phases: np.ndarray
    rot_bias: Rotation = field(default_factory=Rotation.identity)

    def bias_at(self, fingertip_W, hmd_W) -> np.ndarray:
        """Systematic fingertip error (m, {W}) at a fingertip seen from an HMD position."""
        rel = np.atleast_2d(np.asarray(fingertip_W, dtype=float) - np.asarray(hmd_W, dtype=float))
        s = np.sin(rel @ self.bias_wavevectors.T + self.bias_phases)  # (N, k)
        out = self.bias_offset_m + s @ self.bias_amplitudes_m
        return out[0] if np.ndim(fingertip_W) == 1 else out

    def white_position_error(self, rng: np.random.Generator, hmd_W, fingertip_W) -> np.ndarray:
        cov = self.profile.fingertip_white_covariance(hmd_W, fingertip_W)
        return rng.multivariate_normal(np.zeros(3), cov, method="cholesky") if np.any(cov) else np.zeros(3)

    def gross_error(self, rng: np.random.Generator, size_m: tuple[float, float] | None = None) -> np.ndarray:
        lo, hi = size_m or self.profile.gross_error_m
        return _random_unit(rng) * rng.uniform(lo, hi)

    def measure_fingertip(
        self, rng: np.random.Generator, T_W_F_true: Pose, hmd_W, *, allow_gross: bool = True
    ) -> tuple[Pose, bool]:
        """A hand-tracking fingertip pose from the true one; returns (pose, gross error added)."""
        p = self.profile
        pos = T_W_F_true.translation + self.bias_at(T_W_F_true.translation, hmd_W)
        pos = pos + self.white_position_error(rng, hmd_W, T_W_F_true.translation)
        gross = allow_gross and p.gross_error_prob > 0 and rng.random() < p.gross_error_prob
        if gross:
            pos = pos + self.gross_error(rng)
        d_rot = Rotation.from_rotvec(np.radians(rng.normal(0.0, p.fingertip_rot_sigma_deg, 3)))
        return Pose(T_W_F_true.rotation * self.rot_bias * d_rot, pos), bool(gross)

    def measure_fingertips(
        self, rng: np.random.Generator, positions_W: np.ndarray, rotations_W: Rotation, hmd_W: np.ndarray
    ) -> tuple[np.ndarray, Rotation, np.ndarray]:
        """Vectorised measure_fingertip for N samples: (positions (N, 3), rotations, gross (N,) bool)."""
        p = self.profile
        f = np.asarray(positions_W, dtype=float)
        n = len(f)
        ray = f - np.asarray(hmd_W, dtype=float)
        u = ray / np.maximum(np.linalg.norm(ray, axis=1, keepdims=True), 1e-9)
        z = rng.standard_normal((n, 3))
        # σa·z + (σl − σa)(u·z)u has covariance σa² I + (σl² − σa²) u uᵀ.
        white = p.fingertip_sigma_across_m * z + (p.fingertip_sigma_along_m - p.fingertip_sigma_across_m) * (
            np.sum(u * z, axis=1, keepdims=True) * u)
        out = f + self.bias_at(f, hmd_W).reshape(n, 3) + white
        gross = rng.random(n) < p.gross_error_prob
        if gross.any():
            d = rng.normal(size=(int(gross.sum()), 3))
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            out[gross] += d * rng.uniform(*p.gross_error_m, (len(d), 1))
        d_rot = Rotation.from_rotvec(np.radians(rng.normal(0.0, p.fingertip_rot_sigma_deg, (n, 3))))
        return out, rotations_W * self.rot_bias * d_rot, gross

    def measure_hmds(self, rng: np.random.Generator, positions_W: np.ndarray, rotations_W: Rotation) -> tuple[np.ndarray, Rotation]:
        """Vectorised measure_hmd for N samples."""
        p = self.profile
        n = len(positions_W)
        d_rot = Rotation.from_rotvec(np.radians(rng.normal(0.0, p.hmd_rot_sigma_deg, (n, 3))))
        return np.asarray(positions_W) + rng.normal(0.0, p.hmd_sigma_m, (n, 3)), rotations_W * d_rot

    def measure_hmd(self, rng: np.random.Generator, T_W_H_true: Pose) -> Pose:
        p = self.profile
        d_rot = Rotation.from_rotvec(np.radians(rng.normal(0.0, p.hmd_rot_sigma_deg, 3)))
        return Pose(T_W_H_true.rotation * d_rot, T_W_H_true.translation + rng.normal(0.0, p.hmd_sigma_m, 3))

    def measure_qr(self, rng: np.random.Generator, T_W_D: Pose, hmd_W) -> Pose:
        """T_W_D as the QR code on the mounting plate would give it (paper Eq. 2)."""
        p = self.profile
        ray = T_W_D.translation - np.asarray(hmd_W, dtype=float)
        u = ray / max(float(np.linalg.norm(ray)), 1e-9)
        # A code measured s % too large is placed s % too far along the view ray.
        size_err = rng.uniform(-p.qr_size_error, p.qr_size_error) * p.qr_distance_m
        pos = T_W_D.translation + rng.uniform(-p.qr_position_m, p.qr_position_m, 3) + size_err * u
        d_rot = Rotation.from_rotvec(np.radians(rng.normal(0.0, p.qr_rot_sigma_deg, 3)))
        return Pose(d_rot * T_W_D.rotation, pos)
