"""Speculative estimates: a press's estimate computed while its button is still being debounced.

With ``capture.align = "before"`` a capture needs nothing from after the press, so the worker can
capture a press and run the estimator on it as soon as the button's level first changes (the
reader's ``ButtonEdge``), while the debounce (``device.debounce_ms``) still decides whether it is a
press at all. When the debounced press comes and its capture gives the same press, the session's
estimate is the one already computed, and the base pose follows the press by about the estimate's
time instead of the debounce plus the estimate. A bounce that never becomes a press, or a capture
that comes out different, only costs the discarded estimate's CPU. Decisions never depend on it:
the session sees every capture exactly as it would without speculation.
"""
from __future__ import annotations

import time
from typing import Callable, Sequence

import numpy as np

from hapticalign.core import Estimate, Press
from hapticalign.errors import EstimationError, InputError


def press_key(p: Press) -> tuple:
    """Everything of a press an estimator may read, as bytes: equal keys, equal estimates."""
    f_ori = p.fingertip_orientation
    return (np.asarray(p.hmd_position, dtype=float).tobytes(), np.asarray(p.fingertip_position, dtype=float).tobytes(),
            np.asarray(p.pen_position, dtype=float).tobytes(), p.pen_orientation.as_quat().tobytes(),
            None if f_ori is None else f_ori.as_quat().tobytes(), int(p.device_time_ns), int(p.host_time_ns))


class EstimateMemo:
    """``estimate_fn`` with one answer kept aside. ``precompute(presses)`` runs it now and keeps the
    result, or the error it raised; the next call with equal presses is answered from it (once).
    Presses are equal when they are the same object (the session's accepted ones) or hold the same
    numbers (the press captured again once debounced).
    Counters: ``precomputed``, ``hits``, ``misses`` (calls that had to run the estimator);
    ``last_ms`` is how long the estimator ran for the last answer given, wherever it ran
    (``last_cpu_ms`` of it on the worker thread's CPU; the rest it waited for the GIL or a core),
    ``last_started_ns`` when it started (host CLOCK_MONOTONIC), and ``last_hit`` whether that
    answer was the precomputed one."""

    def __init__(self, estimate_fn: Callable[[list], Estimate]):
        self._fn = estimate_fn
        self._presses: list | None = None   # what the kept answer was computed on
        self._answer: tuple = (None, None)
        self._answer_ms = self._answer_cpu_ms = 0.0
        self._answer_started_ns = 0
        self.precomputed = self.hits = self.misses = 0
        self.last_ms = self.last_cpu_ms = 0.0
        self.last_started_ns = 0
        self.last_hit = False

    def use(self, estimate_fn: Callable[[list], Estimate]) -> None:
        """Estimate with ``estimate_fn`` from now on: the estimator built for the session that starts."""
        self._fn = estimate_fn

    def precompute(self, presses: Sequence[Press]) -> None:
        presses = list(presses)
        started = time.monotonic_ns()
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            answer = (self._fn(presses), None)
        except (InputError, EstimationError) as exc:
            answer = (None, exc)
        self._answer_ms = (time.perf_counter() - t0) * 1e3
        self._answer_cpu_ms = (time.thread_time() - c0) * 1e3
        self._answer_started_ns = started
        self._presses, self._answer = presses, answer
        self.precomputed += 1

    def _equal(self, presses: list) -> bool:
        kept = self._presses
        return kept is not None and len(kept) == len(presses) and all(
            a is b or press_key(a) == press_key(b) for a, b in zip(kept, presses))

    def holds(self, presses: Sequence[Press]) -> bool:
        """True when the answer kept aside is for presses equal to these."""
        return self._equal(list(presses))

    def __call__(self, presses: Sequence[Press]) -> Estimate:
        presses = list(presses)
        hit = self._equal(presses)
        self._presses = None
        if hit:
            self.hits += 1
            self.last_ms, self.last_cpu_ms = self._answer_ms, self._answer_cpu_ms
            self.last_started_ns, self.last_hit = self._answer_started_ns, True
            estimate, error = self._answer
            if error is not None:
                raise error
            return estimate
        self.misses += 1
        self.last_hit = False
        self.last_started_ns = time.monotonic_ns()
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            return self._fn(presses)
        finally:
            self.last_ms = (time.perf_counter() - t0) * 1e3
            self.last_cpu_ms = (time.thread_time() - c0) * 1e3

    def stats(self) -> dict:
        return {"precomputed": self.precomputed, "hits": self.hits, "misses": self.misses}


class Speculator:
    """Which button-1 edge to estimate ahead of its press, and when (the worker's side of the above).

    ``core`` is the station core (its capturer and session), ``memo`` the session's EstimateMemo,
    ``lock`` the lock the session is read under. Times are host CLOCK_MONOTONIC ns.

    As soon as the edge's capture is ready (the streams have reached the press), or once
    ``wait_ms`` has passed since the edge, on the samples then in: a sample stamped before the
    press that is still in flight (the transport's jitter) would otherwise change the capture
    after it was estimated, and the estimate must run again once it comes; waiting without bound
    for the streams could cost up to a quarter of a hand-tracking period. A capture taken before
    it was ready is taken again once it is, and estimated again only if it came out different.
    Real presses come first, and nothing in the session changes.
    """

    def __init__(self, core, memo: EstimateMemo, lock, wait_ms: float):
        self.core, self.memo, self._lock = core, memo, lock
        self.wait_ns = int(wait_ms * 1e6)
        self.waiting = None    # the edge's PressTrigger awaiting its speculative capture
        self._by = 0           # capture it by then even if samples are still in flight
        self._estimated = None  # the edge last estimated on the samples then in

    def _estimates_on(self, presses) -> bool:
        """Collecting, and one more accepted press would be estimated on (the ``min_presses``-th on)."""
        return self.core.session.state == "collecting" and len(presses) + 1 >= self.core.cfg.session.min_presses

    def edge(self, trigger, now: int) -> None:
        with self._lock:
            due = self._estimates_on(self.core.session.presses)
        self.waiting = trigger if due else None
        self._by = now + self.wait_ns

    def confirmed(self, device_time_ns: int) -> None:
        """The debounced press came: its edge needs no speculative capture any more."""
        if self.waiting is not None and self.waiting.device_time_ns == int(device_time_ns):
            self.waiting = None

    def wait_s(self, timeout_s: float, now: int) -> float:
        """The worker's sleep, shortened to when the waiting edge must be captured at the latest."""
        if self.waiting is not None and self._estimated is not self.waiting:
            return min(timeout_s, max(0.0005, (self._by - now) / 1e9))
        return timeout_s

    def process(self, now: int) -> None:
        trigger = self.waiting
        if trigger is None or self.core.pending:
            return
        ready = self.core.capturer.ready(trigger, now)
        first = self._estimated is not trigger
        if not ready and (not first or now < self._by):
            return   # estimated on what was in, or briefly waiting for samples in flight
        self._estimated = trigger
        if ready:
            self.waiting = None
        with self._lock:
            if not self._estimates_on(self.core.session.presses):
                return
            presses = list(self.core.session.presses)
        result = self.core.capturer.capture(trigger, presses)
        if not result.accepted:
            return
        if not first and self.memo.holds(presses + [result.press]):
            return   # the complete capture is the one already estimated
        self.memo.precompute(presses + [result.press])
