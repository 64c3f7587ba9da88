"""The package is what pip installs: factors/ and datasets/ mapped inside it, no other
repository folder in it; a checkout imported as it is works as the install does."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pcc_estimation
from pcc_estimation import factors

ROOT = Path(__file__).resolve().parents[1]


def test_no_repository_folder_is_a_subpackage():
    assert len(pcc_estimation.__path__) == 1
    for folder in ("tests", "experiments", "firmware"):
        assert importlib.util.find_spec(f"pcc_estimation.{folder}") is None
    # pcc_estimation.datasets is the accessor module, not the repository's folder
    origin = Path(importlib.util.find_spec("pcc_estimation.datasets").origin)
    assert origin == ROOT / "pcc_estimation" / "datasets.py"


def test_factors_are_installed_inside_the_package():
    assert Path(factors.__file__).parent.name == "factors"
    assert factors.__name__ == "pcc_estimation.factors"


def test_every_package_folder_is_installed():
    """pyproject.toml lists the packages (factors/, datasets/ mapped in): a folder left out would be
    missing from a wheel while an editable install still finds it."""
    import tomllib

    from pcc_estimation.source_tree import MAPPED

    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    found = {
        ".".join(p.parent.relative_to(ROOT).parts)
        for p in (ROOT / "pcc_estimation").rglob("__init__.py")
        if "__pycache__" not in p.parts
    }
    mapped = {f"pcc_estimation.{name}" for name in MAPPED}
    assert found | mapped == set(setuptools["packages"])
    # the package-dir that installs them is the one a checkout is searched by
    assert setuptools["package-dir"] == {f"pcc_estimation.{k}": v for k, v in MAPPED.items()}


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


def test_every_shipped_dataset_file_is_package_data():
    """Each folder of datasets/ is a recording the accessor lists, and every file in it is
    package data (a file the globs miss would be missing from a wheel only)."""
    import tomllib
    from fnmatch import fnmatch

    from pcc_estimation import datasets

    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    globs = data["package-data"]["pcc_estimation.data"]
    folders = [p for p in (ROOT / "datasets").iterdir() if p.is_dir() and p.name != "specs"]
    assert datasets.names() == sorted(p.name for p in folders)
    assert {"seed-static-1min", "asu-4chamber-softarm"} <= set(datasets.names())
    for p in folders:
        assert datasets.path(p.name) == p
        for f in p.iterdir():
            rel = f.relative_to(p.parent).as_posix()
            assert any(fnmatch(rel, g) for g in globs), rel


def test_an_unknown_dataset_names_the_known_ones():
    import pytest

    from pcc_estimation import datasets
    from pcc_estimation.errors import PccError

    for name in ("seed-static", "specs", "../datasets/seed-static-1min"):
        with pytest.raises(PccError) as e:
            datasets.path(name)
        msg = str(e.value)
        assert "\n" not in msg and f"no shipped dataset {name!r}; known: " in msg
        assert "seed-static-1min" in msg and "three-segment-30s" in msg


def _run_python(code: str, cwd: Path, *, without_editable_finder: bool = False):
    """``python -c code`` in ``cwd``: the current directory first on sys.path, as a user's
    interpreter or notebook has it. ``without_editable_finder`` takes the editable install's
    finder away first, so the package is the checkout imported as it is (what the checkout
    shadowing a non-editable install gives)."""
    import subprocess
    import sys

    if without_editable_finder:
        code = (
            "import sys\n"
            "sys.meta_path[:] = [f for f in sys.meta_path\n"
            "                    if not getattr(f, '__module__', '').startswith('__editable__')]\n"
            + code
        )
    return subprocess.run(
        [sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=120
    )


def test_a_checkout_imported_as_it_is_finds_factors_and_datasets():
    """Found, not run: running factors would import gtsam, seconds for nothing here (the
    README snippet's test runs the estimators)."""
    code = (
        "import importlib.util, pcc_estimation\n"
        "from pcc_estimation import datasets\n"
        "f = importlib.util.find_spec('pcc_estimation.factors').origin\n"
        "print(pcc_estimation.__file__, f, datasets.path('seed-dynamic-30s'), sep='\\n')\n"
    )
    done = _run_python(code, ROOT, without_editable_finder=True)
    assert done.returncode == 0, done.stderr
    package, factors_init, data = done.stdout.split()
    assert Path(package) == ROOT / "pcc_estimation" / "__init__.py"
    assert Path(factors_init) == ROOT / "factors" / "__init__.py"
    assert Path(data) == ROOT / "datasets" / "seed-dynamic-30s"


def test_the_readme_snippet_runs_from_anywhere(tmp_path):
    """The README's Python example, as its text, in a folder that holds nothing of ours."""
    import ast
    import math
    import re

    readme = (ROOT / "README.md").read_text()
    (snippet,) = [
        s for s in re.findall(r"```python\n(.*?)```", readme, re.S) if "datasets.path(" in s
    ]
    done = _run_python(snippet, tmp_path)
    assert done.returncode == 0, done.stderr
    assert "np.float64" not in done.stdout
    summary = ast.literal_eval(done.stdout.strip())  # plain numbers only
    assert all(type(v) in (float, int) for v in summary.values()), summary
    assert math.isfinite(summary["tip_err_pct"]) and summary["tip_err_pct"] < 0.6
    assert summary["frames_evaluated"] > 1000
