"""One calibration's check presses judged in order: the drift watch, then the refiner. No threads, no I/O.

What the daemon does with a check press the station core captured (``CheckCaptured``), as one
sequence both the daemon's keeper (``keeper.CalibrationKeeper``) and offline replay
(``replay.checks``) run, so a replayed check press is judged by the very code that judged it:

1. the ``/capture`` record: ``check: true``, its check number (``index``: the watch's count + 1)
   and the capture result;
2. a press the capture accepted, while the calibration may be used (``usable``), is fed to the
   ``DriftWatch``: its judgement goes into the record as ``drift`` {residual_m, d2, gated, glr,
   cusum, alarm}; accepted while the calibration's world is not usable (a restored pose the
   headset has not confirmed): ``judged: false``, the watch never sees it;
3. a judged press is then offered to the ``CheckRefiner`` (when refinement is on): the refined
   estimate comes back when the folded set changed, to be published with ``refined_by_checks``.

``folded()`` numbers the folded check presses as the stored calibration does: after the ones
carried over a restart (a restored watch counts from 1 again).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hapticalign.core import Estimate, Press
from hapticalign.daemon.calibration.check_refine import CheckRefiner
from hapticalign.daemon.calibration.drift_model import TrackerError
from hapticalign.daemon.calibration.drift_watch import CheckResult, DriftWatch


@dataclass(frozen=True)
class CheckJudgement:
    """What one check press came to: the ``/capture`` record, the watch's result (None when the
    watch did not see it), and whether this press raised the alarm."""

    record: dict
    result: CheckResult | None
    alarm_raised: bool


def drift_record(r: CheckResult) -> dict:
    """The ``drift`` object of a check press's ``/capture`` record (non-finite numbers as None)."""
    return {"residual_m": r.residual_m if np.isfinite(r.residual_m) else None, "d2": r.d2 if np.isfinite(r.d2) else None,
            "gated": r.gated, "glr": r.glr, "cusum": r.cusum, "alarm": r.alarm}


class CheckJudge:
    """The drift watch and refiner of one calibration (see the module doc).

    ``reference``: the pose the watch compares with (the session's own, never a refined one);
    ``tracker``: the watch's tracker model (``TrackerError.from_settings(cfg.drift)``);
    ``refiner``: a ``CheckRefiner`` or None (not refined); ``carried``: (check number, Press) folded
    in before a restart, already in the refiner's base."""

    def __init__(self, reference: Estimate, *, tracker: TrackerError | None = None, refiner: CheckRefiner | None = None,
                 carried=()):
        self.drift = DriftWatch(reference, tracker=tracker)
        self.refiner = refiner
        self.carried: list[tuple[int, Press]] = list(carried)

    @classmethod
    def for_session(cls, est: Estimate, presses, estimate_fn, drift_cfg, *, tracker: TrackerError | None = None) -> "CheckJudge":
        """A session's final estimate ``est`` from its accepted ``presses``: the watch on it (its tracker
        model ``tracker``, else ``drift_cfg``'s), and (``drift_cfg.refine``) a refiner re-estimating
        with the session's ``estimate_fn``."""
        refiner = (CheckRefiner(list(presses), estimate_fn, confirm=drift_cfg.confirm_checks)
                   if drift_cfg.refine else None)
        return cls(est, tracker=tracker or TrackerError.from_settings(drift_cfg), refiner=refiner)

    def judge(self, result, *, usable: bool) -> CheckJudgement:
        """Check press ``result`` (a ``CaptureResult``): its record and the watch's judgement (the
        daemon calls it under the lock its status reads the watch under)."""
        rec = {"check": True, "index": self.drift.checks + 1, **result.to_json()}
        if result.accepted and not usable:
            rec["judged"] = False
            return CheckJudgement(rec, None, False)
        if not result.accepted:
            return CheckJudgement(rec, None, False)
        r = self.drift.check(result.press)
        rec["drift"] = drift_record(r)
        return CheckJudgement(rec, r, bool(r.alarm and self.drift.alarm_at == self.drift.checks))

    def refine(self, press: Press, r: CheckResult) -> Estimate | None:
        """Offer a judged check press to the refiner: the refined estimate when the folded set
        changed and the refit worked, else None (``refiner.error`` says why a refit failed)."""
        if self.refiner is None:
            return None
        return self.refiner.observe(self.drift.checks, press, r, self.drift)

    def folded(self) -> list[tuple[int, Press]]:
        """(check number, press) of every check press in the refined pose: the carried ones, then
        this watch's, numbered after them."""
        after = max((k for k, _ in self.carried), default=0)
        own = [] if self.refiner is None else [(after + k, p) for k, p in self.refiner.folded]
        return self.carried + own

    def n_presses(self) -> int:
        """Presses the refined pose comes from: the refiner's base (session + carried) and this watch's folded ones."""
        return 0 if self.refiner is None else len(self.refiner.session) + self.refiner.n
