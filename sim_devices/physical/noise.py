"""Measurement models: hand tracking of the fingertip, HMD tracking, QR ground truth, the Touch's gimbal.

Two named profiles (docs/simulation.md lists every figure with its source):

* ``field`` (the default), fitted to measured hand-tracking error (Abdlkarim et al. 2023, Quest 2
  against motion capture): about 1 mm of white jitter, a per-session bias of about 5 mm per axis,
  a smooth spatial error field of about 10 mm RMS (a Gaussian random field of the HMD→fingertip
  vector, squared-exponential correlation with a length drawn per session in 0.1–0.3 m), gross
  glitches whose rate grows toward the lateral edge of the view, a latency varying per sample
  (38 ± 31 ms, 0–110 ms), button bounce of 0–10 ms, and a per-device gain error of the stylus
  gimbal's potentiometers within ±5 %.
* ``legacy``: the model used before issue 19: 2 / 6 mm of white jitter across / along the view
  ray, a 3 mm session bias plus a 2 mm field of four sinusoids, a fixed 40 ms latency, 1 % gross
  errors, no bounce, an exact gimbal.

HMD tracking: small white error. QR ground truth: ±2.5 mm position fluctuation, 1 % size error
(paper §2.3).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.integrate import trapezoid
from scipy.spatial.transform import Rotation

from hapticalign.core import Pose
from hapticalign.errors import InputError

PROFILES = ("field", "legacy", "low", "none")


@dataclass(frozen=True)
class NoiseProfile:
    """Every measurement-error parameter (SI units; angles in degrees where the name says _deg)."""

    name: str = "legacy"
    fingertip_sigma_across_m: float = 0.002
    fingertip_sigma_along_m: float = 0.006
    fingertip_bias_std_m: float = 0.003          # constant part of the bias, per axis, per session
    fingertip_bias_field_m: float = 0.002        # amplitude (σ per axis) of the smooth, position-dependent part
    bias_length_scale_m: float = 0.25            # legacy: wavelength of the smooth part
    # "sinusoids" (legacy: 4 plane waves of wavelength bias_length_scale_m·U(0.7, 1.3)) or "gaussian"
    # (a squared-exponential Gaussian field, correlation length U(field_length_range_m) per session)
    field_kind: str = "sinusoids"
    field_length_range_m: tuple[float, float] = (0.1, 0.3)
    field_components: int = 4
    fingertip_rot_sigma_deg: float = 4.0         # white orientation error, per axis
    fingertip_rot_bias_deg: float = 3.0          # per-session orientation bias, per axis
    latency_s: float = 0.040                     # mean latency
    latency_std_s: float = 0.0                   # spread of the latency between samples (gamma-distributed)
    latency_max_s: float = 0.110
    hand_rate_hz: float = 30.0
    dropout_rate_hz: float = 0.3                 # occlusion events per second
    dropout_duration_s: tuple[float, float] = (0.1, 0.5)
    gross_error_prob: float = 0.01               # per measurement, anywhere in view
    gross_error_m: tuple[float, float] = (0.01, 0.03)
    # glitches toward the lateral edge of the view: extra rate rising as ((θ − centre)/(edge − centre))²
    # with θ the fingertip's azimuth from the user's forward (+x of {W}), reaching gross_edge_prob at the edge
    gross_edge_prob: float = 0.0
    gross_edge_deg: tuple[float, float] = (15.0, 45.0)
    gross_edge_m: tuple[float, float] = (0.01, 0.05)
    button_bounce_s: tuple[float, float] = (0.0, 0.0)   # bounce duration at each button edge, uniform
    gimbal_gain_error: float = 0.0               # per-device gain error of each gimbal angle, uniform ±
    hmd_sigma_m: float = 0.0005
    hmd_rot_sigma_deg: float = 0.1
    hmd_rate_hz: float = 60.0
    qr_position_m: float = 0.0025                # ± fluctuation, uniform per axis
    qr_size_error: float = 0.01                  # ± relative size error → range error along the view ray
    qr_rot_sigma_deg: float = 0.3
    qr_distance_m: float = 0.30                  # "very close range" when the QR is captured

    @classmethod
    def default(cls) -> "NoiseProfile":
        """The ``field`` profile."""
        return cls.field()

    @classmethod
    def legacy(cls) -> "NoiseProfile":
        """The model used before issue 19 (mostly white jitter, a small bias field)."""
        return cls()

    @classmethod
    def field(cls) -> "NoiseProfile":
        """Fitted to measured hand-tracking error (docs/simulation.md): a smooth error field, not white noise."""
        return cls(
            name="field",
            fingertip_sigma_across_m=0.0005, fingertip_sigma_along_m=0.0008,
            fingertip_bias_std_m=0.005,
            fingertip_bias_field_m=0.010 / np.sqrt(3.0),   # 10 mm RMS as a vector
            field_kind="gaussian", field_length_range_m=(0.1, 0.3), field_components=48,
            latency_s=0.038, latency_std_s=0.031, latency_max_s=0.110,
            gross_error_prob=0.005, gross_edge_prob=0.15, gross_edge_deg=(15.0, 45.0), gross_edge_m=(0.01, 0.05),
            button_bounce_s=(0.0, 0.010), gimbal_gain_error=0.05,
        )

    @classmethod
    def named(cls, name: str) -> "NoiseProfile":
        """A profile by name: ``field`` (default), ``legacy``, ``low`` or ``none``."""
        make = {"field": cls.field, "default": cls.field, "legacy": cls.legacy, "low": cls.low, "none": cls.noise_free}
        if name not in make:
            raise InputError(f"noise profile: {name!r} is not one of {', '.join(PROFILES)}")
        return make[name]()

    @classmethod
    def low(cls) -> "NoiseProfile":
        """About 1 mm of white fingertip error, nothing systematic, no dropouts or gross errors."""
        return cls(
            name="low",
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
            name="none",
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
        shared by every sample (fingertip_bias_std_m² per axis); the smooth part of the HMD→fingertip
        vector r has covariance fingertip_bias_field_m² · k(|rᵢ − rⱼ|) per axis, with
        ``gaussian``: k(d) = E_ℓ[exp(−d²/(2ℓ²))], ℓ ~ U(field_length_range_m) (random Fourier
        features with wavevectors N(0, I/ℓ²) have exactly this covariance);
        ``sinusoids``: k(d) = E_u[sinc(κ u d)], κ = 2π / bias_length_scale_m, u ~ U(0.7, 1.3)
        (plane waves with wavevectors uniform in direction).
        """
        rel = np.asarray(fingertip_W, dtype=float) - np.asarray(hmd_W, dtype=float)
        d = np.linalg.norm(rel[:, None, :] - rel[None, :, :], axis=-1)
        if self.field_kind == "gaussian":
            ell = np.linspace(*self.field_length_range_m, 61)
            field = trapezoid(np.exp(-0.5 * (d[..., None] / ell) ** 2), ell, axis=-1) / (ell[-1] - ell[0])
        else:
            u = np.linspace(0.7, 1.3, 61)  # np.sinc is sin(πx)/(πx)
            sinc = np.sinc((2 * np.pi / self.bias_length_scale_m) * d[..., None] * u / np.pi)
            field = trapezoid(sinc, u, axis=-1) / (u[-1] - u[0])
        scalar = self.fingertip_bias_std_m**2 + self.fingertip_bias_field_m**2 * field
        return np.kron(scalar, np.eye(3))

    def sample_session(self, rng: np.random.Generator) -> "SessionNoise":
        """Draw this session's systematic errors (the bias field, the gimbal's gains) once."""
        k = int(self.field_components)
        if self.field_kind == "gaussian":
            ell = rng.uniform(*self.field_length_range_m)
            waves = rng.normal(0.0, 1.0 / ell, (k, 3))
            # cos(κ·r + φ) = sin(κ·r + φ + π/2): the same sum of sines as the legacy field
            amp = rng.normal(0.0, self.fingertip_bias_field_m * np.sqrt(2.0 / k), size=(k, 3))
        elif self.field_kind == "sinusoids":
            dirs = rng.normal(size=(k, 3))
            dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
            amp = rng.normal(0.0, self.fingertip_bias_field_m / np.sqrt(k / 2), size=(k, 3))
            waves = None
        else:
            raise InputError(f"field_kind: {self.field_kind!r} is not 'gaussian' or 'sinusoids'")
        if waves is None:
            waves = dirs * (2 * np.pi / self.bias_length_scale_m) * rng.uniform(0.7, 1.3, (k, 1))
        sn = SessionNoise(
            profile=self,
            bias_offset_m=rng.normal(0.0, self.fingertip_bias_std_m, 3),
            bias_wavevectors=waves,
            bias_amplitudes_m=amp,
            bias_phases=rng.uniform(0, 2 * np.pi, k),
            rot_bias=Rotation.from_rotvec(np.radians(rng.normal(0.0, self.fingertip_rot_bias_deg, 3))),
        )
        if self.gimbal_gain_error > 0:   # drawn only when modelled, so the legacy streams stay as they were
            sn = replace(sn, gimbal_gain=rng.uniform(-self.gimbal_gain_error, self.gimbal_gain_error, 3))
        return sn

    def gross_probability(self, fingertip_W, hmd_W) -> np.ndarray:
        """Per-measurement probability of a gross error (N,): the base rate plus the glitches that
        grow toward the lateral edge of the view (azimuth of the HMD→fingertip ray from +x of {W})."""
        rel = np.atleast_2d(np.asarray(fingertip_W, dtype=float) - np.asarray(hmd_W, dtype=float))
        p = np.full(len(rel), float(self.gross_error_prob))
        if self.gross_edge_prob > 0:
            az = np.degrees(np.abs(np.arctan2(rel[:, 1], rel[:, 0])))
            lo, hi = self.gross_edge_deg
            p = p + self.gross_edge_prob * np.clip((az - lo) / (hi - lo), 0.0, 1.0) ** 2
        return np.minimum(p, 1.0)

    def sample_latency(self, rng: np.random.Generator, n: int | None = None):
        """Hand-tracking latency (s) of one sample (or ``n``): fixed, or gamma with the profile's mean
        and spread, clipped to ``latency_max_s``."""
        if self.latency_std_s <= 0 or self.latency_s <= 0:
            return self.latency_s if n is None else np.full(n, self.latency_s)
        shape = (self.latency_s / self.latency_std_s) ** 2
        lat = np.minimum(rng.gamma(shape, self.latency_s / shape, size=n), self.latency_max_s)
        return float(lat) if n is None else lat


