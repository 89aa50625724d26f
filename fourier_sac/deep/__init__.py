"""Deep band-limited Soft Actor-Critic (PyTorch, CPU): the paper's experiments.

Public API
----------
SACConfig, preset
    Hyper-parameters (a frozen dataclass whose field docs are the CLI help) and the
    ``paper`` / ``standard`` / ``fast`` presets.
train(config, out=None) -> pandas.DataFrame
    One run; the metrics table (also ``out/metrics.csv``).
Trainer
    One resumable run (checkpoints at episode boundaries).
run_experiments, run_statistics, compare_variants, plot_learning_curves
    Configurations x seeds through an Executor, the paper's statistics, plots.
filter_taps, filtered_value
    The band-limiting sinc filter on the target critics.
SelfCorrelatedRewardNoise, TabularMDPEnv, make_env
    Environments.
crosscheck
    The learned critic against the linear theory on a lifted tabular MDP.
agent_target, buffer_moments, linear_fixed_point, linear_crosscheck
    The fixed point a linear (``fourier-linear``) critic must reach on a lift, and the
    check that it does (:mod:`fourier_sac.deep.bridge`).
control_experiment, control_configs, control_table
    The paper's continuous-control comparison, plain against band-limited SAC with
    reward noise off and on, resumable (:mod:`fourier_sac.deep.control`).
main
    The ``fourier-sac sac`` command line.

Importing this package needs ``torch`` and ``gymnasium`` (the ``deep`` extra).
"""

from .bridge import (
    actor_on_grid,
    agent_target,
    buffer_gram,
    buffer_moments,
    linear_crosscheck,
    linear_fixed_point,
    refit_on_buffer,
)
from .config import PRESETS, SACConfig, paper_filter_taps, preset
from .control import CONTROL_ENVS, control_configs, control_experiment, control_table
from .crosscheck import buffer_density, critic_on_grid, policy_on_grid
from .envs import (
    CorrelatedOUField,
    SelfCorrelatedRewardNoise,
    TabularMDPEnv,
    grid_interpolation,
    make_env,
)
from .filter import filter_taps, filtered_value
from .runner import (
    METRIC_COLUMNS,
    Trainer,
    compare_variants,
    evaluate,
    plot_learning_curves,
    run_experiments,
    run_statistics,
    train,
)
from .sac import Actor, FourierLinearCritic, ReplayBuffer, SACAgent, TwinCritic

__all__ = [
    "PRESETS", "SACConfig", "paper_filter_taps", "preset",
    "CorrelatedOUField", "SelfCorrelatedRewardNoise", "TabularMDPEnv", "grid_interpolation",
    "make_env",
    "filter_taps", "filtered_value",
    "METRIC_COLUMNS", "Trainer", "compare_variants", "evaluate", "plot_learning_curves",
    "run_experiments", "run_statistics", "train",
    "Actor", "ReplayBuffer", "SACAgent", "TwinCritic", "FourierLinearCritic",
    "actor_on_grid", "agent_target", "buffer_gram", "buffer_moments", "linear_crosscheck",
    "linear_fixed_point", "refit_on_buffer", "buffer_density", "critic_on_grid",
    "policy_on_grid",
    "CONTROL_ENVS", "control_configs", "control_experiment", "control_table",
    "main",
]


def main(argv=None) -> int:
    """``fourier-sac sac ...``; see :func:`fourier_sac.deep.cli.main`."""
    from .cli import main as _main

    return _main(argv)
