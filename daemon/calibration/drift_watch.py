"""Drift watch: is the calibration still right? A sequential test on check presses. No threads, no I/O.

After a calibration every button-1 press outside a session is a check press: the fingertip the
headset tracks, f (internal {W}, m), against the one the calibration predicts from the stylus,

    f̂ = R_W_D (p + R_D_P o) + t_W_D        (p, R_D_P: T_D_P; o: the fingertip offset in {P}).

The residual r = f − f̂ is not white: it carries the calibration's own error, the tracker's bias
and its smooth error field, several mm that stay where they are press after press (drift_model.py
writes the model out). So each press is predicted from the earlier ones under that model (a
Gaussian process: the nuisance and the field are learnt as presses come), and what it adds is
judged:

* its innovation e = r − E[r | earlier], covariance V: d² = eᵀV⁻¹e follows χ²₃ while the device
  stays put. A press with d² over ``gate`` (a gross glitch of the tracker, or a big move) is kept
  out of the model; one let in with d² over ``SURPRISE_D2`` counts with its jitter's covariance
  times d² / SURPRISE_D2 (a glitch of a cm or so, under the gate, does not steer the model); one
  that the later presses do not explain (leave-one-out d² over the gate) is taken out again;
* a move of the device at some check τ adds J δξ to every residual after it (J = [−[x]×, I], x the
  press's lever from the device origin; δξ = (δθ, δt), a rotation about the device origin and a
  translation, so any rigid bump). The generalised likelihood ratio of "moved before press τ" on
  the presses in the model, maximised over δξ and over τ in the last ``window`` (at least
  ``min_after`` presses after τ), is Λ = max_τ sᵀF⁻¹s, s = Bᵀ K⁻¹ r, F = Bᵀ K⁻¹ B; for one τ it
  follows χ²₆ while the device stays put. Alarm at Λ > ``h``;
* ``run`` gated presses in a row that one rigid move explains (their χ² after fitting δξ under
  χ²₃ₙ₋₆ at 99.9 %): a move too big for the gate. ``run_tracking`` gated presses in a row, whatever
  they say: the tracking is degraded;
* a CUSUM on the innovations of the presses let in, Sₖ = max(0, Sₖ₋₁ + min(d², cap) − k), alarm
  at Sₖ > ``h_noise``: presses noisier than the model, every way.

The thresholds are those measured in ``hapticalign bench drift`` (docs/benchmarks.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve
from scipy.stats import chi2

from hapticalign.core import Estimate, Press
from hapticalign.daemon.calibration.drift_model import ResidualModel, TrackerError
from hapticalign.stylus import FINGERTIP_OFFSET_PRIOR_STD_M, NOMINAL_FINGERTIP_OFFSET_P

DEFAULT_H = 40.0          # Λ: χ²₆ exceeds it with probability 5.4e-7 (for one τ)
CHANGE_SET_MARGIN = float(chi2.ppf(0.95, 1))   # 3.84: the change point's likelihood-ratio set
DEFAULT_GATE = 16.27      # d²: χ²₃ at 99.9 %
DEFAULT_RUN = 3
DEFAULT_RUN_TRACKING = 5
DEFAULT_K = 6.0
DEFAULT_H_NOISE = 25.0
DEFAULT_CAP = 12.0
DEFAULT_MEMORY = 60       # presses the model keeps (the oldest go)
DEFAULT_WINDOW = 40       # change points tried, back from the last press
DEFAULT_MIN_AFTER = 4    # presses after a change point before it is tried
DEFAULT_INFLATE = 4.0     # the calibration's covariance and the offset's variance, times this
SURPRISE_D2 = 9.0         # d² (χ²₃ at 97 %) over which a press's jitter counts for more, in proportion
READMIT_MAX_MODEL = 12    # a gated run is weighed against the model without each of its presses, up to this size
REASONS = {"moved": "the check presses moved together, as a rigid move of the device would move them",
           "jump": "several check presses in a row far off, as one rigid move of the device would put them",
           "tracking": "several check presses in a row far off, each its own way: hand tracking degraded",
           "noise": "the check presses scatter more than the calibration and the tracker allow"}
GUIDANCE = ("device moved or tracking degraded: the check presses no longer agree with the calibration; "
            "check the Touch's place and the headset's tracking, then recalibrate (the next button-1 press "
            "starts a session)")


@dataclass
class CheckResult:
    """One check press: its residual (m), its innovation's d² (χ²₃ while nothing moved), whether it
    was gated out, the change statistic Λ after it, the watch's level (1: the alarm) and the alarm."""

    residual_m: float
    d2: float
    gated: bool
    glr: float
    cusum: float
    alarm: bool


