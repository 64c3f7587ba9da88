"""Every parameter is checked against its declared range, however it arrives (issue 12, sec. 4).

Estimator parameters through ``make_estimator``, the dataclasses, ``--param`` and ``meta.json``;
``pcc compare --param`` routing; every numeric option of every ``pcc`` verb; the Scenario.
Bad values are swept from each parameter's own declaration, so a parameter added later is
swept too; the issue's examples are checked against the literal messages.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace

import pandas as pd
import pytest

from pcc_estimation.cli import build_parser, main
from pcc_estimation.estimators import ESTIMATORS, ParameterError, make_estimator
from pcc_estimation.estimators.ekf import EKFParams
from pcc_estimation.estimators.params import ParamSpec, param_specs
from pcc_estimation.estimators.static import ReferenceParams
from pcc_estimation.recording import read_recording
from pcc_estimation.simulate import SCENARIOS, Scenario


def _declared() -> list[tuple[str, str, ParamSpec]]:
    return [
        (name, key, spec)
        for name, cls in ESTIMATORS.items()
        for key, spec in param_specs(cls.Params).items()
    ]


DECLARED = _declared()


def _bad_values(spec: ParamSpec) -> list[object]:
    """Values outside a declaration: below, above, NaN, infinite and of the wrong type."""
    if spec.kind is bool:
        return [2, -1, 0.5, "maybe", [1], math.nan]
    if spec.kind is str:
        return ["no-such-choice", 1.0, [spec.choices[0]]]
    out: list[object] = [math.nan, math.inf, "abc", [1.0], True]
    if spec.low is not None:
        out.append(spec.low if spec.low_open else spec.low - 1.0)
    if spec.high is not None:
        out.append(spec.high if spec.high_open else spec.high + 1.0)
    if spec.kind is int:
        out.append(2.5)
    if not spec.optional:
        out.append(None)
    return out


def _good_values(spec: ParamSpec) -> list[object]:
    """Values inside a declaration, closed bounds included (and their strings)."""
    if spec.kind is bool:
        return [True, False, 0, 1, "true", "False", "0", "1"]
    if spec.kind is str:
        return list(spec.choices or ())
    out: list[object] = []
    for bound, is_open in ((spec.low, spec.low_open), (spec.high, spec.high_open)):
        if bound is not None and not is_open:
            out += [bound, str(bound)]
    lo = spec.low if spec.low is not None else 0.0
    hi = spec.high if spec.high is not None else lo + 10.0
    mid = int((lo + hi) / 2) + 1 if spec.kind is int else (lo + hi) / 2
    out += [mid, str(mid)]
    if spec.optional:
        out += [None, "none"]
    return out


def _one_line(text: str) -> str:
    text = text.strip()
    assert text and "\n" not in text and "Traceback" not in text, text
    return text


# --------------------------------------------------------------------------------------------
# The issue's examples, literally
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("name", "key", "value", "message"),
    [
        (
            "closed-form",
            "torsion_deg",
            "nan",
            "torsion_deg=nan: must be a finite number >= 0 (deg)",
        ),
        ("reference", "torsion_deg", -5, "torsion_deg=-5: must be a finite number >= 0 (deg)"),
        ("ekf", "gate_probability", 1.5, "gate_probability=1.5: must be a finite number in (0, 1)"),
        ("ekf", "q_walk", 0, "q_walk=0: must be a finite number > 0 (rad/sqrt(s))"),
        ("graph", "q_walk", "0", "q_walk=0: must be a finite number > 0 (rad/sqrt(s))"),
        ("reference", "max_iter", 2.5, "max_iter=2.5: must be an integer >= 1"),
        ("smoother", "batch", "maybe", "batch=maybe: must be a boolean (0/1/true/false)"),
        ("graph", "robust", "tukey", "robust=tukey: must be one of cauchy, huber, none"),
    ],
)
def test_issue_examples(name, key, value, message):
    with pytest.raises(ParameterError) as e:
        make_estimator(name, **{key: value})
    assert str(e.value) == f"{name}: {message}"


def test_dataclasses_check_themselves():
    """The library is safe without make_estimator: the dataclasses check in __post_init__."""
    with pytest.raises(ValueError, match=r"ReferenceParams: max_iter=2.5: must be an integer"):
        ReferenceParams(max_iter=2.5)
    with pytest.raises(ValueError, match=r"gate_probability=1.0: must be a finite number in"):
        EKFParams(gate_probability=1.0)
    with pytest.raises(ValueError, match=r"q_walk=0: must be"):
        replace(EKFParams(), q_walk=0)
    assert ReferenceParams(max_iter="7").max_iter == 7
    assert ReferenceParams(max_iter=7.0).max_iter == 7 and type(ReferenceParams().max_iter) is int


def test_unknown_key_lists_the_valid_ones():
    with pytest.raises(ParameterError) as e:
        make_estimator("ekf", gate_prob=0.9)
    msg = _one_line(str(e.value))
    assert "no parameter 'gate_prob'" in msg
    for key in param_specs(EKFParams):
        assert key in msg


# --------------------------------------------------------------------------------------------
# Every declared parameter, swept from its declaration
# --------------------------------------------------------------------------------------------
def test_every_parameter_is_declared_with_a_sensible_default():
    assert len(DECLARED) > 60  # the sweep below sees every estimator's fields
    for name, key, spec in DECLARED:
        assert spec.kind in (bool, int, float, str), (name, key)
        if spec.kind in (int, float):
            assert spec.low is not None, f"{name}.{key}: no lower bound declared"
        if spec.kind is str:
            assert spec.choices, f"{name}.{key}: no choices declared"


@pytest.mark.parametrize(
    ("name", "key", "spec"), DECLARED, ids=[f"{n}.{k}" for n, k, _ in DECLARED]
)
def test_sweep_make_estimator(name, key, spec):
    for value in _bad_values(spec):
        with pytest.raises(ParameterError) as e:
            make_estimator(name, **{key: value})
        msg = _one_line(str(e.value))
        assert msg.startswith(f"{name}: {key}=") and spec.describe() in msg, msg
    for value in _good_values(spec):
        est = make_estimator(name, **{key: value})
        got = getattr(est.params, key)
        assert got is None or type(got) is spec.kind, (key, value, got)


@pytest.fixture(scope="module")
def rec_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("params") / "rec"
    argv = ["simulate", "--out", str(out), "--duration", "5", "--hold", "1.5", "--seed", "4"]
    assert main(argv) == 0
    return out


def _out_of_range(spec: ParamSpec) -> str:
    """One command-line value outside a declaration (its range, or its choices)."""
    if spec.kind is bool:
        return "maybe"
    if spec.kind is str:
        return "no-such-choice"
    if spec.kind is int:
        return "2.5"
    return f"{spec.low:g}" if spec.low_open else f"{spec.low - 1:g}"


def test_sweep_param_option(rec_dir, tmp_path, capsys):
    """``--param KEY=VALUE`` end to end: a value outside each declaration is one line naming
    the estimator, the key and the range, exit 2, and nothing is written."""
    out = str(tmp_path / "e.csv")
    for name, key, spec in DECLARED:
        text = _out_of_range(spec)
        argv = ["reprocess", str(rec_dir), "--estimator", name, "--out", out]
        assert main([*argv, "--param", f"{key}={text}"]) == 2, (name, key, text)
        err = _one_line(capsys.readouterr().err)
        assert f"{name}: {key}={text}: must be {spec.describe()}" in err, err
    assert not (tmp_path / "e.csv").exists()


def test_sweep_param_values(rec_dir):
    """Every bad value of every parameter through the CLI's own plumbing (_parse_kv and
    _estimator, as every verb uses them)."""
    from pcc_estimation import cli

    rec = read_recording(rec_dir)
    for name, key, spec in DECLARED:
        for value in _bad_values(spec):
            if isinstance(value, list) or value is True:
                continue  # not something a command line can carry
            text = "none" if value is None else str(value)
            with pytest.raises(cli.CliError) as e:
                cli._estimator(name, cli._parse_kv([f"{key}={text}"]), rec)
            msg = _one_line(str(e.value))
            assert msg == f"{name}: {key}={text}: must be {spec.describe()}", msg


def _with_meta_params(rec_dir, section) -> None:
    meta_path = rec_dir / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta["estimators"] = section
    meta_path.write_text(json.dumps(meta))


def test_sweep_meta_json(rec_dir):
    """meta.json's estimator parameters are JSON: a string, list or null where a number
    belongs, or a value out of range, is one line naming meta.json, the estimator and the key
    (every declared parameter, on the recording's own parsed meta)."""
    from pcc_estimation import cli

    rec = read_recording(rec_dir)
    meta_path = rec_dir / "meta.json"
    for name, key, spec in DECLARED:
        bad = [v for v in _bad_values(spec) if not (isinstance(v, float) and not math.isfinite(v))]
        if spec.kind in (int, float, bool):
            bad.append("1")  # a JSON string is not a number, nor a boolean
        for value in bad:
            extra = {**rec.meta.extra, "estimators": {name: {key: value}}}
            with_params = replace(rec, meta=replace(rec.meta, extra=extra))
            with pytest.raises(cli.CliError) as e:
                cli._estimator(name, {}, with_params)
            msg = _one_line(str(e.value))
            where = f"{meta_path}: estimators.{name}: {key}={json.dumps(value)}: must be "
            assert msg == where + spec.describe(), msg


@pytest.mark.parametrize(
    ("value", "shown"),
    [([1, 2], "[1, 2]"), (None, "null"), ("3", '"3"'), (-5, "-5")],
)
def test_meta_json_bad_value_end_to_end(rec_dir, tmp_path, capsys, value, shown):
    original = (rec_dir / "meta.json").read_text()
    try:
        _with_meta_params(rec_dir, {"closed-form": {"torsion_deg": value}})
        argv = ["reprocess", str(rec_dir), "--estimator", "closed-form"]
        assert main([*argv, "--out", str(tmp_path / "e.csv")]) == 2
        err = _one_line(capsys.readouterr().err)
        expected = f"meta.json: estimators.closed-form: torsion_deg={shown}: must be a finite"
        assert str(rec_dir) in err and expected in err, err
    finally:
        (rec_dir / "meta.json").write_text(original)


@pytest.mark.parametrize(
    ("section", "pattern"),
    [
        ([{"max_iter": 5}], "estimators must be an object"),
        ({"refrence": {"max_iter": 5}}, "unknown estimator 'refrence'"),
        ({"reference": [5]}, "estimators.reference must be an object"),
        ({"reference": None}, "estimators.reference must be an object"),
        ({"reference": {"max_iters": 5}}, "estimators.reference: no parameter 'max_iters'"),
    ],
)
def test_meta_json_section_shape(rec_dir, tmp_path, capsys, section, pattern):
    original = (rec_dir / "meta.json").read_text()
    try:
        _with_meta_params(rec_dir, section)
        argv = ["reprocess", str(rec_dir), "--estimator", "reference"]
        assert main([*argv, "--out", str(tmp_path / "e.csv")]) == 2
        err = _one_line(capsys.readouterr().err)
        assert str(rec_dir / "meta.json") in err and pattern in err, err
    finally:
        (rec_dir / "meta.json").write_text(original)


def test_meta_json_parameters_apply_and_param_overrides(rec_dir, tmp_path, capsys):
    original = (rec_dir / "meta.json").read_text()
    est = tmp_path / "e.csv"
    argv = ["reprocess", str(rec_dir), "--estimator", "reference", "--out", str(est)]
    try:
        _with_meta_params(rec_dir, {"reference": {"max_iter": 2, "use_tendons": 0}})
        assert main(argv) == 0
        assert pd.read_csv(est).filter(like="_iterations").max().max() == 2
        assert main([*argv, "--param", "max_iter=3", "--force"]) == 0
        assert pd.read_csv(est).filter(like="_iterations").max().max() == 3
    finally:
        (rec_dir / "meta.json").write_text(original)


# --------------------------------------------------------------------------------------------
# pcc compare --param routing
# --------------------------------------------------------------------------------------------
def test_compare_routes_each_param_to_the_estimators_that_have_it(rec_dir, tmp_path, capsys):
    def reprocess(name: str) -> pd.DataFrame:
        out = tmp_path / f"{name}.csv"
        assert main(["reprocess", str(rec_dir), "--estimator", name, "--out", str(out)]) == 0
        return pd.read_csv(out)

    def ambiguous(df: pd.DataFrame) -> int:
        return int((df.filter(like="_ambiguous") == 1).to_numpy().sum())

    ref0, cf0, base0 = reprocess("reference"), reprocess("closed-form"), reprocess("baseline")
    # With the defaults the reference iterates more than once and fewer IMU-frames are
    # ambiguous: the checks below can fail.
    assert ref0.filter(like="_iterations").max().max() > 1
    argv = ["compare", str(rec_dir), "--estimators", "baseline,reference,closed-form", "--quiet"]
    argv += ["--out", str(tmp_path / "cmp"), "--param", "max_iter=1"]
    assert main([*argv, "--param", "ambiguous_gap_deg=180"]) == 0
    ref = pd.read_csv(tmp_path / "cmp" / "rec.reference.csv")
    cf = pd.read_csv(tmp_path / "cmp" / "rec.closed-form.csv")
    base = pd.read_csv(tmp_path / "cmp" / "rec.baseline.csv")
    assert ref.filter(like="_iterations").max().max() == 1  # reference got max_iter
    assert ambiguous(cf) > ambiguous(cf0)  # closed-form got ambiguous_gap_deg
    pd.testing.assert_frame_equal(base, base0)  # baseline has neither: untouched


def test_compare_param_that_no_estimator_has_is_an_error(rec_dir, tmp_path, capsys):
    argv = ["compare", str(rec_dir), "--estimators", "baseline,closed-form", "--quiet"]
    argv += ["--out", str(tmp_path / "c"), "--param", "max_iter=3"]
    assert main(argv) == 2
    err = _one_line(capsys.readouterr().err)
    assert "no parameter 'max_iter'" in err and "ambiguous_gap_deg" in err, err
    assert not (tmp_path / "c" / "summary.csv").exists()
    # A bad value for one of the estimators that has the key is named with that estimator.
    argv[-1] = "torsion_deg=-1"
    assert main(argv) == 2
    assert "torsion_deg=-1: must be a finite number >= 0 (deg)" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (
            ["live", "--sim", "--estimator", "ekf", "--param", "q_walk=0"],
            "ekf: q_walk=0: must be a finite number > 0 (rad/sqrt(s))",
        ),
        (
            ["control", "--sim", "--target", "30", "0", "--param", "torsion_deg=-1"],
            "smoother: torsion_deg=-1: must be a finite number >= 0 (deg)",
        ),
        (
            ["control", "--sim", "--estimator", "open-loop", "--target", "30", "0"]
            + ["--param", "max_iter=3"],
            "closed-form: no parameter 'max_iter'",  # open loop records closed-form estimates
        ),
        (["live", "--sim", "--param", "torsion_deg"], "--param expects KEY=VALUE"),
    ],
)
def test_live_and_control_check_params_before_any_device(argv, expected, tmp_path, capsys):
    record = tmp_path / "run"
    assert main([*argv, "--record", str(record)]) == 2
    err = _one_line(capsys.readouterr().err)
    assert expected in err, err
    assert not record.exists()


