"""Per-session factors on the geometric fit's noise model, from the session's own residuals.

The fit's covariance is C(λ) = Σₖ λₖ·Cₖ over three parts (models/estimators/noise.py): the white
error along the HMD→fingertip ray, the rest of the white part (across the ray, grip jitter), and
the part shared between presses (the tracker's constant bias and its smooth field). A tracker
noisier or quieter than the model shows in the residuals r (3m,) of the m inlier presses, so each
session estimates its own λ = (λ_ray, λ_rest, λ_shared):

* **Restricted (REML) likelihood.** The 9 parameters (rotation, translation, offset) are
  integrated out, the offset under its Gaussian prior (information ``prior_info``), so the
  residuals' degrees of freedom are counted right: with P = C⁻¹ − C⁻¹J (JᵀC⁻¹J + prior_info)⁻¹ JᵀC⁻¹,
  log L(λ) = −½ log|C| − ½ log|JᵀC⁻¹J + prior_info| − ½ rᵀPr. A plain maximum likelihood
  (P = C⁻¹) would read the 9 fitted-away dimensions as missing noise and set λ too small.
* **Prior** on each factor worth ν₀ = ``variance_prior_dof`` unit-variance residuals: log p(λ) =
  −ν₀/2·(log λ + 1/λ), a scaled inverse-χ² with its mode at 1 (the model as given). One session
  of 9 presses has 21 residual degrees of freedom for three factors, and the shared part shows
  only through its non-rigid part (a shift common to every press lies in the fit's translation).
* **Fisher scoring in η = log λ**: the score ∂/∂ηₖ = λₖ(½ rᵀPCₖPr − ½ tr(PCₖ)) and the expected
  information ½ λₖλₗ tr(PCₖPCₗ) (plus the prior's), steps of at most a factor e, λ within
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
_LOG_LO, _LOG_HI = np.log(0.01), np.log(100.0)


@dataclass(frozen=True)
class NoiseFactors:
    """``mode``: the factors (λ_ray, λ_rest, λ_shared) that weight the fit; ``log_var``: the
    posterior variance of each log λ; ``mean``: the posterior means the reported σ is taken at."""

    mode: tuple[float, float, float]
    log_var: tuple[float, float, float]

    @property
    def mean(self) -> tuple[float, float, float]:
        m = np.asarray(self.mode) * np.exp(0.5 * np.asarray(self.log_var))
        return float(m[0]), float(m[1]), float(m[2])


def estimate_noise_factors(raw: np.ndarray, j: np.ndarray, parts: np.ndarray, prior_info: np.ndarray,
                           nu0: float) -> NoiseFactors:
    """REML factors of one session (module doc). ``raw`` (3m,): unwhitened residuals at the fit
    (m); ``j`` (3m, 9): their Jacobian; ``parts`` (3, 3m, 3m): the three covariance parts over
    these presses (m²); ``prior_info`` (9, 9): the information of the parameters' prior;
    ``nu0``: the prior's weight in residual degrees of freedom."""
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
        grad -= 0.5 * nu0 * (1.0 - 1.0 / lam)
        info = 0.5 * np.outer(lam, lam) * np.einsum("pij,qji->pq", pc, pc) + np.diag(0.5 * nu0 / lam)
        step = np.clip(np.linalg.solve(info, grad), -1.0, 1.0)
        eta = np.clip(eta + step, _LOG_LO, _LOG_HI)
        if np.max(np.abs(step)) < 0.01:
            break
    lam = np.exp(eta)
    try:
        log_var = np.clip(np.diag(np.linalg.inv(info)), 0.0, 4.0)
    except np.linalg.LinAlgError:
        log_var = np.zeros(3)
    return NoiseFactors((float(lam[0]), float(lam[1]), float(lam[2])),
                        (float(log_var[0]), float(log_var[1]), float(log_var[2])))
