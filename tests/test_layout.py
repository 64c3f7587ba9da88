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


def test_every_package_folder_is_installed():
    """pyproject.toml lists the packages (factors/ is mapped in): a folder left out would be
    missing from a wheel while an editable install still finds it."""
    import tomllib

    root = Path(__file__).resolve().parents[1]
    listed = set(
        tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    )
    found = {
        ".".join(p.parent.relative_to(root).parts)
        for p in (root / "pcc_estimation").rglob("__init__.py")
        if "__pycache__" not in p.parts
    }
    assert found | {"pcc_estimation.factors"} == listed


def test_old_import_paths_still_work():
    """Names moved by the restructuring stay importable where they were, for one release."""
    from pcc_estimation.factors.pcc_factors import B_BEND, rodrigues, so3_log

    from pcc_estimation.cli import cmd_compare, cmd_live, cmd_reprocess, cmd_simulate
    from pcc_estimation.model import so3
    from pcc_estimation.simulate import MOCAP_POS_NOISE, TENDON_ANGLES_DEG

    assert callable(cmd_compare) and callable(cmd_live)
    assert callable(cmd_reprocess) and callable(cmd_simulate)
    assert rodrigues is so3.exp_so3_single and so3_log is so3.log_so3_single
    assert B_BEND.shape == (3, 2) and MOCAP_POS_NOISE > 0
    assert TENDON_ANGLES_DEG == (0.0, 120.0, 240.0)
