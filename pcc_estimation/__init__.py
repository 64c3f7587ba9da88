"""pcc-estimation: shape estimation of soft continuum robots from embedded IMUs.

Piecewise-constant-curvature (PCC) kinematics, drift-aware estimators, recordings, simulation and
evaluation, following ``shared/conventions.md`` of the project.
"""

__version__ = "0.1.0"
