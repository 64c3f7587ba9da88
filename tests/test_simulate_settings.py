"""The simulator's settings are declared once: checks and options follow the declarations."""

from __future__ import annotations

import argparse
import math
from dataclasses import fields, replace

import pytest

from pcc_estimation.simulate import SCENARIOS, Scenario, ScenarioError, add_scenario_arguments
from pcc_estimation.simulate.scenario import setting_specs


def test_every_field_is_declared_and_documented():
    specs = setting_specs()
    assert list(specs) == [f.name for f in fields(Scenario)]
    for key, spec in specs.items():
        assert f"    {key} : {spec.kind}\n" in Scenario.__doc__
        assert spec.doc.split("\n")[0] in Scenario.__doc__


@pytest.mark.parametrize("key", [k for k, s in setting_specs().items() if s.check in (">", ">=")])
def test_declared_ranges_are_checked(key):
    check = setting_specs()[key].check
    bad = 0.0 if check == ">" else -1.0
    with pytest.raises(ScenarioError, match=f"{key} must be a finite number {check} 0"):
        replace(SCENARIOS["seed-static"], **{key: bad})
    with pytest.raises(ScenarioError, match=f"{key} must be a finite number"):
        replace(SCENARIOS["seed-static"], **{key: math.nan})


def test_every_declared_option_is_on_the_command_line():
    parser = argparse.ArgumentParser()
    add_scenario_arguments(parser)
    flags = {s for a in parser._actions for s in a.option_strings}
    for spec in setting_specs().values():
        if spec.cli is not None:
            assert spec.cli["flag"] in flags
