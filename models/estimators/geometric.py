"""``geometric``: a MAP fit of T_W_D and the user's fingertip offset to all presses at once.

Model (all in metres; {W} internal): press i measures the fingertip

    fᵢ = R_W_D (pᵢ + Rᵢ o) + t_W_D + eᵢ,

with (pᵢ, Rᵢ) = T_D_P from the device, o the fingertip position in {P} (unknown, one per session,
weak Gaussian prior around ``stylus.NOMINAL_FINGERTIP_OFFSET_P``) and e the stacked fingertip
errors with the correlated covariance of ``FingertipNoiseModel`` (view-ray white part, grip
jitter, smooth tracker bias). Unlike the deterministic chain the fingertip's *rotation* is never
used: the grip's rotation varies between users (paper §2), its position on the button does not.

Steps: closed-form starts (Kabsch on the nominal offset, over all presses and every triple, scored
robustly); a Gauss-Newton search over the subsets that leave out up to ``max_outliers`` presses
(linearised once, every subset scored in one batch; stepping down from the most presses left
out, a likelihood-ratio test of the last one dropped against the noise scale of the presses
kept, with the session's fitted view-ray anisotropy); a Levenberg-Marquardt refit on the inliers
(scipy.optimize.least_squares). The three parts of the noise model (white along the view ray,
white across it, the shared bias and field) are scaled per session by factors estimated from the
residuals (REML, models/estimators/noise_scales.py): each press has its own HMD→fingertip ray,
so one session shows how much of its scatter lies along the rays and how much across (its
anisotropy ρ, reported as ``view_ray_std_m``), while a bias shared by every press stays what the
tracker model states. The fit is weighted at the factors' mode, and the covariance, the inverse
Gauss-Newton information, is taken at their posterior mean, so that it carries what one session
leaves unknown about its own noise level and shape. The model's arithmetic (residuals, Jacobians,
the batched subset χ²) is in models/estimators/geometric_model.py.

Where a prior enters: the fingertip offset's Gaussian prior is the three rows of
``_Session.prior_rows`` (their Jacobian there too), shared by the refit (``_refine``), the subset
search (``subset_scorer``) and the covariance (``_report``); a calibrated per-user prior replaces
``o_prior`` / ``o_std`` or adds rows there.
"""
from __future__ import annotations

import copy
from functools import lru_cache
from math import comb
from typing import Sequence

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from hapticalign.core import Estimate, Pose, Press
from hapticalign.errors import ConfigError, EstimationError
from hapticalign.models.estimators.base import Estimator, validate_presses
from hapticalign.models.estimators.closed_form import kabsch, kabsch_many
from hapticalign.models.estimators.geometric_model import _dof, _left_jacobian, _linearise, _Session, _skew, _State, _subsets
from hapticalign.models.estimators.noise import DEFAULT_TRACKER, FingertipNoiseModel
from hapticalign.models.estimators.noise_scales import ANISOTROPY_PRIOR_STD, NoiseFactors, estimate_noise_factors
from hapticalign.stylus import FINGERTIP_OFFSET_PRIOR_STD_M, NOMINAL_FINGERTIP_OFFSET_P

# Leave-k-out subsets tried exhaustively up to this many (C(9, 3) = 84); beyond it, greedily.
MAX_SUBSETS = 300
# Beyond this rotation σ (deg, any axis) the presses do not determine the device's orientation.
DEGENERATE_ROTATION_STD_DEG = 20.0
# The Touch's workspace (paper §2.4, 431 W × 348 H × 165 D mm) as a box in {D} for the predicted error.
_WS_HALF = np.array([0.2155, 0.174, 0.0825])
_WS_CENTRE = np.array([0.0, 0.045, -0.014])
_WS_GRID = np.array(np.meshgrid(*[[-1.0, 0.0, 1.0]] * 3, indexing="ij")).reshape(3, -1).T * _WS_HALF + _WS_CENTRE

# scipy.stats quantiles cost ~0.1 ms a call; the few arguments a session needs repeat endlessly.
@lru_cache(maxsize=1024)
def _chi2_ppf(q: float, dof: int) -> float:
    return float(chi2.ppf(q, dof))


