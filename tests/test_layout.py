"""The package is what pip installs: factors/ mapped inside it, no repository folders in it."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pcc_estimation
from pcc_estimation import factors


def test_no_repository_folder_is_a_subpackage():
    assert len(pcc_estimation.__path__) == 1
    for folder in ("tests", "experiments", "datasets", "firmware"):
        assert importlib.util.find_spec(f"pcc_estimation.{folder}") is None


def test_factors_are_installed_inside_the_package():
    assert Path(factors.__file__).parent.name == "factors"
    assert factors.__name__ == "pcc_estimation.factors"
