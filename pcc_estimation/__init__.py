"""pcc-estimation: shape estimation of soft continuum robots from embedded IMUs.

Piecewise-constant-curvature (PCC) kinematics, drift-aware estimators, recordings, simulation and
evaluation, following ``shared/conventions.md`` of the project.
"""

from pathlib import Path as _Path

__version__ = "0.1.0"

# In a source checkout the GTSAM factors live in ../factors (the install maps them to
# pcc_estimation.factors): let the subpackage be found there too, so the tests and experiments
# run against the working tree.
_root = _Path(__file__).resolve().parent.parent
if (_root / "factors" / "__init__.py").exists() and (_root / "pyproject.toml").exists():
    __path__.append(str(_root))  # noqa: F821 (module __path__)
del _Path, _root
