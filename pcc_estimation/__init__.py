"""pcc-estimation: shape estimation of soft continuum robots from embedded IMUs.

Piecewise-constant-curvature (PCC) kinematics, drift-aware estimators, recordings, simulation and
evaluation, following ``shared/conventions.md`` of the project.
"""

from . import source_tree as _source_tree

__version__ = "0.1.0"

# A checkout imported as it is (Python run from the repository root) keeps factors/ beside the
# package, not in it: let the import system find it there, as an install has it inside.
_source_tree.install()
