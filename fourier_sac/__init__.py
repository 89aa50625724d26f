"""fourier_sac: the linear theory of band-limited Soft Actor-Critic.

The modules follow the paper's argument: an MDP with a discretised action axis
(:mod:`~fourier_sac.mdp`, :mod:`~fourier_sac.generators`), a Fourier action basis
(:mod:`~fourier_sac.basis`), policies and the densities they visit
(:mod:`~fourier_sac.policies`, :mod:`~fourier_sac.densities`), the exact soft Bellman
ground truth (:mod:`~fourier_sac.bellman`), the target critics and action-axis filters
(:mod:`~fourier_sac.targets`, :mod:`~fourier_sac.filters`) and the projected fixed points
(:mod:`~fourier_sac.fixed_point`).
"""

from . import spectral  # noqa: F401  (fs.spectral: radius, conditions, norms)
from ._linalg import IllConditionedWarning, SolveInfo
from ._version import __version__  # noqa: F401  (fs.__version__)
from .analysis import (
    ConvexSolverError,
    MSPBEResult,
    NoiseGain,
    SampledTD,
    SoftLPResult,
    SoftPolicyIteration,
    aggregate_quantiles,
    coupling_sweep,
    mean_path_td,
    min_mspbe,
    noise_gain,
    noise_monte_carlo,
    noise_sweep,
    noise_temperature_sweep,
    ou_covariance,
    point_metrics,
    sampled_td,
    soft_optimal_lp,
    soft_policy_iteration,
    td_rates,
)
from .atlas import atlas_grid, atlas_problem, atlas_verdicts, claims_atlas
from .basis import FourierBasis, angular_cutoff, cutoff_from_std
from .bellman import (
    SoftValueIteration,
    exact_soft_q,
    exact_soft_v,
    soft_bellman,
    soft_optimal_bellman,
    soft_optimal_policy,
    soft_reward,
    soft_value_iteration,
)
from .continuous_control import control_verdicts, detectable_effect, read_control_table
from .densities import (
    DENSITY_NAMES,
    behaviour_density,
    behaviour_policy,
    density_by_name,
    discounted_density,
    replay_density,
    resolve_density,
    state_chain,
    stationary_density,
    stationary_state_distribution,
)
from .errors import (
    SingularSystemError,
    TrainingDivergedError,
    ValidationError,
    ValidationTypeError,
)
from .filters import (
    filter_taps,
    frequency_response,
    gaussian_kernel_filter,
    gaussian_response,
    ideal_lowpass,
    mode_angular_frequency,
    product_gaussian_response,
    response_matrix,
    separable_sinc_filter,
    separable_sinc_response,
    sinc_filter,
    sinc_response,
    sinc_shifts,
    sinc_weights,
    tensor_sinc_filter,
    tensor_sinc_response,
)
from .fixed_point import (
    FixedPoint,
    ProjectedBlocks,
    ProjectedSystem,
    block_closed_form,
    chain_radius,
    dense_fixed_point,
    projected_blocks,
    projected_system,
    solve_fixed_point,
)
from .generators import chain_world, garnet, inverted_pendulum, point_mass, reward_shape
from .mdp import TabularMDP, action_grid
from .policies import (
    boltzmann_policy,
    entropy,
    gaussian_policy,
    mix_policy,
    normalized_entropy,
    policy_std,
    uniform_policy,
)
from .provenance import read_csv, read_provenance
from .store import ChunkedMDP, garnet_store
from .targets import Target

__all__ = [
    "TabularMDP", "action_grid", "ChunkedMDP", "garnet_store",
    "garnet", "chain_world", "inverted_pendulum", "point_mass", "reward_shape",
    "FourierBasis", "angular_cutoff", "cutoff_from_std",
    "uniform_policy", "boltzmann_policy", "gaussian_policy", "mix_policy", "entropy",
    "normalized_entropy", "policy_std",
    "state_chain", "stationary_state_distribution", "stationary_density", "discounted_density",
    "behaviour_density", "replay_density", "resolve_density", "DENSITY_NAMES", "density_by_name",
    "behaviour_policy",
    "soft_reward", "soft_bellman", "exact_soft_v", "exact_soft_q", "soft_optimal_bellman",
    "soft_value_iteration", "soft_optimal_policy", "SoftValueIteration",
    "Target",
    "sinc_weights", "sinc_shifts", "filter_taps", "sinc_filter", "gaussian_kernel_filter",
    "ideal_lowpass",
    "frequency_response", "response_matrix", "sinc_response", "gaussian_response",
    "mode_angular_frequency",
    "separable_sinc_filter", "tensor_sinc_filter", "separable_sinc_response",
    "tensor_sinc_response", "product_gaussian_response",
    "FixedPoint", "ProjectedSystem", "projected_system", "solve_fixed_point", "ProjectedBlocks",
    "projected_blocks", "dense_fixed_point", "block_closed_form", "chain_radius",
    "SingularSystemError", "TrainingDivergedError", "IllConditionedWarning", "SolveInfo",
    "ValidationError", "ValidationTypeError", "read_provenance", "read_csv",
    "coupling_sweep", "point_metrics", "aggregate_quantiles",
    "soft_policy_iteration", "SoftPolicyIteration",
    "mean_path_td", "td_rates", "sampled_td", "SampledTD",
    "ou_covariance", "noise_gain", "noise_monte_carlo", "noise_sweep", "noise_temperature_sweep",
    "NoiseGain",
    "soft_optimal_lp", "SoftLPResult", "min_mspbe", "MSPBEResult", "ConvexSolverError",
    "claims_atlas", "atlas_verdicts", "atlas_grid", "atlas_problem",
    "control_verdicts", "detectable_effect", "read_control_table",
]


def __getattr__(name):
    # ``fs.deep`` imports the PyTorch runner on first use, so torch stays optional
    if name == "deep":
        import importlib

        return importlib.import_module(".deep", __name__)
    raise AttributeError(f"module 'fourier_sac' has no attribute {name!r}")