# --------------------------------------------------------------------------------------------
# Every numeric option of every verb
# --------------------------------------------------------------------------------------------
def _numeric_options() -> list[tuple[list[str], str, object]]:
    """(verb path, option, action) for every option of every sub-command with a type."""
    found = []

    def walk(parser: argparse.ArgumentParser, path: list[str]) -> None:
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for verb, sub in action.choices.items():
                    walk(sub, [*path, verb])
            elif action.option_strings and action.type is not None:
                found.append((path, action.option_strings[-1], action))

    walk(build_parser(), [])
    return found


NUMERIC = _numeric_options()


def test_no_numeric_option_is_unchecked():
    assert len(NUMERIC) > 50
    for path, option, action in NUMERIC:
        assert action.type not in (int, float), (
            f"pcc {' '.join(path)} {option}: plain {action.type}"
        )


@pytest.mark.parametrize("bad", ["nan", "1e400", "x"])
@pytest.mark.parametrize(
    ("path", "option", "action"), NUMERIC, ids=[f"{' '.join(p)} {o}" for p, o, _ in NUMERIC]
)
def test_every_numeric_option_refuses_non_numbers(path, option, action, bad, capsys):
    nargs = action.nargs if isinstance(action.nargs, int) else 1
    with pytest.raises(SystemExit) as e:
        main([*path, option, *[bad] * nargs])
    assert e.value.code == 2
    err = _one_line(capsys.readouterr().err)
    assert f"argument {option}" in err and "must be" in err and repr(bad) in err, err


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["simulate", "--rate", "0"], "--rate: must be a finite number > 0 (Hz), got '0'"),
        (["simulate", "--duration", "-3"], "--duration: must be a finite number > 0 (s)"),
        (["simulate", "--segments", "0"], "--segments: must be an integer >= 1, got '0'"),
        (["simulate", "--segments", "2.5"], "--segments: must be an integer >= 1, got '2.5'"),
        (["simulate", "--noise", "-1"], "--noise: must be a finite number >= 0 (deg)"),
        (["simulate", "--occlusion", "1"], "--occlusion: must be a finite number in [0, 1)"),
        (["simulate", "--imu-s", "0.5", "1.5"], "--imu-s: must be a finite number in (0, 1]"),
        (["control", "--rate", "0"], "--rate: must be a finite number > 0 (Hz), got '0'"),
        (["control", "--hold", "0"], "--hold: must be a finite number > 0 (s), got '0'"),
        (["control", "--spool-radius", "0"], "--spool-radius: must be a finite number > 0 (m)"),
        (["control", "--motor-ids", "1,1"], "--motor-ids: must be comma-separated distinct"),
        (["live", "--duration", "nan"], "--duration: must be a finite number > 0 (s)"),
        (["live", "--rate", "0"], "--rate: must be a finite number > 0 (Hz)"),
        (["live", "--motor-ids", "1,x"], "--motor-ids: must be comma-separated distinct"),
        (["live", "--sim", "--scenario", "nope"], "invalid choice: 'nope' (choose from"),
        (["compare", "--workers", "0"], "--workers: must be an integer >= 1, got '0'"),
        (["import", "rosbag", "b", "--lengths", "0"], "--lengths: must be a finite number > 0"),
        (["import-mocap", "c", "--max-offset", "0"], "--max-offset: must be a finite number > 0"),
    ],
)
def test_numeric_options_give_the_valid_range(argv, expected, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = _one_line(capsys.readouterr().err)
    assert expected in err, err
    if "--scenario" in argv:
        assert all(name in err for name in SCENARIOS)


@pytest.mark.parametrize(
    ("changes", "pattern"),
    [
        ({"rate_hz": 0.0}, "rate_hz must be a finite number > 0"),
        ({"rate_hz": math.inf}, "rate_hz must be a finite number > 0"),
        ({"duration": math.nan}, "duration must be a finite number"),
        ({"noise_deg": -0.1}, "noise_deg must be a finite number >= 0"),
        ({"n_segments": 0}, "n_segments must be a positive integer"),
        ({"hold": math.inf}, "hold must be a finite number >= 0"),
        ({"rate_hz": "20"}, "rate_hz must be a finite number > 0"),
        ({"board_twist_deg": (1.0, math.nan)}, "board_twist_deg must be finite"),
    ],
)
def test_scenario_refuses_nonsense(changes, pattern):
    with pytest.raises(ValueError, match=pattern):
        replace(SCENARIOS["seed-static"], **changes)
    assert Scenario().rate_hz == 20.0


# --------------------------------------------------------------------------------------------
# Good input is unchanged
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["baseline", "reference", "closed-form", "ekf"])
def test_defaults_given_as_strings_give_the_same_estimates(name):
    """Parsing a parameter does not perturb it: every default given as --param text gives the
    same numbers as the defaults themselves."""
    from pcc_estimation.simulate import simulate_recording

    rec = simulate_recording(replace(SCENARIOS["seed-static"], duration=4.0, hold=1.0, seed=2))
    cls = ESTIMATORS[name].Params
    as_text = {
        k: ("none" if v is None else str(int(v)) if isinstance(v, bool) else repr(v))
        for k, v in ((k, getattr(cls(), k)) for k in param_specs(cls))
    }
    a = make_estimator(name).run(rec)
    b = make_estimator(name, **as_text).run(rec)
    pd.testing.assert_frame_equal(a, b, check_exact=True)


def test_reprocess_help_lists_ranges_from_the_declarations(capsys):
    with pytest.raises(SystemExit):
        main(["reprocess", "--help"])
    out = capsys.readouterr().out
    for key in {key for _, key, _ in DECLARED}:
        assert f"{key}=" in out, key
    assert "q_walk=0.5 (> 0 rad/sqrt(s))" in out and "max_iter=100 (int >= 1)" in out
    assert "gate_probability=0.9999 (in (0, 1))" in out and "torsion_deg=1 (>= 0 deg)" in out
