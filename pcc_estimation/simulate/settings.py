"""Declaring a setting once: :func:`setting` puts a field's default, unit, type, description,
valid range and command-line option in one place (used by
:class:`~pcc_estimation.simulate.scenario.Scenario`).

The range drives the checks (:func:`check_range`), the option drives ``pcc simulate``'s argparse
options (:mod:`~pcc_estimation.simulate.options`), and the descriptions are the class
docstring's ``Attributes`` (:func:`write_attributes_doc`).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field, fields
from typing import Any

from ..errors import PccError

__all__ = [
    "EFFECTS_GROUP",
    "SCENARIO_GROUP",
    "ScenarioError",
    "SettingSpec",
    "check_range",
    "flag",
    "setting",
    "specs_of",
    "write_attributes_doc",
]

#: Option groups of ``pcc simulate --help``.
SCENARIO_GROUP = "scenario"
EFFECTS_GROUP = "real-world effects (beyond PCC)"

_SPEC = "pcc_setting"


class ScenarioError(PccError, ValueError):
    """A scenario option out of its range, or options that contradict each other (one line)."""


@dataclass(frozen=True)
class SettingSpec:
    """The declaration of one :class:`Scenario` field (see :func:`setting`).

    Attributes
    ----------
    kind : str
        Its type as the docstring names it (``float``, ``tuple of float, optional``, ...).
    doc : str
        Its description (the class docstring's ``Attributes``).
    unit : str
        Unit of its command-line option's range message ("" for none).
    check : {">", ">=", "finite"} or None
        The plain range ``__post_init__`` checks (a finite real number, > 0, >= 0 or any);
        None: checked (if at all) by the tail of ``__post_init__``.
    cli : dict or None
        ``flag`` (the option string) and the other ``add_argument`` keywords of its option
        (made by :func:`flag`); None: no option, or one that is not one field
        (:mod:`~pcc_estimation.simulate.options`).
    group : str
        The ``--help`` group of the option.
    """

    kind: str
    doc: str
    unit: str = ""
    check: str | None = None
    cli: dict[str, Any] | None = None
    group: str = SCENARIO_GROUP


def flag(name: str, help: str, metavar: Any = None, **kwargs: Any) -> dict[str, Any]:
    """The command-line option of a setting: its flag, help text, metavar and other keywords.

    Parameters
    ----------
    name : str
        The option string, e.g. ``"--rate"``.
    help : str
        Its ``--help`` text.
    metavar : str or tuple, optional
    **kwargs
        Further ``add_argument`` keywords (``type``, ``nargs``, ``choices``, ``action``, ``dest``,
        ``const``); without ``type`` (and ``action``, ``choices``) it is made from the setting's
        range and unit.

    Returns
    -------
    dict
    """
    out: dict[str, Any] = {"flag": name, "help": help, **kwargs}
    if metavar is not None:
        out["metavar"] = metavar
    return out


def setting(
    default: Any,
    unit: str = "",
    *,
    kind: str,
    doc: str,
    check: str | None = None,
    cli: dict[str, Any] | None = None,
    group: str = SCENARIO_GROUP,
) -> Any:
    """A :class:`Scenario` field with its declaration (:class:`SettingSpec`).

    Parameters
    ----------
    default : object
        The field's default (immutable: the dataclass is frozen).
    unit, kind, doc, check, cli, group
        See :class:`SettingSpec`.

    Returns
    -------
    dataclasses.Field
    """
    spec = SettingSpec(kind=kind, doc=doc, unit=unit, check=check, cli=cli, group=group)
    return field(default=default, metadata={_SPEC: spec})


def specs_of(cls: type) -> dict[str, SettingSpec]:
    """Every field's declaration of a dataclass declared with :func:`setting`, in field order.

    Parameters
    ----------
    cls : type

    Returns
    -------
    dict of str to SettingSpec
    """
    return {f.name: f.metadata[_SPEC] for f in fields(cls)}


def check_range(key: str, v: Any, check: str) -> None:
    # Every number of a scenario must be finite: an infinite rate or duration would make a
    # simulation that never ends, not an error.
    ok = not isinstance(v, bool) and isinstance(v, numbers.Real) and math.isfinite(v)
    if ok and check != "finite":
        ok = v > 0 if check == ">" else v >= 0
    if not ok:
        what = f" {check} 0" if check != "finite" else ""
        raise ScenarioError(f"{key} must be a finite number{what}, got {v!r}")


def write_attributes_doc(cls: type, intro: str) -> None:
    """Give a declared dataclass its docstring: ``intro``, then one numpydoc attribute per field.

    Parameters
    ----------
    cls : type
    intro : str
        Summary and description, indented as in a class body after the first line.
    """
    lines = [intro, "", "    Attributes", "    ----------"]
    for key, spec in specs_of(cls).items():
        lines.append(f"    {key} : {spec.kind}")
        lines += [f"        {line}" for line in spec.doc.split("\n")]
    cls.__doc__ = "\n".join(lines) + "\n    "
