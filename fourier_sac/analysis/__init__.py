"""Analyses built on the projected fixed points: each hypothesis of the paper as numbers.

- :mod:`.sweeps`: coupling and fixed-point metrics over temperatures, policy widths,
  cutoffs, filter lengths and densities (tidy DataFrames, executors, resumable).
- :mod:`.policy_iteration`: soft policy iteration with exact or projected evaluation.
- :mod:`.dynamics`: mean-path and sampled TD(0) per band, with the rates of ``M(G)``.
- :mod:`.noise`: exact gains of the fixed point under action-correlated reward noise.
- :mod:`.convex`: the entropy-regularised dual LP and MSPBE minimisation (cvxpy).
"""

from .convex import ConvexSolverError, MSPBEResult, SoftLPResult, min_mspbe, soft_optimal_lp
from .dynamics import SampledTD, mean_path_td, sampled_td, td_rates, td_step_size
from .noise import (
    NoiseGain,
    NoiseMonteCarlo,
    noise_gain,
    noise_monte_carlo,
    noise_sweep,
    noise_temperature_sweep,
    ou_covariance,
)
from .policy_iteration import SoftPolicyIteration, cycle_length, soft_policy_iteration
from .sweeps import (
    DENSITIES,
    METRIC_COLUMNS,
    aggregate_quantiles,
    check_metrics,
    coupling_sweep,
    point_metrics,
)

__all__ = [
    "coupling_sweep", "point_metrics", "aggregate_quantiles", "check_metrics", "DENSITIES",
    "METRIC_COLUMNS",
    "soft_policy_iteration", "SoftPolicyIteration", "cycle_length",
    "mean_path_td", "td_rates", "td_step_size", "sampled_td", "SampledTD",
    "ou_covariance", "noise_gain", "noise_monte_carlo", "noise_sweep", "noise_temperature_sweep",
    "NoiseGain", "NoiseMonteCarlo",
    "soft_optimal_lp", "SoftLPResult", "min_mspbe", "MSPBEResult", "ConvexSolverError",
]
