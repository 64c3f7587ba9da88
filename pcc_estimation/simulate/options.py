"""The command-line options of ``pcc simulate``: a preset, then overrides of its fields.

Every option that sets one :class:`~pcc_estimation.simulate.scenario.Scenario` field is made
from that field's declaration (flag, help, metavar, range and unit:
:func:`~pcc_estimation.simulate.scenario.setting`), and :func:`scenario_from_args` reads it back
the same way. The few options that are not one field are written here: the preset
(``--scenario``), the robot's size (``--segments``, ``--length``), per-segment values given once
or per segment (``--imu-s``, ``--board-twist``) and the scripted jumps (``--jump``,
``--no-jumps``).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from ..argtypes import finite_float, int_at_least, nonneg_float, number, positive_float
from .presets import DEFAULT_PRESET, SCENARIOS
from .scenario import (
    EFFECTS_GROUP,
    SCENARIO_GROUP,
    DriftJump,
    Scenario,
    ScenarioError,
    SettingSpec,
    setting_specs,
)

__all__ = [
    "add_scenario_arguments",
    "from_mocap_settings",
    "resize_scenario",
    "scenario_from_args",
]

# A setting's range as an argparse type, by its declared check.
_TYPES: dict[str, Callable[[str], Callable[[str], float]]] = {
    ">": positive_float,
    ">=": nonneg_float,
    "finite": finite_float,
}

Group = Any  # an argparse argument group


def _add_scenario(g: Group) -> None:
    g.add_argument(
        "--scenario",
        metavar="NAME",
        choices=sorted(SCENARIOS),
        default=None,
        help=f"preset used as the base, one of {', '.join(sorted(SCENARIOS))} "
        f"(default: {DEFAULT_PRESET}); the options below override it",
    )


def _add_segments(g: Group) -> None:
    g.add_argument(
        "--segments",
        type=int_at_least(1),
        metavar="N",
        default=None,
        help="number of segments and IMUs; per-segment preset values that no longer fit are "
        "reset to their defaults and preset jumps on missing IMUs are dropped"
        + _preset_default(SCENARIOS[DEFAULT_PRESET].n_segments),
    )


def _add_length(g: Group) -> None:
    g.add_argument(
        "--length",
        type=positive_float("m"),
        metavar="M",
        default=None,
        help="total length, m, split equally",
    )


def _add_imu_s(g: Group) -> None:
    g.add_argument(
        "--imu-s",
        type=number(gt=0, le=1),
        nargs="+",
        metavar="FRACTION",
        default=None,
        help="IMU arc fraction in (0, 1]: one value for all segments or one per segment",
    )


def _add_jump(g: Group) -> None:
    g.add_argument(
        "--jump",
        type=finite_float(),
        nargs=3,
        action="append",
        metavar=("S", "IMU", "DEG"),
        default=None,
        help="drift jump of DEG deg on IMU (1-based) at time S, s; repeatable; replaces the "
        "preset's scripted jumps",
    )


def _add_no_jumps(g: Group) -> None:
    g.add_argument(
        "--no-jumps",
        action="store_true",
        default=None,
        help="drop the preset's scripted jumps",
    )


def _add_board_twist(g: Group) -> None:
    g.add_argument(
        "--board-twist",
        type=finite_float("deg"),
        nargs="+",
        metavar="DEG",
        default=None,
        help="undeclared board twist of each IMU about the backbone, deg (one value per IMU)",
    )


# The options that are not one field, by flag.
_SPECIAL: dict[str, Callable[[Group], None]] = {
    "--scenario": _add_scenario,
    "--segments": _add_segments,
    "--length": _add_length,
    "--imu-s": _add_imu_s,
    "--jump": _add_jump,
    "--no-jumps": _add_no_jumps,
    "--board-twist": _add_board_twist,
}

# Options in the order they are added (the order of --help and of its usage line): flags of
# _SPECIAL, field names otherwise. --seed comes last, after the effects group, as it always has.
_ORDER: tuple[str, ...] = (
    "--scenario",
    "name",
    "--segments",
    "--length",
    "rate_hz",
    "duration",
    "straight_until",
    "motion",
    "hold",
    "transition",
    "max_bend_deg",
    "motion_bandwidth_hz",
    "base_orientation_wxyz",
    "--imu-s",
    "drift_rate_deg_per_min",
    "drift_walk_deg_per_sqrt_min",
    "--jump",
    "--no-jumps",
    "random_jumps",
    "jump_deg",
    "noise_deg",
    "raw",
    "mocap",
    "mocap_occlusion",
    "tendons",
    "tendon_routing",
    "tendon_angles_deg",
    "tendon_radius",
    "tendon_noise",
    "length_sensors",
    "--board-twist",
    "board_twist_max_deg",
    "torsion_deg",
    "heading_disturbance_deg",
    "imu_skew",
    "calibration_bend_planes_deg",
    "bend_duration",
    "bend_amplitude_deg",
    "shortening_per_rad",
    "tendon_stretch_per_rad",
    "extension_range",
    "encoder_gain_range",
    "encoder_offset",
    "mocap_until",
    "seed",
)
# The --help group of each option that is not one field (fields declare theirs).
_SPECIAL_GROUP = {"--board-twist": EFFECTS_GROUP}


def _dest(cli: dict[str, Any]) -> str:
    """The attribute of the parsed namespace (argparse's own rule)."""
    return cli.get("dest") or cli["flag"].lstrip("-").replace("-", "_")


def _preset_default(value: Any) -> str:
    """`` (default: ...)`` of an override: the base preset's value (None: nothing to say)."""
    if value is None:
        return ""
    if isinstance(value, (tuple, list)):
        shown = " ".join(f"{v:g}" if isinstance(v, float) else str(v) for v in value) or "none"
    else:
        shown = f"{value:g}" if isinstance(value, float) else str(value)
    return f" (default: the preset's; {DEFAULT_PRESET}: {shown})"


def _add_setting(group: Group, spec: SettingSpec, key: str) -> None:
    """The option of one field, from its declaration; default None (keep the preset's, which
    its help shows for the default preset)."""
    assert spec.cli is not None
    kwargs = dict(spec.cli)
    flag = kwargs.pop("flag")
    if "action" not in kwargs and "default" not in kwargs["help"]:
        kwargs["help"] += _preset_default(getattr(SCENARIOS[DEFAULT_PRESET], key))
    kind = kwargs.get("type")
    if kind is None and "action" not in kwargs and "choices" not in kwargs:
        kind = spec.check
    if isinstance(kind, str):
        kwargs["type"] = _TYPES[kind](spec.unit)
    group.add_argument(flag, default=None, **kwargs)


def _check_order() -> None:
    """Every field with an option, and every special option, is in the order once (checked at
    import, so a new setting cannot be left out of ``pcc simulate``)."""
    wanted = {key for key, s in setting_specs().items() if s.cli is not None} | set(_SPECIAL)
    if sorted(_ORDER) != sorted(wanted):
        raise AssertionError(f"simulate options out of step with Scenario: {sorted(_ORDER)}")


_check_order()


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``pcc simulate`` options: a preset, then overrides of its fields.

    Every override defaults to None, so only options the user gives change the preset.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    """
    specs = setting_specs()
    groups = {title: parser.add_argument_group(title) for title in (SCENARIO_GROUP, EFFECTS_GROUP)}
    for key in _ORDER:
        if key in _SPECIAL:
            _SPECIAL[key](groups[_SPECIAL_GROUP.get(key, SCENARIO_GROUP)])
        else:
            _add_setting(groups[specs[key].group], specs[key], key)


def _resize(base: Scenario, n: int) -> dict[str, Any]:
    """Changes to fit a preset to ``n`` segments: per-segment values that no longer fit reset to
    their defaults, jumps on missing IMUs dropped, equal lengths of the same total."""
    changes: dict[str, Any] = {"n_segments": n}
    if base.lengths is not None:
        changes["lengths"] = (sum(base.lengths) / n,) * n
    for key in ("imu_s", "imu_mount_wxyz", "poses"):
        value = getattr(base, key)
        if value is not None and (len(value) != n if key != "poses" else len(value[0]) != 2 * n):
            changes[key] = None
    changes["jumps"] = tuple(j for j in base.jumps if j.imu <= n)
    if base.board_twist_deg is not None:
        changes["board_twist_deg"] = None
    return changes


def resize_scenario(base: Scenario, n: int) -> Scenario:
    """``base`` fitted to ``n`` segments as ``pcc simulate --segments n`` fits it.

    Parameters
    ----------
    base : Scenario
        A preset (or any scenario).
    n : int
        Segments and IMUs.

    Returns
    -------
    Scenario
        Per-segment values that no longer fit reset, jumps on missing IMUs dropped, the total
        length split equally; ``base`` itself when it already has ``n`` segments.
    """
    return base if n == base.n_segments else replace(base, **_resize(base, n))


def _jumps(given: list[list[float]]) -> tuple[DriftJump, ...]:
    jumps = []
    for t, imu, deg in given:
        if imu != int(imu):
            raise ScenarioError(f"--jump {t:g} {imu:g} {deg:g}: IMU must be an integer index")
        jumps.append(DriftJump(t=float(t), imu=int(imu), angle_deg=float(deg)))
    return tuple(jumps)


def _special_changes(args: argparse.Namespace, base: Scenario) -> dict[str, Any]:
    """The fields set by the options that are not one field (see :data:`_SPECIAL`)."""

    def get(name: str) -> Any:
        return getattr(args, name, None)

    n = base.n_segments if get("segments") is None else get("segments")
    changes = _resize(base, n) if n != base.n_segments else {}
    if get("length") is not None:
        changes["lengths"] = (get("length") / n,) * n
    if get("imu_s") is not None:
        s = tuple(get("imu_s"))
        if len(s) == 1:
            s = s * n
        if len(s) != n:
            raise ScenarioError(f"--imu-s needs 1 or {n} values, got {len(s)}")
        changes["imu_s"] = s
    if get("board_twist") is not None:
        if len(get("board_twist")) != n:
            raise ScenarioError(f"--board-twist needs {n} values (one per IMU)")
        changes["board_twist_deg"] = tuple(get("board_twist"))
    if get("no_jumps"):
        changes["jumps"] = ()
    if get("jump") is not None:
        changes["jumps"] = _jumps(get("jump"))
    return changes


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """Build the scenario of parsed ``pcc simulate`` options (see :func:`add_scenario_arguments`).

    Parameters
    ----------
    args : argparse.Namespace

    Returns
    -------
    Scenario
        The preset (``--scenario``, default ``seed-static``) with the given options replaced.

    Raises
    ------
    ScenarioError
        For inconsistent options (e.g. a jump on an IMU that does not exist).
    """
    base = SCENARIOS[getattr(args, "scenario", None) or DEFAULT_PRESET]
    changes: dict[str, Any] = {}
    for key, spec in setting_specs().items():
        if spec.cli is not None and key not in _SPECIAL:
            value = getattr(args, _dest(spec.cli), None)
            if value is not None:
                changes[key] = tuple(value) if isinstance(value, list) else value
    changes.update(_special_changes(args, base))
    return replace(base, **changes)


# The options that are not one field but apply to IMUs made from motion capture (the field
# they set is one of from_mocap.FROM_MOCAP_SETTINGS).
_FROM_MOCAP_SPECIAL = ("--imu-s", "--jump", "--no-jumps", "--board-twist")


def from_mocap_settings(args: argparse.Namespace, n: int) -> Scenario:
    """The sensor settings of ``pcc simulate --from-mocap`` for an ``n``-segment recording.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed ``pcc simulate`` options.
    n : int
        Segments (and IMUs) of the recording.

    Returns
    -------
    Scenario
        ``Scenario()``'s sensor settings with the options given; its geometry, motion and
        window are placeholders the recording replaces
        (:func:`~pcc_estimation.simulate.from_mocap.imus_from_mocap`).

    Raises
    ------
    ScenarioError
        For an option that does not apply (the motion, geometry and rate are the recording's),
        naming it.
    """
    from .from_mocap import FROM_MOCAP_SETTINGS

    specs = setting_specs()
    allowed = set(FROM_MOCAP_SETTINGS) | set(_FROM_MOCAP_SPECIAL) | {"straight_until"}
    for key in _ORDER:
        if key in _SPECIAL:
            given, shown = getattr(args, key.lstrip("-").replace("-", "_"), None), key
        else:
            spec = specs[key]
            assert spec.cli is not None
            given, shown = getattr(args, _dest(spec.cli), None), spec.cli["flag"]
        if given is not None and key not in allowed:
            raise ScenarioError(
                f"{shown} does not apply with --from-mocap (the recording has the motion, "
                "geometry and rate)"
            )
    base = Scenario(n_segments=n, straight_until=0.0)
    changes: dict[str, Any] = {}
    for key in FROM_MOCAP_SETTINGS:
        spec = specs[key]
        if spec.cli is not None:
            value = getattr(args, _dest(spec.cli), None)
            if value is not None:
                changes[key] = tuple(value) if isinstance(value, list) else value
    changes.update(_special_changes(args, base))
    return replace(base, **changes)