def _random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


@dataclass(frozen=True)
class SessionNoise:
    """One session's realised systematic errors plus the draws of its random ones.

    ``gimbal_gain`` (3,): the relative gain error of the gimbal's yaw, pitch and roll angles
    (the Touch's potentiometers; zero on the legacy profile).
    """

    profile: NoiseProfile
    bias_offset_m: np.ndarray
    bias_wavevectors: np.ndarray
    bias_amplitudes_m: np.ndarray
    bias_phases: np.ndarray
    rot_bias: Rotation = field(default_factory=Rotation.identity)
    gimbal_gain: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def bias_at(self, fingertip_W, hmd_W) -> np.ndarray:
        """Systematic fingertip error (m, {W}) at a fingertip seen from an HMD position."""
        rel = np.atleast_2d(np.asarray(fingertip_W, dtype=float) - np.asarray(hmd_W, dtype=float))
        s = np.sin(rel @ self.bias_wavevectors.T + self.bias_phases)  # (N, k)
        out = self.bias_offset_m + s @ self.bias_amplitudes_m
        return out[0] if np.ndim(fingertip_W) == 1 else out

    def reported_joints(self, joints_rad) -> np.ndarray:
        """The joint angles the device reports for true ``joints_rad`` (…, 6): the gimbal's three
        angles (from our docked zero) scaled by 1 + gain; the arm's encoders exact."""
        q = np.array(joints_rad, dtype=float)
        q[..., 3:6] = q[..., 3:6] * (1.0 + self.gimbal_gain)
        return q

    def white_position_error(self, rng: np.random.Generator, hmd_W, fingertip_W) -> np.ndarray:
        cov = self.profile.fingertip_white_covariance(hmd_W, fingertip_W)
        return rng.multivariate_normal(np.zeros(3), cov, method="cholesky") if np.any(cov) else np.zeros(3)

    def gross_error(self, rng: np.random.Generator, size_m: tuple[float, float] | None = None) -> np.ndarray:
        lo, hi = size_m or self.profile.gross_error_m
        return _random_unit(rng) * rng.uniform(lo, hi)

    def _gross_draw(self, rng: np.random.Generator, f: np.ndarray, hmd_W) -> tuple[np.ndarray, np.ndarray]:
        """Which of the measurements (N,) get a gross error, and the errors (N, 3, zero where none)."""
        p = self.profile
        n = len(f)
        prob = p.gross_probability(f, hmd_W)
        if p.gross_edge_prob <= 0:   # the legacy draw order: one uniform per sample, then the sizes
            gross = rng.random(n) < prob
            out = np.zeros((n, 3))
            if gross.any():
                d = rng.normal(size=(int(gross.sum()), 3))
                d /= np.linalg.norm(d, axis=1, keepdims=True)
                out[gross] = d * rng.uniform(*p.gross_error_m, (len(d), 1))
            return gross, out
        u = rng.random(n)
        gross = u < prob
        out = np.zeros((n, 3))
        if gross.any():
            # a draw below the base rate is a glitch of the base size, above it an edge glitch
            edge = u[gross] >= p.gross_error_prob
            d = rng.normal(size=(int(gross.sum()), 3))
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            size = np.where(edge, rng.uniform(*p.gross_edge_m, len(d)), rng.uniform(*p.gross_error_m, len(d)))
            out[gross] = d * size[:, None]
        return gross, out

    def measure_fingertip(
        self, rng: np.random.Generator, T_W_F_true: Pose, hmd_W, *, allow_gross: bool = True
    ) -> tuple[Pose, bool]:
        """A hand-tracking fingertip pose from the true one; returns (pose, gross error added)."""
        p = self.profile
        pos = T_W_F_true.translation + self.bias_at(T_W_F_true.translation, hmd_W)
        pos = pos + self.white_position_error(rng, hmd_W, T_W_F_true.translation)
        gross = False
        if allow_gross and (p.gross_error_prob > 0 or p.gross_edge_prob > 0):
            if p.gross_edge_prob <= 0:
                gross = rng.random() < p.gross_error_prob
                if gross:
                    pos = pos + self.gross_error(rng)
            else:
                g, err = self._gross_draw(rng, T_W_F_true.translation[None, :], hmd_W)
                gross = bool(g[0])
                pos = pos + err[0]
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
        gross, err = self._gross_draw(rng, f, hmd_W)
        out += err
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
