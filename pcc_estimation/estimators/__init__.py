"""Estimators behind one interface (:class:`~pcc_estimation.estimators.base.Estimator`).

``make_estimator(name, **params)`` builds one by its CLI name; :data:`ESTIMATORS` lists them.
Every parameter is declared with its unit, type and range beside its field (:mod:`.params`) and
checked however it arrives.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from .base import Estimate, Estimator, Frame, estimate_columns, frames_of
from .ekf import EKFEstimator
from .graph import GraphEstimator, SmootherEstimator
from .params import ParameterError, check_params, describe_parameters, param_specs
from .static import BaselineEstimator, ClosedFormEstimator, ReferenceEstimator

__all__ = [
    "ESTIMATORS",
    "Estimate",
    "Estimator",
    "Frame",
    "estimate_columns",
    "frames_of",
    "ParameterError",
    "check_estimator_params",
    "make_estimator",
    "parameter_help",
    "parameter_names",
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


def check_estimator_params(
    name: str, values: Mapping[str, Any], where: str | None = None, strict: bool = False
) -> dict[str, Any]:
    """Estimator ``name``'s parameter values, converted and checked against their declared
    type and range (:mod:`.params`); strings are parsed unless ``strict`` (JSON values).

    Parameters
    ----------
    name : str
        Estimator name (a key of :data:`ESTIMATORS`).
    values : mapping of str to Any
    where : str, optional
        What messages name first (the source and the estimator); default ``name``.
    strict : bool
        Values from JSON: a string where a number or boolean belongs is an error.

    Returns
    -------
    dict
        The converted values.

    Raises
    ------
    ParameterError
        One line naming the key, the value and the valid range and unit (or, for an unknown
        key, the valid keys).
    """
    cls = ESTIMATORS[name].Params
    where = name if where is None else where
    if cls is type(None):
        if values:
            raise ParameterError(f"{where}: {name} takes no parameters, got {sorted(values)}")
        return {}
    return check_params(cls, values, where, strict)


def parse_params(
    name: str, values: Mapping[str, Any], where: str | None = None, strict: bool = False
) -> Any:
    """Estimator ``name``'s parameter dataclass from a dict (see :func:`check_estimator_params`)."""
    cls = ESTIMATORS[name].Params
    checked = check_estimator_params(name, values, where, strict)
    return None if cls is type(None) else cls(**checked)


def parameter_names(name: str) -> list[str]:
    """The parameters estimator ``name`` takes."""
    cls = ESTIMATORS[name].Params
    return [] if cls is type(None) else list(param_specs(cls))


def make_estimator(name: str, **params: Any) -> Estimator:
    """An estimator by CLI name (``baseline``, ``reference``, ``closed-form``, ...).

    Parameters
    ----------
    name : str
    **params
        Parameters of its dataclass (strings are parsed), checked against their declared ranges.

    Raises
    ------
    ValueError
        For an unknown name; :class:`ParameterError` for a bad parameter.
    """
    if name not in ESTIMATORS:
        raise ParameterError(f"unknown estimator {name!r} (choose from {', '.join(ESTIMATORS)})")
    return ESTIMATORS[name](parse_params(name, params))


def parameter_help() -> list[str]:
    """``--help`` lines listing every estimator's parameters with default, range and unit."""
    return describe_parameters({n: cls.Params for n, cls in ESTIMATORS.items()})
