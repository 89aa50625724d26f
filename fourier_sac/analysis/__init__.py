"""Analyses built on the projected fixed points: each hypothesis of the paper as numbers.

- :mod:`.sweeps`: coupling and fixed-point metrics over temperatures, policy widths,
  cutoffs, filter lengths and densities (tidy DataFrames, executors, resumable).
- :mod:`.policy_iteration`: soft policy iteration with exact or projected evaluation.
- :mod:`.convex`: the entropy-regularised dual LP and MSPBE minimisation (cvxpy).
"""

from .convex import ConvexSolverError, MSPBEResult, SoftLPResult, min_mspbe, soft_optimal_lp
from .policy_iteration import SoftPolicyIteration, cycle_length, soft_policy_iteration
from .sweeps import DENSITIES, METRIC_COLUMNS, aggregate_quantiles, coupling_sweep, point_metrics

__all__ = [
    "coupling_sweep", "point_metrics", "aggregate_quantiles", "DENSITIES", "METRIC_COLUMNS",
    "soft_policy_iteration", "SoftPolicyIteration", "cycle_length",
    "soft_optimal_lp", "SoftLPResult", "min_mspbe", "MSPBEResult", "ConvexSolverError",
]
