"""The estimator interface, the method registry and the input checks every method shares."""
from __future__ import annotations

import abc
import importlib
import importlib.util
from typing import Callable, Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from hapticalign.core import ABSURD_DEVICE_M, ABSURD_WORLD_M, MIN_PRESSES, Estimate, Press, check_presses
from hapticalign.errors import ConfigError, InputError


class Estimator(abc.ABC):
    """Turns the presses of one session into an ``Estimate`` of T_W_D (internal {W}, metres)."""

    #: the registry name this estimator reports in ``Estimate.method``
    name: str = ""

    @abc.abstractmethod
    def estimate(self, presses: Sequence[Press]) -> Estimate:
        """Estimate T_W_D; raise InputError (names press and field) or EstimationError."""


_REGISTRY: dict[str, Callable[..., Estimator]] = {}


def register(name: str, factory: Callable[..., Estimator]) -> None:
    """Make ``get_estimator(name, **options)`` call ``factory(**options)``. Re-registering replaces."""
    if not name or not isinstance(name, str):
        raise ConfigError(f"estimator name must be a non-empty string, got {name!r}")
    if not callable(factory):
        raise ConfigError(f"estimator {name!r}: factory {factory!r} is not callable")
    _REGISTRY[name] = factory


def _discover(name: str) -> None:
    # A method in its own package (e.g. hapticalign.models.network) registers itself on import.
    if not name.isidentifier():
        return
    module = f"hapticalign.models.{name}"
    try:
        found = importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        found = False
    if found:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise ConfigError(f"estimation method {name!r} cannot be loaded: {exc}") from None


def available_methods() -> list[str]:
    """Names that ``get_estimator`` accepts now (registered so far), sorted."""
    return sorted(_REGISTRY)


def get_estimator(name: str, **options) -> Estimator:
    """Build the estimator registered as ``name`` with its options; ConfigError if unknown or bad options."""
    if name not in _REGISTRY:
        _discover(name)
    factory = _REGISTRY.get(name)
    if factory is None:
        raise ConfigError(f"unknown estimation method {name!r}; available: {', '.join(available_methods())}")
    try:
        return factory(**options)
    except TypeError as exc:
        raise ConfigError(f"method {name!r}: bad options {sorted(options)}: {exc}") from None


def validate_presses(presses: Sequence[Press], *, need_fingertip_orientation: bool = False) -> None:
    """Raise InputError naming the press and field unless every press is usable.

    Beyond ``core.check_presses`` (count, finite positions) this checks the types, the absurd
    magnitudes (world and device limits of ``hapticalign.core``) and, when asked, that every press
    carries a fingertip orientation.
    """
    if presses is None:
        raise InputError("no presses given")
    presses = list(presses)
    for i, p in enumerate(presses):
        if not isinstance(p, Press):
            raise InputError(f"press {i + 1}: expected a Press, got {type(p).__name__}")
    check_presses(presses, MIN_PRESSES)
    for i, p in enumerate(presses):
        for name, limit in (("hmd_position", ABSURD_WORLD_M), ("fingertip_position", ABSURD_WORLD_M), ("pen_position", ABSURD_DEVICE_M)):
            v = np.asarray(getattr(p, name), dtype=float)
            if float(np.linalg.norm(v)) > limit:
                raise InputError(
                    f"press {i + 1}.{name}: {np.linalg.norm(v):.3g} m from the origin is absurd (limit {limit} m); "
                    "millimetres given as metres?"
                )
        for name in ("pen_orientation", "fingertip_orientation"):
            r = getattr(p, name)
            if r is None:
                if name == "fingertip_orientation" and need_fingertip_orientation:
                    raise InputError(f"press {i + 1}.fingertip_orientation: missing (this method needs the fingertip's rotation)")
                continue
            if not isinstance(r, Rotation) or not r.single:
                raise InputError(f"press {i + 1}.{name}: expected one rotation, got {type(r).__name__}")