@lru_cache(maxsize=1024)
def _chi2_cdf(x: float, dof: int) -> float:
    return float(chi2.cdf(x, dof))


class GeometricEstimator(Estimator):
    """MAP fit of R_W_D, t_W_D and the fingertip offset in {P}; robust, with calibrated covariance.

    Options (defaults in brackets):

    * ``tracker`` [``hand-tracking``]: the named tracker model (models/estimators/noise.py:
      ``hand-tracking``, the published figures of a headset's hand tracking, or ``white``, a
      tracker with no systematic error); its fields may be changed one by one
      (``along_ray_std_m``, ``across_ray_std_m``, ``jitter_std_m``, ``bias_std_m``, ...), metres;
      or ``noise``: a whole ``FingertipNoiseModel``.
    * ``offset_prior_P`` [NOMINAL_FINGERTIP_OFFSET_P], ``offset_prior_std_m``
      [FINGERTIP_OFFSET_PRIOR_STD_M]: the prior on the fingertip offset in {P}, metres.
    * ``max_outliers`` [3]: most presses dropped as gross errors; ``min_inliers`` [5] kept at least.
    * ``alpha`` [0.01]: false-alarm rate of the outlier test per session: leaving a press out must
      lower χ² by more than χ²₃(1 − ``alpha``/N) (Bonferroni over the presses: 16.0 for 9), after
      scaling by the variance factor of the presses kept (``_selection_scale``).
    * ``variance_prior_dof`` [5]: how many residual degrees of freedom the noise model is worth
      when the per-session factors on its three parts (white along the view ray, white across it,
      the shared bias and field) are estimated from the residuals (REML, ``_noise_scales``): 2×
      this on the white level, this on the shared factor; and in the outlier test's noise scale
      (``_selection_scale``).
    * ``anisotropy_prior_std`` [1.0]: σ of the prior on the log of the session's view-ray
      anisotropy (along-ray over across-ray σ) around the model's (noise_scales.py).
    * warnings: ``cluster_radius_m`` [0.05] (all presses within it of their centre),
      ``depth_spread_m`` [0.02] (σ of the presses along the mean view ray),
      ``offset_prior_ratio`` [0.8] (posterior/prior σ of the offset above it: stylus rotation
      too small to observe the offset).
    """

    name = "geometric"

    def __init__(
        self,
        *,
        noise: FingertipNoiseModel | None = None,
        tracker: str | None = None,
        offset_prior_P=None,
        offset_prior_std_m=None,
        max_outliers: int = 3,
        min_inliers: int = 5,
        alpha: float = 0.01,
        variance_prior_dof: float = 5.0,
        anisotropy_prior_std: float = ANISOTROPY_PRIOR_STD,
        cluster_radius_m: float = 0.05,
        depth_spread_m: float = 0.02,
        offset_prior_ratio: float = 0.8,
        **noise_fields,
    ):
        if noise is not None and (noise_fields or tracker is not None):
            raise ConfigError("give either noise= or a tracker and its fields, not both")
        try:
            self.noise = noise or FingertipNoiseModel.named(tracker or DEFAULT_TRACKER, **noise_fields)
        except TypeError as exc:
            raise ConfigError(f"geometric: unknown option: {exc}") from None
        self.o_prior = np.asarray(NOMINAL_FINGERTIP_OFFSET_P if offset_prior_P is None else offset_prior_P, dtype=float)
        self.o_std = np.asarray(FINGERTIP_OFFSET_PRIOR_STD_M if offset_prior_std_m is None else offset_prior_std_m, dtype=float)
        if self.o_prior.shape != (3,) or self.o_std.shape != (3,) or np.any(self.o_std <= 0):
            raise ConfigError("geometric: offset_prior_P and offset_prior_std_m must be 3 numbers (σ > 0), metres")
        if int(max_outliers) < 0 or int(min_inliers) < 4:
            raise ConfigError("geometric: max_outliers must be ≥ 0 and min_inliers ≥ 4")
        if not 0 < alpha < 0.5:
            raise ConfigError(f"geometric: alpha must lie in (0, 0.5), got {alpha}")
        self.max_outliers = int(max_outliers)
        self.min_inliers = int(min_inliers)
        self.alpha = float(alpha)
        self.nu0 = float(variance_prior_dof)
        if not anisotropy_prior_std > 0:
            raise ConfigError(f"geometric: anisotropy_prior_std must be > 0, got {anisotropy_prior_std}")
        self.anisotropy_prior_std = float(anisotropy_prior_std)
        self.cluster_radius_m = float(cluster_radius_m)
        self.depth_spread_m = float(depth_spread_m)
        self.offset_prior_ratio = float(offset_prior_ratio)

    # -- the pieces -------------------------------------------------------------------------

    def _start(self, s: _Session) -> tuple[_State, np.ndarray]:
        """Best closed-form start (Kabsch with the nominal offset) and its robust inlier guess.

        Candidates: all presses, and every triple (≤ 12 presses), so that up to N − 3 gross
        errors cannot spoil every start; each is scored by a truncated χ² over all presses.
        """
        a = s.points_D(s.o_prior)
        rots, trans = [], []
        full = kabsch(a, s.f)
        if full is not None:
            rots.append(full.rotation.as_matrix())
            trans.append(full.translation)
        if s.n <= 12:
            r3, t3 = kabsch_many(a, s.f, np.array(_subsets(s.n, 3)))
            rots.extend(r3)
            trans.extend(t3)
        if not rots:
            raise EstimationError("degenerate geometry: the fingertip positions are collinear or coincide; no rotation is defined")
        rots, trans = np.array(rots), np.array(trans)
        blocks = np.stack([s.cov[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] for i in range(s.n)])
        g = rots[:, None] @ s.rp[None]  # R Rᵢ: (K, N, 3, 3)
        c = blocks[None] + (g * s.o_std**2) @ np.swapaxes(g, -1, -2)
        r = a[None] @ np.swapaxes(rots, 1, 2) + trans[:, None, :] - s.f[None]
        m = np.einsum("kni,kni->kn", r, np.linalg.solve(c, r[..., None])[..., 0])
        cut = _chi2_ppf(0.99, 3)
        k = int(np.argmin(np.minimum(m, cut).sum(axis=1)))
        best_m = m[k]
        keep = max(s.n - self.max_outliers, min(self.min_inliers, s.n))
        inliers = np.flatnonzero(best_m < cut)
        if len(inliers) < keep:
            inliers = np.sort(np.argsort(best_m)[:keep])
        return _State(rots[k].copy(), trans[k].copy(), s.o_prior.copy()), inliers

    def _refine(self, s: _Session, state: _State, idx) -> _State:
        """Nonlinear MAP fit on the presses ``idx``: scipy.optimize.least_squares (MINPACK
        Levenberg-Marquardt) over x = (φ, t, o) with R = exp([φ]×)·R₀, analytic Jacobian.

        Residuals and Jacobian come from one evaluation per x (MINPACK asks for the Jacobian at
        the point it has just evaluated): the model's linearisation (``_linearise``) at that state
        on these presses, whitened, the rotation columns taken through the SO(3) left Jacobian of φ.
        The presses' rows are selected once per fit: the daemon waits on this loop after every press.
        """
        idx = np.asarray(idx, dtype=int)
        white = s.whitener(idx)
        r0 = state.R
        p, rp, f = s.p[idx], s.rp[idx], s.f[idx]
        prior_j = s.prior_rows(state)[1]
        cache: dict = {}

        def evaluate(x: np.ndarray):
            key = x.tobytes()
            if key not in cache:
                R = Rotation.from_rotvec(x[:3]).as_matrix() @ r0
                raw, j = _linearise(R, x[3:6], x[6:9], p, rp, f)
                j = white @ j
                j[:, 0:3] = j[:, 0:3] @ _left_jacobian(x[:3])
                r = np.concatenate([white @ raw, (x[6:9] - s.o_prior) / s.o_std])
                cache.clear()
                cache[key] = (r, np.vstack([j, prior_j]), R)
            return cache[key]

        x0 = np.concatenate([np.zeros(3), state.t, state.o])
        sol = least_squares(lambda x: evaluate(x)[0], x0, jac=lambda x: evaluate(x)[1], method="lm",
                            xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200)
        if not np.all(np.isfinite(sol.x)):
            raise EstimationError("the fit diverged (non-finite parameters)")
        return _State(evaluate(sol.x)[2], sol.x[3:6].copy(), sol.x[6:9].copy())

    def _select(self, s: _Session, state: _State) -> np.ndarray:
        """The inlier set: leave out the fewest presses for which the rest fits the noise model."""
        n = s.n
        kmax = max(0, min(self.max_outliers, n - self.min_inliers))
        best: dict[int, tuple[float, tuple]] = {}
        # One linearisation of every press serves every subset (they differ only in which rows count).
        scorer = s.subset_scorer(*s.raw_linearisation(state), *s.prior_rows(state))

        def best_of(k: int) -> tuple[float, tuple]:
            if k not in best:
                if comb(n, k) <= MAX_SUBSETS:
                    subsets = _subsets(n, n - k)
                else:
                    # Long sessions: grow the left-out set greedily from the best smaller one.
                    kept = best_of(k - 1)[1]
                    subsets = [tuple(i for i in kept if i != jj) for jj in kept]
                scores = scorer(np.array(subsets, dtype=int))
                i = int(np.argmin(scores))   # the first of equal scores, as min() over the list was
                best[k] = (float(scores[i]), subsets[i])
            return best[k]

        drop_cut = _chi2_ppf(1 - self.alpha / n, 3)
        k_sel = 0
        # Step down from the most presses that may be left out: take the largest k whose last
        # drop is still significant. Each step is a likelihood-ratio (mean-shift) test of one press
        # against the noise scale of the presses kept at that k, which are the ones assumed clean
        # there; outliers among the dropped cannot inflate it and mask each other.
        for k in range(kmax, 0, -1):
            chi_k = best_of(k)[0]
            gain = best_of(k - 1)[0] - chi_k
            if gain / self._selection_scale(chi_k, n - k) > drop_cut:
                k_sel = k
                break
        return np.array(best_of(k_sel)[1], dtype=int)

    @staticmethod
    def _selection_shape(scales: tuple[float, float, float]) -> tuple[float, float, float]:
        """The factors the outlier search judges with: the session's fitted view-ray anisotropy
        (λ_along/λ_across) at the model's level (their geometric mean 1) and the shared part as
        modelled. The level is left to ``_selection_scale``, which takes it from the presses kept
        at each step, so gross errors cannot hide behind a level they inflated themselves; the
        shape is kept because judging an anisotropic session (a depth camera's 3× along the ray)
        against the model's shape names its large along-ray residuals gross."""
        g = np.sqrt(scales[0] * scales[1])
        return (scales[0] / g, scales[1] / g, 1.0)

    def _selection_scale(self, chi_sq: float, m: int) -> float:
        """The noise scale the outlier test divides by: the residual variance factor of m presses
        taken as clean, shrunk toward the noise model by ``variance_prior_dof``, within 0.1…100
        (below 1 on sessions quieter than modelled, so that their errors of 1 cm still show).

        The m kept are the m best of the presses at that step, so under the step's null
        hypothesis (the press tested is clean too) their χ² is trimmed: a clean session's is short
        of its mean by about a fifth (E of the 8 smallest of 9 χ²₃ over 3·8 is 0.82). The scale is
        not corrected for it, on purpose. At the step that finds a glitch the kept presses are all
        good and their χ² is *not* trimmed, so a correction (dividing by 0.79–0.82) raises the
        scale exactly where the test must see the glitch. Measured paired against the uncorrected
        scale on 1,000 sessions per profile (issue 27, docs/estimators.md): the correction named
        half as many good presses gross and made clean sessions up to 3.8 % better, but sessions
        with 1–3 gross errors of 1–3 cm up to 4.5 % worse (1.9–3.2 standard errors); a lower
        ``alpha`` or half the correction trade the same way, and a scale from the median of the
        kept presses' deletion statistics (which trimming hardly moves) gained nothing on clean
        sessions and lost up to 3.4 % with gross errors (300 sessions). What this scale does take
        from the session is the shape (``_selection_shape``)."""
        return float(np.clip((self.nu0 + chi_sq) / (self.nu0 + _dof(m)), 0.1, 100.0))

    def with_offset_prior(self, mean_m, std_m) -> "GeometricEstimator":
        """This estimator with another prior on the fingertip offset in {P} (mean and per-axis σ,
        m): a user's grip profile, or a stored session's own. A new estimator; this one is unchanged,
        so one daemon can run sessions of several users side by side with their refits."""
        new = copy.copy(self)
        new.o_prior, new.o_std = np.asarray(mean_m, dtype=float), np.asarray(std_m, dtype=float)
        return new

    # -- the estimator ----------------------------------------------------------------------

    def estimate(self, presses: Sequence[Press]) -> Estimate:
        presses = list(presses) if presses is not None else None
        validate_presses(presses)
        s = _Session(presses, self.noise, self.o_prior, self.o_std)
        state, inliers = self._start(s)
        state = self._refine(s, state, inliers)
        fitted = (inliers.tolist(), s.scales)   # what ``state`` is the optimum of
        for _ in range(4):
            scales = s.scales
            shape = self._selection_shape(scales)
            if scales != shape:
                s.set_scales(*shape)
            chosen = self._select(s, state)
            s.set_scales(*scales)
            if fitted != (chosen.tolist(), s.scales):   # the same fit again would not move
                state = self._refine(s, state, chosen)
                fitted = (chosen.tolist(), s.scales)
            factors = self._noise_scales(s, state, chosen)
            settled = all(abs(np.log(a / b)) < 0.05 for a, b in zip(factors.mode, s.scales))
            if not settled:
                s.set_scales(*factors.mode)
                state = self._refine(s, state, chosen)
                fitted = (chosen.tolist(), s.scales)
            if np.array_equal(chosen, inliers) and settled:
                break
            inliers = chosen
        # The fit is weighted by the factors' mode; its σ is taken at their posterior mean, so
        # that the factors' own uncertainty is in it (noise_scales.py).
        s.set_scales(*factors.mean)
        return self._report(s, state, chosen, factors)

    def _noise_scales(self, s: _Session, state: _State, idx) -> NoiseFactors:
        """Per-session factors on the noise model's three parts from the inliers' residuals
        (models/estimators/noise_scales.py)."""
        raw, j = s.raw_linearisation(state, idx)
        prior_j = s.prior_rows(state)[1]
        return estimate_noise_factors(raw, j, s.parts(idx), prior_j.T @ prior_j, self.nu0, self.anisotropy_prior_std)

    def _report(self, s: _Session, state: _State, inliers: np.ndarray, factors: NoiseFactors | None = None) -> Estimate:
        r, j = s.residual_and_jacobian(state, inliers, s.whitener(inliers))
        info = j.T @ j
        try:
            cov9 = np.linalg.inv(info)
        except np.linalg.LinAlgError:
            raise EstimationError("degenerate geometry: the presses do not determine the pose (singular information)") from None
        chi_sq = float(r @ r)
        nu = _dof(len(inliers))
        s2 = s.white_scale
        cov6 = cov9[:6, :6]
        rot_std_deg = np.degrees(np.sqrt(np.diag(cov6)[:3]))
        pos_std = np.sqrt(np.diag(cov6)[3:])
        if not np.all(np.isfinite(cov6)) or np.max(rot_std_deg) > DEGENERATE_ROTATION_STD_DEG:
            raise EstimationError(
                f"degenerate geometry: rotation σ {np.max(rot_std_deg):.3g}° exceeds {DEGENERATE_ROTATION_STD_DEG}°; "
                "press at places spread in all three directions"
            )
        pose = Pose(state.rotation, state.t)
        pred = pose.apply(s.points_D(state.o))
        dist = np.linalg.norm(pred - s.f, axis=1)
        outliers = [i for i in range(s.n) if i not in set(inliers.tolist())]
        residuals = dist.copy()
        residuals[outliers] = np.nan
        o_std_post = np.sqrt(np.diag(cov9)[6:])
        warnings = self._warnings(s, inliers, cov9, s2)
        extras = {
            "fingertip_offset_P": state.o.tolist(),
            "fingertip_offset_std_m": o_std_post.tolist(),
            "outlier_residuals_m": [float(dist[i]) for i in outliers],
            "chi2": chi_sq,
            "dof": nu,
            "variance_factor": s2,
            "noise_factors": {"along_ray": s.scales[0], "across_ray": s.scales[1], "shared": s.scales[2]},
            "view_ray_std_m": view_ray_std(s, factors),
            "predicted_workspace_error_m": predicted_workspace_error(pose, cov6),
        }
        return Estimate(
            pose=pose,
            method=self.name,
            position_std_m=pos_std,
            rotation_std_deg=rot_std_deg,
            covariance=cov6,
            residuals_m=residuals,
            outliers=outliers,
            warnings=warnings,
            extras=extras,
        )

    def _warnings(self, s: _Session, inliers: np.ndarray, cov9: np.ndarray, s2: float) -> list[str]:
        out = []
        f = s.f[inliers]
        radius = float(np.max(np.linalg.norm(f - f.mean(axis=0), axis=1)))
        if radius < self.cluster_radius_m:
            out.append(
                f"clustered presses: all within {radius * 100:.1f} cm of their centre "
                f"(warning below {self.cluster_radius_m * 100:.0f} cm); spread them over the workspace"
            )
        rays = f - s.h[inliers]
        norms = np.linalg.norm(rays, axis=1)
        if np.all(norms > 0):
            u = (rays / norms[:, None]).mean(axis=0)
            if np.linalg.norm(u) > 0:
                u /= np.linalg.norm(u)
                depth = float(np.std(f @ u))
                if depth < self.depth_spread_m:
                    out.append(
                        f"little spread in depth: the presses spread {depth * 1000:.1f} mm (σ) along the view direction "
                        f"(warning below {self.depth_spread_m * 1000:.0f} mm); press nearer and farther too"
                    )
        ratio = np.sqrt(np.diag(cov9)[6:]) / s.o_std
        if np.max(ratio) > self.offset_prior_ratio:
            rots = Rotation.from_matrix(s.rp[inliers])
            spread = max(float(np.degrees((rots[i].inv() * rots).magnitude().max())) for i in range(len(rots)))
            axis = "xyz"[int(np.argmax(ratio))]
            out.append(
                f"too little stylus rotation to observe the fingertip offset: the pen turned at most {spread:.0f}° "
                f"between presses, so the offset along {{P}} {axis} rests on the prior "
                f"(posterior/prior σ {np.max(ratio):.2f}); turn the stylus more between presses"
            )
        if s2 > 4.0:
            out.append(f"residuals are {np.sqrt(s2):.1f}× the noise model's white part; σ inflated accordingly")
        return out


