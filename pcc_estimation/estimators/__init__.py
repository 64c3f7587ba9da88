"""Estimators behind one interface (:class:`~pcc_estimation.estimators.base.Estimator`).

``make_estimator(name, **params)`` builds one by its CLI name; :data:`ESTIMATORS` lists them.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from .base import Estimate, Estimator, Frame, estimate_columns, frames_of
from .ekf import EKFEstimator
from .graph import GraphEstimator, SmootherEstimator
from .static import BaselineEstimator, ClosedFormEstimator, ReferenceEstimator

__all__ = [
    "ESTIMATORS",
    "Estimate",
    "Estimator",
    "Frame",
    "estimate_columns",
    "frames_of",
    "make_estimator",
    "parse_params",
]

#: CLI name -> estimator class, in the order ``pcc compare`` reports them.
ESTIMATORS: dict[str, type[Estimator]] = {
    cls.name: cls
    for cls in (
        BaselineEstimator,
        ReferenceEstimator,
        ClosedFormEstimator,
        GraphEstimator,
        SmootherEstimator,
        EKFEstimator,
    )
}


def parse_params(name: str, values: dict[str, Any]) -> Any:
    """Build estimator ``name``'s parameter dataclass from a dict (e.g. ``meta.json`` or CLI).

    Values given as strings are converted to the field's type. Unknown keys raise ValueError
    naming the key and the valid ones.
    """
    cls = ESTIMATORS[name].Params
    if cls is type(None):
        if values:
            raise ValueError(f"estimator {name} takes no parameters, got {sorted(values)}")
        return None
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in values.items():
        if key not in fields:
            raise ValueError(f"{name} has no parameter {key!r} (valid: {', '.join(fields)})")
        default = getattr(cls(), key)
        if isinstance(value, str) and isinstance(default, bool):
            low = value.strip().lower()
            if low not in ("1", "0", "true", "false", "yes", "no", "on", "off"):
                raise ValueError(f"{name} parameter {key}: not a boolean: {value!r}")
            value = low in ("1", "true", "yes", "on")
        elif isinstance(value, str) and not isinstance(default, str):
            try:
                value = type(default)(float(value)) if default is not None else float(value)
            except ValueError:
                raise ValueError(f"{name} parameter {key}: not a number: {value!r}") from None
        kwargs[key] = value
    return cls(**kwargs)


def make_estimator(name: str, **params: Any) -> Estimator:
    """An estimator by CLI name (``baseline``, ``reference``, ``closed-form``, ...)."""
    if name not in ESTIMATORS:
        raise ValueError(f"unknown estimator {name!r} (choose from {', '.join(ESTIMATORS)})")
    return ESTIMATORS[name](parse_params(name, params))
