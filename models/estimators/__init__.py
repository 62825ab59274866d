"""Estimators of T_W_D (device base in the world) from one session's presses, behind one interface.

    from hapticalign.models.estimators import get_estimator
    est = get_estimator("geometric").estimate(presses)   # -> hapticalign.core.Estimate

Every estimator raises ``InputError`` for unusable input (the message names the press and field)
and ``EstimationError`` when valid input does not determine a pose. Methods are registered by
name (``register``); a method living in another part registers itself when its package is
imported, and ``get_estimator`` imports ``hapticalign.models.<name>`` on first use of an unknown
name, so ``get_estimator("network", model=PATH)`` works without this package knowing about it.
"""
from hapticalign.models.estimators.base import (
    Estimator,
    available_methods,
    get_estimator,
    register,
    validate_presses,
)
from hapticalign.models.estimators.noise import FingertipNoiseModel
from hapticalign.models.estimators.fisher import fisher_bound
from hapticalign.models.estimators.deterministic import DeterministicEstimator
from hapticalign.models.estimators.geometric import GeometricEstimator

register("deterministic", DeterministicEstimator)
register("geometric", GeometricEstimator)

# The methods that take ``tracker=`` (a named tracker model, noise.TRACKER_MODELS): the ones that
# model the fingertip's error. The network's σ comes from its card instead.
TRACKER_METHODS = ("deterministic", "geometric")

__all__ = [
    "Estimator",
    "DeterministicEstimator",
    "GeometricEstimator",
    "FingertipNoiseModel",
    "TRACKER_METHODS",
    "available_methods",
    "fisher_bound",
    "get_estimator",
    "register",
    "validate_presses",
]
