"""The layering of ARCHITECTURE.md, checked on the source: what each package may import."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "pcc_estimation"

#: Part of the package (a module or a subpackage, by its first name under pcc_estimation) ->
#: parts it must not import. ``*`` means: nothing of the package but itself.
FORBIDDEN: dict[str, set[str]] = {
    "model": {"*"},
    "schema": {"*"},
    "errors": {"*"},
    "recording": {"calibration", "estimators", "simulate", "evaluation", "live", "cli", "drivers"},
    "calibration": {"estimators", "simulate", "evaluation", "live", "cli", "drivers"},
    "estimators": {"simulate", "evaluation", "live", "cli", "drivers", "rosbag", "mocap"},
    "simulate": {"estimators", "evaluation", "live", "cli", "drivers"},
    "drivers": {"recording", "estimators", "calibration", "simulate", "evaluation", "live", "cli"},
    "evaluation": {"estimators", "live", "cli", "drivers", "simulate"},
    "mocap": {"estimators", "calibration", "live", "cli", "drivers", "simulate"},
    "rosbag": {"estimators", "calibration", "live", "cli", "drivers", "simulate"},
    "tables": {"estimators", "calibration", "live", "cli", "drivers", "simulate"},
    "output": {"recording", "estimators", "calibration", "live", "cli", "drivers", "simulate"},
    "signals": {"*"},
    "source_tree": {"*"},
    "datasets": {"recording", "calibration", "estimators", "simulate", "evaluation", "live"},
    "progress": {"*"},
    "blas": {"*"},
    "devices": {"cli"},
    "viewer": {"estimators", "simulate", "live", "cli", "drivers", "devices"},
}
#: Only the command line imports the command line.
CLI_USERS = {"cli"}


def _part(path: Path) -> str:
    rel = path.relative_to(PACKAGE)
    return rel.parts[0].removesuffix(".py")


def _imports(path: Path) -> set[str]:
    """First names under pcc_estimation that a module imports (relative or absolute)."""
    tree = ast.parse(path.read_text())
    depth = len(path.relative_to(PACKAGE).parts) - 1  # folders below pcc_estimation
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                up = node.level - 1  # from . = this folder
                if up > depth:
                    continue
                base = list(path.relative_to(PACKAGE).parts[: depth - up])
                names = base + (node.module.split(".") if node.module else [])
                if names:
                    out.add(names[0].removesuffix(".py"))
                else:  # from .. import x: x is a part
                    out.update(a.name for a in node.names)
            elif node.module and node.module.startswith("pcc_estimation."):
                out.add(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("pcc_estimation."):
                    out.add(a.name.split(".")[1])
    return out


MODULES = sorted(p for p in PACKAGE.rglob("*.py") if "__pycache__" not in p.parts)


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_layers(path):
    part = _part(path)
    imported = _imports(path) - {part}
    rule = FORBIDDEN.get(part, set())
    if "*" in rule:
        assert not imported, f"{part} imports {sorted(imported)}"
    else:
        assert not imported & rule, f"{part} imports {sorted(imported & rule)}"
    if part not in CLI_USERS:
        assert "cli" not in imported, f"{part} imports the command line"
    if part != "kinematics":  # the model's old import path is for users, one release
        assert "kinematics" not in imported, f"{part} imports kinematics: use model"


def test_factors_use_only_the_model():
    for path in (ROOT / "factors").glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith(
                "pcc_estimation"
            ):
                assert node.module.startswith("pcc_estimation.model"), (path, node.module)


#: The drawing libraries, and the only modules that import them (inside the function that draws
#: or sends, never when the module is imported: the package works without them).
DRAWING = {
    "matplotlib": {"evaluation/plots.py", "viewer/window.py"},
    "rerun": {"viewer/rerun_log.py"},
}


def _drawing_imports(path: Path) -> list[tuple[str, bool]]:
    """(library, at module level) for each import of a drawing library in the module."""
    tree = ast.parse(path.read_text())
    top = {id(n) for n in tree.body}
    found = []
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            names = [node.module]
        for name in names:
            lib = name.split(".")[0]
            if lib in DRAWING:
                found.append((lib, id(node) in top))
    return found


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_drawing_libraries_only_where_drawn(path):
    rel = path.relative_to(PACKAGE).as_posix()
    for lib, module_level in _drawing_imports(path):
        assert rel in DRAWING[lib], f"{rel} imports {lib}"
        assert not module_level, f"{rel} imports {lib} when imported, not when drawing"


#: Heavy libraries that naming the estimators, any --help and a closed-form reprocess must not
#: load (each costs 0.3-1 s of every command's start): gtsam and the factors on it, filterpy
#: (which pulls in scipy.stats), the drawing libraries, Dask.
HEAVY = (
    "gtsam",
    "pcc_estimation.factors",
    "filterpy",
    "scipy.stats",
    "matplotlib",
    "rerun",
    "dask",
)

_PROBE = """
import contextlib, io, sys
from pcc_estimation import datasets
from pcc_estimation.cli.main import build_parser, main
parser = build_parser()
with contextlib.redirect_stdout(io.StringIO()):
    parser.format_help()
    for verb in parser._subparsers._group_actions[0].choices.values():
        verb.format_help()
    assert main(["reprocess", str(datasets.path("seed-static-1min")), "--estimator",
                 "closed-form", "--out", sys.argv[1], "--quiet"]) == 0
print(" ".join(m for m in sys.argv[2:] if m in sys.modules))
"""


def test_help_and_a_closed_form_reprocess_load_no_heavy_library(tmp_path):
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-c", _PROBE, str(tmp_path / "e.csv"), *HEAVY],
        capture_output=True,
        text=True,
        check=True,
        cwd=tmp_path,
    )
    assert out.stdout.split() == [], f"loaded: {out.stdout.strip()}"
