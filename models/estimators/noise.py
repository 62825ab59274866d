"""What the geometric estimator assumes about a tracked fingertip's error (world {W}, metres).

A hand tracker locates a fingertip far better across its line of sight than along it (depth from
a head-mounted camera), so each press gets a view-ray covariance built from the HMD→fingertip ray.
On top of that white part sit two terms that make the presses of one session correlated:

* a per-press jitter of the grip (the fingertip rolls a little on the button between presses),
  isotropic, independent between presses;
* a systematic bias of the tracker (Abdlkarim et al. 2023: much of the Quest 2's 1.1 cm fingertip
  error is systematic, lens-distortion-like; a hand model too small for the user shifts every
  point), modelled as a constant per session (``bias_std_m``) plus a zero-mean smooth Gaussian
  field with squared-exponential correlation over ``bias_length_m`` (``bias_field_std_m``). A
  bias shared by all presses is indistinguishable from a shift of the device, so residuals cannot
  reveal it; only this prior term keeps the reported translation σ honest.

Named tracker models (``FingertipNoiseModel.named``, the geometric estimator's ``tracker``
option). The systematic part is the one no session can check (the bias above), so it is a
statement about the tracker, made explicit and chosen by name:

* ``hand-tracking`` (the default): the published figures for a headset's hand tracking
  (Abdlkarim et al. 2023, Quest 2 against motion capture; shared/research/physical-facts.md, "Real
  hand-tracking error structure"): a per-session bias of about 5 mm per axis (4–6 mm RMS per
  axis between groups) and a smooth field of about 10 mm RMS as a vector over a Touch-sized
  workspace (5.77 mm per axis), correlated over 0.1–0.3 m (0.2 m taken, the middle).
* ``white``: a tracker with no systematic error (a motion-capture marker on the finger, or a
  hand tracker a lab has corrected): bias and field zero.

Both share the white part, which the estimator scales per session from the residuals anyway: 3 /
1.2 mm along / across the view ray (about 1 mm of tracker jitter, published, plus what the grip
and the gimbal's ±5 % angle error add per press; assumed) and 1.5 mm of grip jitter (assumed). A
lab that has measured its tracker passes its own figures.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hapticalign.errors import ConfigError

# The named tracker models' fields (module doc); the dataclass defaults are ``hand-tracking``.
TRACKER_MODELS = {"hand-tracking": {}, "white": {"bias_std_m": 0.0, "bias_field_std_m": 0.0}}
DEFAULT_TRACKER = "hand-tracking"

# Closer than this (m) the HMD→fingertip ray direction is meaningless; fall back to isotropic.
_MIN_RAY_M = 0.02


@dataclass(frozen=True)
class FingertipNoiseModel:
    """Fingertip measurement error model; every field in metres (1σ).

    ``along_ray_std_m`` / ``across_ray_std_m``: white error along / across the HMD→fingertip ray at
    ``reference_range_m``; both grow linearly with range by ``range_growth`` per metre beyond it.
    ``jitter_std_m``: per-press grip variation (isotropic). ``bias_std_m``: per-axis σ of the
    bias shared by every press of the session. ``bias_field_std_m``: per-axis σ of the smooth
    part, correlated between two presses d apart by exp(−d²/(2·bias_length_m²)).
    """
    along_ray_std_m: float = 0.003
    across_ray_std_m: float = 0.0012
    reference_range_m: float = 0.45
    range_growth: float = 0.0
    jitter_std_m: float = 0.0015
    bias_std_m: float = 0.005
    bias_field_std_m: float = 0.010 / np.sqrt(3.0)
    bias_length_m: float = 0.2

    @classmethod
    def named(cls, name: str, **changes) -> "FingertipNoiseModel":
        """A named tracker model (module doc): ``hand-tracking`` or ``white``; ``changes``
        override single fields (metres)."""
        if name not in TRACKER_MODELS:
            raise ConfigError(f"tracker model {name!r} is not one of {', '.join(TRACKER_MODELS)}")
        return cls(**{**TRACKER_MODELS[name], **changes})

    def __post_init__(self) -> None:
        for name in ("along_ray_std_m", "across_ray_std_m", "reference_range_m", "bias_length_m"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"noise model {name}: must be a positive number of metres, got {v!r}")
        for name in ("range_growth", "jitter_std_m", "bias_std_m", "bias_field_std_m"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ConfigError(f"noise model {name}: must be ≥ 0, got {v!r}")

    def white_covariances(self, hmd_W: np.ndarray, fingertip_W: np.ndarray) -> np.ndarray:
        """(N, 3, 3) independent part per press: view-ray white error plus grip jitter (m²)."""
        along, across = self.view_ray_parts(hmd_W, fingertip_W)
        return along + across

    def view_ray_parts(self, hmd_W: np.ndarray, fingertip_W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The independent part per press split in two (N, 3, 3) (m²): all of it that lies along
        the HMD→fingertip ray u, σ_along²·uuᵀ, and all of it across, σ_across²·(I − uuᵀ).

        The grip jitter is isotropic, so it adds to both: σ_along² = along_ray_std_m² + jitter_std_m²
        and σ_across² = across_ray_std_m² + jitter_std_m², and the two parts sum to the white
        covariance exactly. Split so, a factor on each is the session's along-ray and across-ray
        variance, and their ratio its view-ray anisotropy (models/estimators/noise_scales.py).
        A press with no usable view direction (ray under 2 cm) puts σ_along² every way in the first.
        """
        hmd_W = np.atleast_2d(np.asarray(hmd_W, dtype=float))
        fingertip_W = np.atleast_2d(np.asarray(fingertip_W, dtype=float))
        ray = fingertip_W - hmd_W
        rng = np.linalg.norm(ray, axis=1)
        scale = 1.0 + self.range_growth * np.maximum(rng - self.reference_range_m, 0.0)
        along2 = (self.along_ray_std_m * scale) ** 2 + self.jitter_std_m**2
        across2 = (self.across_ray_std_m * scale) ** 2 + self.jitter_std_m**2
        short = rng < _MIN_RAY_M
        u = ray / np.where(short, 1.0, rng)[:, None]
        uu = u[:, :, None] * u[:, None, :]
        eye = np.eye(3)
        along = along2[:, None, None] * uu
        across = across2[:, None, None] * (eye - uu)
        along[short] = eye * along2[short][:, None, None]
        across[short] = 0.0
        return along, across

    def bias_covariance(self, fingertip_W: np.ndarray) -> np.ndarray:
        """(3N, 3N) covariance of the shared smooth bias between the presses (m²)."""
        f = np.atleast_2d(np.asarray(fingertip_W, dtype=float))
        d2 = np.sum((f[:, None, :] - f[None, :, :]) ** 2, axis=-1)
        k = self.bias_std_m**2 + self.bias_field_std_m**2 * np.exp(-0.5 * d2 / self.bias_length_m**2)
        return np.kron(k, np.eye(3))

    def stacked_covariance(self, hmd_W: np.ndarray, fingertip_W: np.ndarray) -> np.ndarray:
        """(3N, 3N) covariance of all fingertip errors of a session, stacked press by press (m²)."""
        white = self.white_covariances(hmd_W, fingertip_W)
        n = len(white)
        cov = self.bias_covariance(fingertip_W)
        for i in range(n):
            cov[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] += white[i]
        return cov
