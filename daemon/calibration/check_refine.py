"""Consistent check presses refine the pose, as further presses of its session. No threads, no I/O.

A check press the drift watch finds consistent with the calibration is one more correspondence of
the same use of the headset: the same tracker bias, the same grip. So the pose is estimated again
from the session's accepted presses plus those check presses, by the session's estimator (and
prior), and published as the current calibration with ``refined_by_checks: n``.

What makes that sound, and keeps a move from being learnt instead of flagged:

* **The watch keeps its reference.** The drift watch goes on comparing every check press with the
  session's own pose (its reference: ``DriftWatch(session_estimate)``, never rebuilt from a refined
  pose, and stored with the refined calibration so a restart's watch starts from it too). Were the
  watch re-referenced on each refinement, a slow creep of the device would be chased press by
  press and never add up to an alarm; against a fixed reference it adds up exactly as without
  refinement: refining changes nothing the watch sees or decides.
* **Only confirmed presses.** A check press is folded in only once ``confirm`` later check presses
  have come with no alarm (default: the watch's ``min_after``, the presses after a change point
  before its likelihood ratio can test it) and it is still in the watch's model then (let in, not
  gated, not screened out as a glitch since). The first presses after a bump are therefore not in
  the pose when the alarm comes, unless the watch needs more than ``confirm`` presses to see it;
  a folded press the watch later screens out as a glitch is taken out again.
* **Alarm: no more, and out with what came after the move.** Once the watch raises its alarm
  nothing more is folded in: the device moved or the tracking went bad, and the guidance is to
  recalibrate. A move the watch needs more than ``confirm`` presses to see (a 2° knock about the
  base: 9 at the median) has had some of its presses confirmed and folded in by then; so when the
  alarm is a rigid move (``moved`` or ``jump``), every folded press from the earliest check the
  move may have come before (``DriftWatch.alarm_change_from``: the change point's likelihood-ratio
  set, not only its most likely value, which can land a few presses late) is taken out, and the
  pose estimated again from the presses before it: the pose published at the alarm rests only on
  presses from before the move.

At most ``max_checks`` check presses are kept (the newest), so one refit stays a few ms.
"""
from __future__ import annotations

from typing import Callable

from hapticalign.core import Estimate, Press
from hapticalign.daemon.calibration.drift_watch import DEFAULT_MIN_AFTER, CheckResult, DriftWatch
from hapticalign.errors import EstimationError, InputError

DEFAULT_MAX_CHECKS = 60


class CheckRefiner:
    """The check presses folded into one session's calibration (see the module doc).

    ``session_presses``: the session's accepted presses, in order; ``estimate_fn(presses)``: the
    session's estimator. ``folded``: (check number, press) in the refined pose, oldest first.
    """

    def __init__(self, session_presses: list[Press], estimate_fn: Callable[[list], Estimate], *,
                 confirm: int = DEFAULT_MIN_AFTER, max_checks: int = DEFAULT_MAX_CHECKS):
        self.session = list(session_presses)
        self.estimate_fn = estimate_fn
        self.confirm = max(0, int(confirm))
        self.max_checks = max(1, int(max_checks))
        self._pending: dict[int, Press] = {}
        self.folded: list[tuple[int, Press]] = []
        self.error: str | None = None   # why the last refit failed (the pose before it stays)

    @property
    def n(self) -> int:
        return len(self.folded)

    def presses(self) -> list[Press]:
        """The presses the refined pose comes from: the session's, then the folded check presses."""
        return self.session + [p for _, p in self.folded]

    def observe(self, number: int, press: Press | None, result: CheckResult | None, watch: DriftWatch) -> Estimate | None:
        """Check press ``number`` was judged by ``watch`` (``press`` None: it was not accepted by the
        capture). Returns the refined estimate when the folded set changed and the refit succeeded."""
        if watch.alarm:
            self._pending.clear()
            cut = watch.alarm_change_from
            if cut is None or all(k < cut for k, _ in self.folded):
                return None
            self.folded = [(k, p) for k, p in self.folded if k < cut]
            return self._refit()
        if press is not None and result is not None and not result.gated:
            self._pending[number] = press
        in_model = set(watch.model_checks())
        changed = False
        for k in sorted(self._pending):
            if k > watch.checks - self.confirm:
                break
            p = self._pending.pop(k)
            if k in in_model:
                self.folded.append((k, p))
                changed = True
        kept = [(k, p) for k, p in self.folded if k not in watch.screened_checks][-self.max_checks:]
        changed = changed or len(kept) != len(self.folded)
        self.folded = kept
        if not changed:
            return None
        return self._refit()

    def _refit(self) -> Estimate | None:
        try:
            est = self.estimate_fn(self.presses())
        except (InputError, EstimationError) as exc:
            self.error = str(exc)
            return None
        self.error = None
        return est