def view_ray_std(s: _Session, factors: NoiseFactors | None) -> dict:
    """The session's fitted white error at the model's reference range (m): σ along and across
    the view ray at the factors' mode (the structure the fit was weighted with), their ratio ρ
    (the view-ray anisotropy) and the posterior σ of log ρ."""
    mode = factors.mode if factors is not None else s.scales
    along = s.along_std_m * np.sqrt(mode[0])
    across = s.across_std_m * np.sqrt(mode[1])
    return {"along": float(along), "across": float(across), "ratio": float(along / across),
            "ratio_log_std": float(factors.anisotropy_log_std) if factors is not None else 0.0}


def predicted_workspace_error(pose: Pose, cov6: np.ndarray) -> float:
    """RMS predicted position error (m) over the Touch's workspace box, from the pose covariance.

    A point x_D maps with error Jacobian [−[R x]×, I]; the figure is the RMS of sqrt(trace) over a
    3×3×3 grid of the published 431 × 348 × 165 mm workspace (target registration error, not FRE).
    """
    rx = pose.rotation.apply(_WS_GRID)
    jac = np.concatenate([-_skew(rx), np.broadcast_to(np.eye(3), (len(_WS_GRID), 3, 3))], axis=2)
    var = np.einsum("nij,jk,nik->n", jac, cov6, jac)
    return float(np.sqrt(np.mean(var)))