class DriftWatch:
    """Check presses against one calibration ``est`` (internal {W}); see the module doc."""

    def __init__(self, est: Estimate, *, tracker: TrackerError | None = None, h: float = DEFAULT_H,
                 gate: float = DEFAULT_GATE, run: int = DEFAULT_RUN, run_tracking: int = DEFAULT_RUN_TRACKING,
                 k: float = DEFAULT_K, h_noise: float = DEFAULT_H_NOISE, cap: float = DEFAULT_CAP,
                 memory: int = DEFAULT_MEMORY, window: int = DEFAULT_WINDOW, min_after: int = DEFAULT_MIN_AFTER,
                 inflate: float = DEFAULT_INFLATE):
        self.R = est.pose.rotation.as_matrix()
        self.t = np.asarray(est.pose.translation, dtype=float)
        extras = est.extras or {}
        self.o = np.asarray(extras.get("fingertip_offset_P", NOMINAL_FINGERTIP_OFFSET_P), dtype=float)
        o_std = np.asarray(extras.get("fingertip_offset_std_m", FINGERTIP_OFFSET_PRIOR_STD_M), dtype=float)
        o_std = np.where(np.isfinite(o_std), o_std, FINGERTIP_OFFSET_PRIOR_STD_M)
        self.tracker = tracker or TrackerError()
        self.model = ResidualModel(self.tracker, est.covariance, o_std, inflate)
        self.h, self.gate, self.k, self.h_noise, self.cap = float(h), float(gate), float(k), float(h_noise), float(cap)
        self.run, self.run_tracking = max(2, int(run)), max(2, int(run_tracking))
        self.memory, self.window, self.min_after = max(4, int(memory)), max(1, int(window)), max(2, int(min_after))
        # the presses in the model: residual, design A, HMD→fingertip vector, white W, check number
        self._r: list[np.ndarray] = []
        self._a: list[np.ndarray] = []
        self._rel: list[np.ndarray] = []
        self._w: list[np.ndarray] = []
        self._n: list[int] = []
        self._lam: list[float] = []   # how much less each is trusted than the model says: its surprise at entry
        self._cache = None
        self._gated: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []   # the current run
        self.cusum_noise = 0.0
        self.glr = 0.0
        self.change_at: int | None = None
        self.move: dict | None = None
        self.cusum = 0.0
        self.checks = 0
        self.gated = 0
        self.screened = 0
        self.screened_checks: set[int] = set()   # check numbers taken out of the model again as glitches
        self.alarm = False
        self.alarm_at: int | None = None
        self.alarm_change_at: int | None = None   # the change point the alarm names (moved / jump), else None
        # the earliest check the move may have come before, as far as the presses can tell (below)
        self.change_from: int | None = None
        self.alarm_change_from: int | None = None
        self.reason: str | None = None
        self.last: CheckResult | None = None

    # ------------------------------------------------------------------ one press
    def predicted(self, press: Press) -> np.ndarray:
        """f̂ in {W} (m) for a press's stylus pose."""
        return self.R @ (np.asarray(press.pen_position, dtype=float) + press.pen_orientation.as_matrix() @ self.o) + self.t

    def _terms(self, press: Press):
        rp = press.pen_orientation.as_matrix()
        x = self.R @ (np.asarray(press.pen_position, dtype=float) + rp @ self.o)
        f = np.asarray(press.fingertip_position, dtype=float)
        h = np.asarray(press.hmd_position, dtype=float)
        return f - (x + self.t), self.model.design(x, self.R @ rp), f - h, self.tracker.white(h, f)

    def _factor(self):
        """(designs, HMD→fingertip vectors, K⁻¹, K⁻¹r) of the presses in the model, kept until it changes."""
        if self._cache is None:
            a, rel = np.array(self._a), np.array(self._rel)
            k = self.model.cov(a, rel, a, rel)
            for i, (w, lam) in enumerate(zip(self._w, self._lam)):
                k[3 * i:3 * i + 3, 3 * i:3 * i + 3] += w * lam
            kinv = cho_solve(cho_factor(k, lower=True), np.eye(len(k)))
            self._cache = (a, rel, kinv, kinv @ np.concatenate(self._r))
        return self._cache

    def _innovation(self, r, a, rel, w) -> tuple[np.ndarray, np.ndarray]:
        """(mean, covariance) of a new block of residuals (N presses) given the presses in the model."""
        a, rel = np.reshape(a, (-1, 3, 12)), np.atleast_2d(rel)
        knn = self.model.cov(a, rel, a, rel)
        for i, wi in enumerate(np.reshape(w, (-1, 3, 3))):
            knn[3 * i:3 * i + 3, 3 * i:3 * i + 3] += wi
        if not self._r:
            return np.zeros(3 * len(a)), knn
        ad, reld, kinv, alpha = self._factor()
        knd = self.model.cov(a, rel, ad, reld)
        return knd @ alpha, knn - knd @ kinv @ knd.T

    def _append(self, r, a, rel, w, n: int, lam: float = 1.0) -> None:
        self._r.append(r)
        self._lam.append(lam)
        self._a.append(a)
        self._rel.append(rel)
        self._w.append(w)
        self._n.append(n)
        self._cache = None

    def _set_model(self, lists) -> None:
        self._r, self._a, self._rel, self._w, self._n, self._lam = (list(x) for x in lists)
        self._cache = None

    def check(self, press: Press) -> CheckResult:
        """Feed one check press; the alarm, once raised, stays until a new calibration."""
        r, a, rel, w = self._terms(press)
        self.checks += 1
        if not np.all(np.isfinite(r)):
            d2, gated = math.inf, True
        else:
            self._screen()
            mean, v = self._innovation(r, a, rel, w)
            e = r - mean
            d2 = float(e @ np.linalg.solve(v, e))
            gated = not (math.isfinite(d2) and d2 <= self.gate)
        if gated:
            self.gated += 1
            if np.all(np.isfinite(r)):
                self._gated.append((r, a, rel, w))
            self._judge_run()
        else:
            self._gated.clear()
            # a press that surprised the model (a tracker glitch of a cm or so, under the gate) counts
            # with its jitter scaled up by its surprise: heavy tails, one press at a time
            self._append(r, a, rel, w, self.checks, max(1.0, d2 / SURPRISE_D2))
            if len(self._r) > self.memory:
                self._drop(0)
            self._change_statistic()
        if not gated:   # a gated press is judged by the run rules, not here: one glitch would add cap − k
            self.cusum_noise = max(0.0, self.cusum_noise + min(d2, self.cap) - self.k)
        if not self.alarm and self.glr > self.h:
            self._raise("moved")
        elif not self.alarm and self.cusum_noise > self.h_noise:
            self._raise("noise")
        self.cusum = max(self.glr / self.h, self.cusum_noise / self.h_noise, 1.0 if self.alarm else 0.0)
        res = float(np.linalg.norm(r)) if np.all(np.isfinite(r)) else math.inf
        self.last = CheckResult(res, d2, gated, self.glr, self.cusum, self.alarm)
        return self.last

    def model_checks(self) -> list[int]:
        """The check numbers (1, 2, …) of the presses in the model now: let in, not (yet) screened out."""
        return list(self._n)

    def _raise(self, reason: str) -> None:
        self.alarm, self.alarm_at, self.reason = True, self.checks, reason
        # a rigid move names the check press it came before (kept as it was at the alarm, while
        # ``change_at`` goes on following the likelihood ratio); a noise or tracking alarm names none
        self.alarm_change_at = self.change_at if reason in ("moved", "jump") else None
        self.alarm_change_from = self.change_from if reason in ("moved", "jump") else None

    def _drop(self, i: int) -> None:
        for lst in (self._r, self._a, self._rel, self._w, self._n, self._lam):
            del lst[i]
        self._cache = None

    def _screen(self) -> None:
        """Take out of the model a press that the others, now, do not explain (leave-one-out d² over
        the gate): a glitch let in while the model knew little (its first presses) would otherwise
        skew every later prediction. One at a time, the worst first, two at most per check."""
        for _ in range(2):
            m = len(self._r)
            if m < 4:
                return
            _, _, kinv, alpha = self._factor()
            alpha = alpha.reshape(m, 3)
            loo = [float(alpha[i] @ np.linalg.solve(kinv[3 * i:3 * i + 3, 3 * i:3 * i + 3], alpha[i])) for i in range(m)]
            worst = int(np.argmax(loo))
            if loo[worst] <= self.gate:
                return
            self.screened_checks.add(self._n[worst])
            self._drop(worst)
            self.screened += 1

    # ------------------------------------------------------------------ the tests
    def _change_statistic(self) -> None:
        """Λ = max over τ of the GLR of a rigid move before the τ-th press in the model."""
        m = len(self._r)
        last = m - self.min_after
        first = max(0, m - self.window)
        if last < first:
            self.glr, self.change_at, self.change_from, self.move = 0.0, None, None, None
            return
        a, _, kinv, g = self._factor()
        j = a[:, :, 3:9]                                        # (m, 3, 6)
        g = g.reshape(m, 3)
        kinv = kinv.reshape(m, 3, m, 3)
        s_i = np.einsum("iap,ia->ip", j, g)                    # Jᵢᵀ (K⁻¹r)ᵢ
        z = np.einsum("iap,iajq->ipjq", j, np.einsum("iajb,jbq->iajq", kinv, j)).transpose(0, 2, 1, 3)   # Jᵢᵀ (K⁻¹)ᵢⱼ Jⱼ
        s_suf = np.cumsum(s_i[::-1], axis=0)[::-1]
        z_suf = np.cumsum(np.cumsum(z[::-1, ::-1], axis=0), axis=1)[::-1, ::-1]
        best, best_tau, best_x = 0.0, None, None
        lams = []
        for tau in range(first, last + 1):
            f, s = z_suf[tau, tau], s_suf[tau]
            vals, vecs = np.linalg.eigh(f)
            keep = vals > vals.max() * 1e-9
            x = vecs[:, keep] @ ((vecs[:, keep].T @ s) / vals[keep])
            lam = float(s @ x)
            lams.append(lam)
            if lam > best:
                best, best_tau, best_x = lam, tau, x
        self.glr = best
        self.change_at = None if best_tau is None else self._n[best_tau]
        # The most likely change point is an estimate: on a 2° knock it lands up to 5 presses after
        # the move. The likelihood-ratio set for it (Hinkley 1970) holds every τ whose Λ is within
        # χ²₁(95 %) = 3.84 of the largest; its earliest member is where the move may have begun.
        within = [first + i for i, lam in enumerate(lams) if lam >= best - CHANGE_SET_MARGIN]
        self.change_from = None if best_tau is None else self._n[min(within)]
        self.move = None if best_x is None else {"rotation_deg": round(float(np.degrees(np.linalg.norm(best_x[:3]))), 3),
                                                 "translation_mm": round(float(np.linalg.norm(best_x[3:]) * 1e3), 2)}

    def _judge_run(self) -> None:
        """A run of gated presses: one rigid move, or the tracking?"""
        n = len(self._gated)
        if self.alarm or n < self.run:
            self._run_tracking_check()
            return
        if self._readmit():
            return
        r = np.concatenate([g[0] for g in self._gated[-self.run:]])
        a = np.array([g[1] for g in self._gated[-self.run:]])
        rel = np.array([g[2] for g in self._gated[-self.run:]])
        w = np.array([g[3] for g in self._gated[-self.run:]])
        mean, v = self._innovation(r, a, rel, w)
        e = r - mean
        b = a[:, :, 3:9].reshape(-1, 6)
        vb = np.linalg.solve(v, b)
        f, s = b.T @ vb, vb.T @ e
        x = np.linalg.lstsq(f, s, rcond=None)[0]
        rest = float(e @ np.linalg.solve(v, e) - s @ x)
        if rest <= chi2.ppf(0.999, 3 * self.run - 6):
            self.move = {"rotation_deg": round(float(np.degrees(np.linalg.norm(x[:3]))), 3),
                         "translation_mm": round(float(np.linalg.norm(x[3:]) * 1e3), 2)}
            self.change_at = self.change_from = self.checks - self.run + 1
            self._raise("jump")
            return
        self._run_tracking_check()

    def _readmit(self) -> bool:
        """A run of gated presses that agree with the model once one press is taken out of it: that
        press was the glitch (one let in while the model knew little), not the run. True when it was
        dropped and the run taken in instead."""
        m = len(self._r)
        if m > READMIT_MAX_MODEL:
            return False
        keep = (list(self._r), list(self._a), list(self._rel), list(self._w), list(self._n), list(self._lam))
        run = list(self._gated)
        for i in range(m):
            self._set_model(lst[:i] + lst[i + 1:] for lst in keep)
            ok = True
            for r, a, rel, w in run:
                mean, v = self._innovation(r, a, rel, w)
                e = r - mean
                if not float(e @ np.linalg.solve(v, e)) <= self.gate:
                    ok = False
                    break
            if ok:
                self.screened_checks.add(keep[4][i])
                first = self.checks - len(run) + 1
                for j, (r, a, rel, w) in enumerate(run):
                    self._append(r, a, rel, w, first + j)
                self._gated.clear()
                self.screened += 1
                self._change_statistic()
                return True
        self._set_model(keep)
        return False

    def _run_tracking_check(self) -> None:
        if not self.alarm and len(self._gated) >= self.run_tracking:
            self._raise("tracking")

    # ------------------------------------------------------------------ status
    def status_json(self) -> dict:
        """The status message's ``drift`` object (docs/zenoh-api.md)."""
        last = self.last
        return {
            "checks": self.checks,
            "in_model": len(self._r),
            "gated": self.gated,
            "screened": self.screened,
            "cusum": round(self.cusum, 3),
            "threshold": 1.0,
            "glr": round(self.glr, 3),
            "glr_threshold": self.h,
            "cusum_noise": round(self.cusum_noise, 3),
            "change_at_check": self.change_at,
            "move": self.move,
            "alarm": self.alarm,
            "alarm_at_check": self.alarm_at,
            "reason": None if self.reason is None else REASONS[self.reason],
            "last_residual_m": None if last is None or not math.isfinite(last.residual_m) else round(last.residual_m, 5),
            "last_d2": None if last is None or not math.isfinite(last.d2) else round(last.d2, 3),
            "guidance": GUIDANCE if self.alarm else "",
        }
