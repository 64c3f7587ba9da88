"""Declared units, types and ranges of estimator parameters, and the one check they all go through.

Every field of an estimator's parameter dataclass is declared with :func:`param`, beside the
field: its default, unit, type and valid range. :func:`check_value` converts and checks one value
against that declaration, whichever way it arrives: a ``--param KEY=VALUE`` string, a value from
``meta.json``'s ``"estimators"`` section (JSON: strict types, no strings for numbers), or a keyword
argument to ``make_estimator`` or the dataclass itself (``__post_init__`` calls
:func:`validate_fields`, so the library is safe too). The ``--help`` listing of parameters
(:func:`describe_parameters`) is written from the same declarations.
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import PccError

__all__ = [
    "ParamSpec",
    "ParameterError",
    "check_params",
    "check_value",
    "describe_parameters",
    "param",
    "param_specs",
    "validate_fields",
]

_SPEC = "pcc_param"
_TRUE = ("1", "true", "yes", "on")
_FALSE = ("0", "false", "no", "off")


class ParameterError(PccError, ValueError):
    """An estimator parameter outside its declared type or range, or an unknown estimator or
    parameter (one line)."""


@dataclass(frozen=True)
class ParamSpec:
    """What one parameter accepts.

    Attributes
    ----------
    kind : type
        ``float``, ``int``, ``bool`` or ``str``.
    unit : str
        Unit shown in messages and ``--help`` ("" for dimensionless).
    low, high : float or None
        Bounds (None: unbounded on that side).
    low_open, high_open : bool
        Whether a bound itself is excluded.
    choices : tuple of str, optional
        The valid values of a ``str`` parameter.
    optional : bool
        None (``none`` on the command line, ``null`` in JSON) is valid too.
    """

    kind: type
    unit: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] | None = None
    optional: bool = False

    def describe(self) -> str:
        """What a valid value is, e.g. ``a finite number >= 0 (deg)``."""
        if self.kind is bool:
            text = "a boolean (0/1/true/false)"
        elif self.kind is str:
            text = "one of " + ", ".join(self.choices or ())
        else:
            text = "an integer" if self.kind is int else "a finite number"
            text += self.range_text()
            if self.unit:
                text += f" ({self.unit})"
        return text + (" or none" if self.optional else "")

    def range_text(self) -> str:
        """`` >= 0``, `` in (0, 1)``, ... ("" when unbounded)."""
        lo, hi = self.low, self.high
        if lo is not None and hi is not None:
            left, right = "(" if self.low_open else "[", ")" if self.high_open else "]"
            return f" in {left}{lo:g}, {hi:g}{right}"
        if lo is not None:
            return f" {'>' if self.low_open else '>='} {lo:g}"
        if hi is not None:
            return f" {'<' if self.high_open else '<='} {hi:g}"
        return ""

    def contains(self, x: float) -> bool:
        """Whether a finite number lies within the bounds."""
        if self.low is not None and (x <= self.low if self.low_open else x < self.low):
            return False
        return self.high is None or not (x >= self.high if self.high_open else x > self.high)


def param(
    default: Any,
    unit: str = "",
    *,
    kind: type | None = None,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    choices: Iterable[str] | None = None,
    optional: bool = False,
) -> Any:
    """A dataclass field with its declared unit, type and range.

    Parameters
    ----------
    default : bool, int, float, str or None
        Default value; its type is the parameter's type unless ``kind`` is given.
    unit : str
        Unit, e.g. ``"deg"``, ``"rad/sqrt(s)"``.
    kind : type, optional
        ``float``, ``int``, ``bool`` or ``str`` (needed when the default is None).
    ge, gt, le, lt : float, optional
        Closed (``ge``, ``le``) or open (``gt``, ``lt``) lower and upper bounds.
    choices : iterable of str, optional
        The valid values of a ``str`` parameter.
    optional : bool
        None is also valid (e.g. "measure it from the calibration window").

    Returns
    -------
    dataclasses.Field
    """
    if kind is None:
        kind = type(default)
    if kind not in (bool, int, float, str):
        raise TypeError(f"parameter type must be bool, int, float or str, got {kind!r}")
    if ge is not None and gt is not None or le is not None and lt is not None:
        raise TypeError("give one lower and one upper bound at most")
    spec = ParamSpec(
        kind,
        unit,
        low=gt if gt is not None else ge,
        high=lt if lt is not None else le,
        low_open=gt is not None,
        high_open=lt is not None,
        choices=tuple(choices) if choices is not None else None,
        optional=optional,
    )
    if default is not None or not optional:
        # A default outside its own range is a declaration bug: fail at import, not at use.
        check_value(spec, "default", default, "param()")
    return dataclasses.field(default=default, metadata={_SPEC: spec})


def param_specs(cls: Any) -> dict[str, ParamSpec]:
    """Declared parameters of a parameter dataclass (class or instance), in field order."""
    out = {}
    for f in dataclasses.fields(cls):
        if _SPEC not in f.metadata:
            raise TypeError(f"{type(cls).__name__}.{f.name}: declare it with param()")
        out[f.name] = f.metadata[_SPEC]
    return out


def _shown(value: Any, strict: bool) -> str:
    """The value as the user wrote it: JSON in meta.json, else as typed or repr."""
    if strict:
        try:
            return json.dumps(value, allow_nan=True)
        except (TypeError, ValueError):
            return repr(value)
    return value if isinstance(value, str) else repr(value)


def check_value(spec: ParamSpec, key: str, value: Any, where: str, strict: bool = False) -> Any:
    """One parameter value, converted to its declared type and checked against its range.

    Parameters
    ----------
    spec : ParamSpec
    key : str
        Parameter name (for the message).
    value : Any
        The value: a string is parsed (``--param``, keyword arguments) unless ``strict``.
    where : str
        What the message names first (source and estimator), e.g. ``"closed-form"``.
    strict : bool
        JSON values (meta.json): a string where a number or boolean belongs is refused.

    Returns
    -------
    bool, int, float, str or None

    Raises
    ------
    ParameterError
        ``{where}: {key}={value}: must be {what is valid}``.
    """

    raw = value

    def bad() -> ParameterError:
        return ParameterError(f"{where}: {key}={_shown(raw, strict)}: must be {spec.describe()}")

    text = value.strip() if isinstance(value, str) else None
    if value is None:
        if spec.optional:
            return None
        raise bad()
    if spec.optional and text is not None and not strict and text.lower() in ("none", "null"):
        return None  # the command line's spelling of None ("none" is also a robust choice)
    if spec.kind is str:
        if text is None or text not in (spec.choices or ()):
            raise bad()
        return text
    if spec.kind is bool:
        if text is not None and not strict:
            if text.lower() in _TRUE + _FALSE:
                return text.lower() in _TRUE
            raise bad()
        if isinstance(value, numbers.Integral | np.bool_) and value in (0, 1):
            return bool(value)
        raise bad()
    if text is not None:
        if strict:
            raise bad()
        try:
            value = float(text) if spec.kind is float or not _is_int_text(text) else int(text)
        except ValueError:
            raise bad() from None
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise bad()
    x = float(value)
    if not math.isfinite(x) or not spec.contains(x):
        raise bad()
    if spec.kind is int:
        if x != int(x):
            raise bad()
        return int(value)
    return x


def _is_int_text(text: str) -> bool:
    try:
        int(text)
    except ValueError:
        return False
    return True


def check_params(
    cls: Any, values: Mapping[str, Any], where: str, strict: bool = False
) -> dict[str, Any]:
    """Every value of a parameter dict, converted and checked (:func:`check_value`).

    Parameters
    ----------
    cls : type
        The parameter dataclass.
    values : mapping of str to Any
    where : str
        What the message names first: the source and the estimator.
    strict : bool
        JSON values (see :func:`check_value`).

    Raises
    ------
    ParameterError
        For a value outside its declaration, or a key the class does not have (the message
        lists the valid ones).
    """
    specs = param_specs(cls)
    out = {}
    for key, value in values.items():
        if key not in specs:
            raise ParameterError(f"{where}: no parameter {key!r} (valid: {', '.join(specs)})")
        out[key] = check_value(specs[key], key, value, where, strict)
    return out


def validate_fields(obj: Any) -> None:
    """Check and convert every field of a frozen parameter dataclass (its ``__post_init__``)."""
    where = type(obj).__name__
    for key, spec in param_specs(obj).items():
        value = check_value(spec, key, getattr(obj, key), where)
        object.__setattr__(obj, key, value)


def describe_parameters(classes: Mapping[str, Any], width: int = 96) -> list[str]:
    """``--help`` lines: each parameter with its default, range and unit, grouped by the
    estimators that share it.

    Parameters
    ----------
    classes : mapping of str to type
        Estimator name -> parameter dataclass.
    width : int
        Lines are wrapped between entries (never inside one) to this width.

    Returns
    -------
    list of str
        Per group ``"  names: key=default (range unit), ..."``, continued on lines indented
        by six spaces.
    """
    # An entry is a key with its default and range: one key may differ between estimators
    # (torsion_deg), and each version is listed with the estimators that have it.
    owners: dict[str, list[str]] = {}
    for name, cls in classes.items():
        if cls is type(None):
            continue
        for key, spec in param_specs(cls).items():
            entry = f"{key}={_default_text(getattr(cls, key))} ({_short(spec)})"
            owners.setdefault(entry, []).append(name)
    groups: dict[tuple[str, ...], list[str]] = {}
    for entry, names in owners.items():
        groups.setdefault(tuple(names), []).append(entry)
    lines = []
    for names, items in sorted(groups.items(), key=lambda g: -len(g[0])):
        label = "all" if len(names) == len(classes) else ", ".join(names)
        line = f"  {label}:"
        for k, item in enumerate(items):
            piece = f" {item}" + ("," if k < len(items) - 1 else "")
            if len(line) + len(piece) > width and line.strip():
                lines.append(line)
                line = "     "
            line += piece
        lines.append(line)
    return lines


def _default_text(value: Any) -> str:
    if value is None:
        return "none"
    if isinstance(value, bool):
        return str(int(value))
    return f"{value:g}" if isinstance(value, int | float) else str(value)


def _short(spec: ParamSpec) -> str:
    """``int >= 1``, ``> 0 deg``, ``in (0, 1)``: the range in a help line."""
    if spec.kind is bool:
        return "boolean"
    if spec.kind is str:
        return "one of " + "|".join(spec.choices or ())
    text = ("int" if spec.kind is int else "") + spec.range_text()
    text = (text.strip() or "any number") + (f" {spec.unit}" if spec.unit else "")
    return text + (", or none" if spec.optional else "")
