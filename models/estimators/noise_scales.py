"""Per-session factors on the geometric fit's noise model, from the session's own residuals.

The fit's covariance is C(λ) = Σₖ λₖ·Cₖ over three parts (models/estimators/noise.py,
``view_ray_parts``): the independent error along each press's HMD→fingertip ray u, σ_along²·uuᵀ,
the independent error across it, σ_across²·(I − uuᵀ) (the grip jitter's share in each), and the
part shared between presses (the tracker's constant bias and its smooth field). A tracker
noisier or quieter than the model, or with more or less of its error along the line of sight
(a depth camera's), shows in the residuals r (3m,) of the m inlier presses: every press has its
own view ray, so one session sees how much of its scatter lies along the rays and how much
across. Each session estimates its own λ = (λ_along, λ_across, λ_shared); its view-ray anisotropy
is ρ = σ_along/σ_across·√(λ_along/λ_across).

* **Restricted (REML) likelihood.** The 9 parameters (rotation, translation, offset) are
  integrated out, the offset under its Gaussian prior (information ``prior_info``), so the
  residuals' degrees of freedom are counted right: with P = C⁻¹ − C⁻¹J (JᵀC⁻¹J + prior_info)⁻¹ JᵀC⁻¹,
  log L(λ) = −½ log|C| − ½ log|JᵀC⁻¹J + prior_info| − ½ rᵀPr. A plain maximum likelihood
  (P = C⁻¹) would read the 9 fitted-away dimensions as missing noise and set λ too small.
* **Prior**, in the level and the shape of the independent part rather than in each factor, so
  that the shape can follow the session while the level stays anchored. With η = log λ, the
  level ℓ = (η_along + η_across)/2 is worth 2ν₀ (ν₀ = ``variance_prior_dof``) unit-variance
  residuals, log p = −ν₀·(ℓ + e^(−ℓ)), a scaled inverse-χ² with its mode at 1 (as a prior of ν₀
  on each factor would pin it); the shared factor is worth ν₀ the same way. The anisotropy
  κ = (η_along − η_across)/2 = log(ρ/ρ₀) gets a normal prior N(0, s²), s =
  ``anisotropy_prior_std`` (1.0: ρ within a factor e² of the model's ρ₀ at 2σ). Why so loose: a
  depth-based tracker's ρ lies anywhere in 1–5 and is the thing a session can show; one of 9
  presses carries about 7 residual degrees of freedom along its rays and 14 across, a posterior
  σ of κ near 0.33, so the prior pulls κ by about a tenth of the way to ρ₀, and with 6 presses
  (12 degrees of freedom) by about a sixth: enough to keep the along-ray factor away from 0 when
  the few along-ray residuals happen to be small. (A prior of ν₀ = 5 on each factor, as before
  issue 27, held κ with σ 0.45 and pulled ρ = 3 sessions back to 2.2.) The shared part shows only
  through its non-rigid part (a shift common to every press lies in the fit's translation).
* **Fisher scoring in η = log λ**: the score ∂/∂ηₖ = λₖ(½ rᵀPCₖPr − ½ tr(PCₖ)) and the expected
  information ½ λₖλₗ tr(PCₖPCₗ) (plus the prior's, through ℓ and κ), steps of at most a factor e, λ within
  0.01…100; 3–6 steps settle.
* **The uncertainty of λ in the reported σ.** The mode λ̂ weights the fit; the covariance the
  fit reports is taken at the posterior mean of λ instead, E[λₖ] ≈ λ̂ₖ·exp(vₖ/2) with vₖ the
  posterior variance of ηₖ (the inverse information at the mode: the Laplace approximation in
  log λ). A scale estimated from few degrees of freedom is as often too small as too large in
  log terms, but an error divided by a σ too small counts for more than one divided by a σ too
  large, so σ at the mode alone is overconfident (the t-distribution's ν/(ν − 2) in another
  form); the term vanishes as the residuals pin λ down.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Most Fisher-scoring steps the three factors get per estimate (they settle in 3–6).
SCALE_ITERATIONS = 12
# σ of the prior on the log view-ray anisotropy κ = log(ρ/ρ₀) (module doc).
ANISOTROPY_PRIOR_STD = 1.0
# (ℓ, κ) = T·(η_along, η_across): the level and the anisotropy of the independent part.
_LEVEL_SHAPE = np.array([[0.5, 0.5], [0.5, -0.5]])
_LOG_LO, _LOG_HI = np.log(0.01), np.log(100.0)


@dataclass(frozen=True)
class NoiseFactors:
    """``mode``: the factors (λ_along, λ_across, λ_shared) that weight the fit; ``log_var``: the
    posterior variance of each log λ; ``mean``: the posterior means the reported σ is taken at;
    ``anisotropy_log_std``: the posterior σ of log(λ_along/λ_across)/2, i.e. of log ρ."""

    mode: tuple[float, float, float]
    log_var: tuple[float, float, float]
    anisotropy_log_std: float = 0.0

    @property
    def mean(self) -> tuple[float, float, float]:
        m = np.asarray(self.mode) * np.exp(0.5 * np.asarray(self.log_var))
        return float(m[0]), float(m[1]), float(m[2])


def _log_prior(eta: np.ndarray, nu0: float, kappa_std: float) -> tuple[np.ndarray, np.ndarray]:
    """Gradient and negative Hessian (the information) in η of the factors' log prior (module doc)."""
    (level, kappa) = _LEVEL_SHAPE @ eta[:2]
    grad = np.zeros(3)
    info = np.zeros((3, 3))
    # level: −ν₀(ℓ + e^(−ℓ)); anisotropy: −κ²/(2s²); through ∂(ℓ, κ)/∂η = T
    grad[:2] = _LEVEL_SHAPE.T @ np.array([-nu0 * (1.0 - np.exp(-level)), -kappa / kappa_std**2])
    info[:2, :2] = _LEVEL_SHAPE.T @ np.diag([nu0 * np.exp(-level), 1.0 / kappa_std**2]) @ _LEVEL_SHAPE
    # shared: −ν₀/2·(η + e^(−η))
    grad[2] = -0.5 * nu0 * (1.0 - np.exp(-eta[2]))
    info[2, 2] = 0.5 * nu0 * np.exp(-eta[2])
    return grad, info


def estimate_noise_factors(raw: np.ndarray, j: np.ndarray, parts: np.ndarray, prior_info: np.ndarray,
                           nu0: float, anisotropy_prior_std: float = ANISOTROPY_PRIOR_STD) -> NoiseFactors:
    """REML factors of one session (module doc). ``raw`` (3m,): unwhitened residuals at the fit
    (m); ``j`` (3m, 9): their Jacobian; ``parts`` (3, 3m, 3m): the three covariance parts over
    these presses (along the view rays, across them, shared; m²); ``prior_info`` (9, 9): the
    information of the parameters' prior; ``nu0``: the level prior's weight in residual degrees
    of freedom; ``anisotropy_prior_std``: σ of the prior on log ρ/ρ₀."""
    eta = np.zeros(3)
    info = np.eye(3)
    for _ in range(SCALE_ITERATIONS):
        lam = np.exp(eta)
        c_inv = np.linalg.inv(np.einsum("p,pij->ij", lam, parts))
        c_inv_j = c_inv @ j
        # P: the precision of the residuals with the 9 parameters integrated out
        proj = c_inv - c_inv_j @ np.linalg.solve(j.T @ c_inv_j + prior_info, c_inv_j.T)
        pr = proj @ raw
        pc = proj[None] @ parts                                  # P·Cₖ
        grad = lam * (0.5 * np.einsum("i,pij,j->p", pr, parts, pr) - 0.5 * np.trace(pc, axis1=1, axis2=2))
        prior_grad, prior_hess = _log_prior(eta, nu0, anisotropy_prior_std)
        grad += prior_grad
        info = 0.5 * np.outer(lam, lam) * np.einsum("pij,qji->pq", pc, pc) + prior_hess
        step = np.clip(np.linalg.solve(info, grad), -1.0, 1.0)
        eta = np.clip(eta + step, _LOG_LO, _LOG_HI)
        if np.max(np.abs(step)) < 0.01:
            break
    lam = np.exp(eta)
    try:
        post = np.linalg.inv(info)
        log_var = np.clip(np.diag(post), 0.0, 4.0)
        kappa_var = float(np.clip(_LEVEL_SHAPE[1] @ post[:2, :2] @ _LEVEL_SHAPE[1], 0.0, 4.0))
    except np.linalg.LinAlgError:
        log_var, kappa_var = np.zeros(3), 0.0
    return NoiseFactors((float(lam[0]), float(lam[1]), float(lam[2])),
                        (float(log_var[0]), float(log_var[1]), float(log_var[2])), float(np.sqrt(kappa_var)))
