"""The deep critic against the linear theory, on the continuous-action lift of a tabular MDP.

On :class:`~fourier_sac.deep.envs.TabularMDPEnv` every quantity of the deep agent has a
tabular counterpart:

* the learned critic evaluated at the grid actions for every one-hot state, ``(S, A)``;
* the learned policy discretised on the grid: ``pi(a|s) = E_{x ~ actor(s)}[w_a(x)]`` with
  ``w(x)`` the lift's interpolation weights. Because the lift's reward and transitions are
  linear in ``w(x)``, the lifted MDP under the actor *is* the tabular MDP under this
  ``pi``, so its exact soft Q is the ground truth of the critic;
* the entropy: SAC's critic learns ``Q = r + gamma E[Q(s', a') - alpha log pi(a'|s')]``
  with the actor's differential entropy, while :func:`fourier_sac.exact_soft_q` uses the
  discrete entropy of ``pi`` on the grid (about ``log(A/2)`` larger for smooth policies).
  The references called ``*-continuous`` use the differential entropy: they solve the
  tabular problems on a copy of the MDP whose rewards absorb the difference,
  ``r + gamma alpha E_{s'}[H_actor(s') - H_grid(s')]``. The plain ``exact_soft_q`` row is
  reported as well.

:func:`crosscheck` compares the learned critic with the exact soft Q and with the classic
and band-limited projected fixed points (:func:`fourier_sac.solve_fixed_point`) of the
learned policy, and reports each critic's energy in the low and high bands of a
:class:`~fourier_sac.basis.FourierBasis`. :func:`filter_comparison` trains plain and
band-limited SAC on the same MDP and stacks both tables.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import torch

from .._lazy import pandas as pd
from ..errors import ValidationError
from .config import SACConfig, preset
from .envs import TabularMDPEnv

__all__ = ["critic_on_grid", "policy_on_grid", "continuous_entropy_mdp", "buffer_density",
           "crosscheck", "filter_comparison"]


def _unwrap_lift(trainer) -> TabularMDPEnv:
    env = trainer.env
    while not isinstance(env, TabularMDPEnv):
        if not hasattr(env, "env"):
            raise ValidationError(f"trainer.env must be a TabularMDPEnv lift, got {trainer.env}")
        env = env.env
    return env


@torch.no_grad()
def critic_on_grid(agent, mdp, reduce: str = "min") -> np.ndarray:
    """The learned critic at every (state, grid action), ``(S, A)``.

    ``reduce``: how the twin critics are combined, ``"min"`` (the value in the target),
    ``"mean"``, or ``"both"`` for the ``(2, S, A)`` pair.
    """
    S, A = mdp.n_states, mdp.n_actions
    obs = torch.eye(S).repeat_interleave(A, dim=0)
    grid = mdp.actions.reshape(A, mdp.n_action_dims)       # (A, d) coordinates
    act = torch.as_tensor(np.tile(grid, (S, 1)), dtype=torch.float32)
    q = agent.critic(obs, act).reshape(-1, S, A).double().numpy()
    if reduce == "min":
        return q.min(axis=0)
    if reduce == "mean":
        return q.mean(axis=0)
    if reduce == "both":
        return q
    raise ValidationError(f"reduce must be 'min', 'mean' or 'both', got {reduce!r}")


@torch.no_grad()
def policy_on_grid(agent, mdp, n_samples: int = 4096, seed: int = 0):
    """The actor's distribution on the grid and its differential entropy.

    Parameters
    ----------
    agent : SACAgent
    mdp : TabularMDP
    n_samples : int
        Monte Carlo actions per state.
    seed : int

    Returns
    -------
    policy : (S, A) ndarray
        ``E[w_a(x)]``, row-stochastic.
    entropy : (S,) ndarray
        ``-E[log pi(x|s)]`` of the squashed Gaussian (Monte Carlo).
    """
    S = mdp.n_states
    g = torch.Generator().manual_seed(seed)
    obs = torch.eye(S).repeat_interleave(n_samples, dim=0)
    x, _, logp, _ = agent.actor.sample(obs, g)
    lift = TabularMDPEnv(mdp)
    actions = x.double().numpy()
    w = lift.grid_weights(actions[:, 0] if mdp.n_action_dims == 1 else actions).reshape(
        S, n_samples, -1)
    policy = w.mean(axis=1)
    policy /= policy.sum(axis=1, keepdims=True)
    return policy, -logp.double().numpy().reshape(S, n_samples).mean(axis=1)


def continuous_entropy_mdp(mdp, policy, entropy, temperature):
    """The MDP whose grid soft Q matches SAC's continuous-entropy critic.

    SAC's bonus is the actor's differential entropy ``entropy`` (S,) per state, the
    tabular theory's the grid entropy of ``policy``; the difference, discounted and
    propagated one step, is folded into the rewards.
    """
    from fourier_sac.mdp import TabularMDP
    from fourier_sac.policies import entropy as grid_entropy

    shift = mdp.discount * temperature * mdp.expect_next(entropy - grid_entropy(policy))
    return TabularMDP(mdp.transitions, mdp.rewards + shift, mdp.discount, mdp.initial, mdp.grid,
                      mdp.action_shape)


def buffer_density(trainer, mdp, floor: float = 1e-6) -> np.ndarray:
    """The replay buffer's state-action density on the grid, (S, A), floored to be positive."""
    buf = trainer.buffer
    n = len(buf)
    states = buf.obs[:n].argmax(axis=1)
    actions = buf.actions[:n].astype(float)
    w = TabularMDPEnv(mdp).grid_weights(actions[:, 0] if mdp.n_action_dims == 1 else actions)
    density = np.zeros((mdp.n_states, mdp.n_actions))
    np.add.at(density, states, w)
    # every state needs positive density (the Gram blocks V_s must be invertible)
    density = density / density.sum() + floor
    return density / density.sum()


def crosscheck(trainer, basis=None, *, temperature: float | None = None,
               density: str = "replay", reduce: str = "min", n_samples: int = 4096,
               seed: int = 0) -> pd.DataFrame:
    """Compare a trained agent's critic on a lifted MDP with the linear theory.

    Parameters
    ----------
    trainer : Trainer
        Trained on ``env="tabular:..."``.
    basis : FourierBasis, optional
        Band split for the energies and the fixed points (default: the complete basis of
        the MDP's grid, cutoff 2).
    temperature : float, optional
        Default: the agent's current temperature.
    density : {"replay", "on-policy"}
        The state-action weighting ``N`` of the fixed points: the replay buffer's
        empirical density (what the critic was fitted on) or the learned policy's
        stationary density.
    reduce : {"min", "mean"}
        Combination of the twin critics.
    n_samples, seed : int
        Monte Carlo of the policy on the grid.

    Returns
    -------
    pandas.DataFrame
        One row per critic (``learned``, ``exact_soft_q``, ``exact_soft_q-continuous``,
        ``fixed_point-classic-continuous``, ``fixed_point-bandlimited-continuous``) with
        ``rmse`` and ``rmse_policy`` (weighted by ``pi``, states uniform) against the
        learned critic, ``rmse_exact`` against ``exact_soft_q-continuous``, and
        ``low_energy``, ``high_energy``, ``high_fraction`` summed over states, plus
        ``temperature``, ``cutoff``, ``density``. A fixed point whose projected system is
        singular (a sharp policy's density has too little support for the basis) is
        reported as NaN with the solver's message in ``note``.
    """
    import fourier_sac as fs

    lift = _unwrap_lift(trainer)
    mdp = lift.mdp
    agent = trainer.agent
    if basis is None:
        kind = fs.FourierBasis.kind_for(mdp.grid)
        shape = mdp.action_shape if mdp.n_action_dims > 1 else mdp.n_actions
        top = fs.FourierBasis.top_frequency(shape, kind)
        cut = tuple(min(2, t) for t in top) if isinstance(top, tuple) else min(2, top)
        basis = fs.FourierBasis.complete(shape, cut, kind)
    alpha = agent.alpha if temperature is None else float(temperature)
    learned = critic_on_grid(agent, mdp, reduce)
    policy, entropy = policy_on_grid(agent, mdp, n_samples, seed)
    corrected = continuous_entropy_mdp(mdp, policy, entropy, alpha)
    if density == "replay":
        n = buffer_density(trainer, mdp)
    elif density == "on-policy":
        n = "on-policy"
    else:
        raise ValidationError(f"density must be 'replay' or 'on-policy', got {density!r}")

    critics = {"learned": learned,
               "exact_soft_q": fs.exact_soft_q(mdp, policy, alpha),
               "exact_soft_q-continuous": fs.exact_soft_q(corrected, policy, alpha)}
    notes = {}
    for target in ("classic", "bandlimited"):
        name = f"fixed_point-{target}-continuous"
        try:
            fp = fs.solve_fixed_point(corrected, policy, basis, alpha, target=target, density=n)
            critics[name] = fp.q
        except fs.SingularSystemError as exc:
            # A sharp on-policy density leaves too few grid points for the basis: the
            # projected problem has no unique solution: V_s = phi^T diag(n_s) phi
            # (paper_appendix.md, section 4) needs as many grid actions with positive
            # density as there are basis columns.
            critics[name] = np.full_like(learned, np.nan)
            notes[name] = str(exc)
    exact = critics["exact_soft_q-continuous"]
    rows = []
    for name, q in critics.items():
        low, high = basis.band_energy(q)
        rows.append(dict(
            critic=name, note=notes.get(name, ""),
            rmse=float(np.sqrt(np.mean((q - learned) ** 2))),
            rmse_policy=float(np.sqrt(np.mean(((q - learned) ** 2 * policy).sum(1)))),
            rmse_exact=float(np.sqrt(np.mean((q - exact) ** 2))),
            low_energy=float(low.sum()), high_energy=float(high.sum()),
            high_fraction=float(high.sum() / (low.sum() + high.sum())),
            temperature=alpha, cutoff=basis.cutoff,
            density=density if isinstance(density, str) else "array"))
    return pd.DataFrame(rows)


def _demo_mdp(n_states: int, n_actions: int, rng):
    try:
        from fourier_sac.generators import garnet
    except ImportError:  # pragma: no cover - the generators module is optional here
        garnet = None
    if garnet is not None:
        return garnet(n_states, n_actions, rng=rng)
    from fourier_sac.mdp import TabularMDP  # pragma: no cover

    g = np.random.default_rng(rng)  # pragma: no cover
    P = g.dirichlet(np.ones(n_states), size=(n_states, n_actions))  # pragma: no cover
    x = np.linspace(-1, 1, n_actions, endpoint=False)  # pragma: no cover
    R = np.cos(np.pi * x)[None] + 0.3 * g.normal(size=(n_states, 1))  # pragma: no cover
    return TabularMDP(P, R, 0.9)  # pragma: no cover


def filter_comparison(mdp=None, *, taps: int = 3, steps: int = 5000, seed: int = 0,
                      out: str | os.PathLike | None = None, basis=None, **fields) -> pd.DataFrame:
    """Train plain and band-limited SAC on a lifted MDP and cross-check both critics.

    Parameters
    ----------
    mdp : TabularMDP, optional
        Default: ``garnet(8, 16, rng=seed)``.
    taps : int
        The sinc half-length of the band-limited variant.
    steps, seed : int
    out : path, optional
        Where the MDP file and the runs go (default: a temporary folder).
    basis : FourierBasis, optional
    **fields
        Further :class:`SACConfig` fields (the ``fast`` preset otherwise; the discount is
        the MDP's, episodes last 50 steps).

    Returns
    -------
    pandas.DataFrame
        :func:`crosscheck`'s rows for both variants, with ``variant`` and ``filter_taps``.
    """
    from .runner import Trainer

    mdp = _demo_mdp(8, 16, seed) if mdp is None else mdp
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(out) if out is not None else Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        path = root / "mdp.npz"
        mdp.save(path)
        values = dict(dict(steps=steps, seed=seed, discount=mdp.discount,
                           max_episode_steps=50, learning_starts=500), **fields)
        frames = []
        for n_taps in (0, taps):
            cfg: SACConfig = preset("fast", env=f"tabular:{path}", filter_taps=n_taps, **values)
            trainer = Trainer(cfg, root / cfg.label if out is not None else None)
            trainer.run()
            df = crosscheck(trainer, basis)
            df.insert(0, "filter_taps", n_taps)
            df.insert(0, "variant", cfg.label)
            frames.append(df)
    return pd.concat(frames, ignore_index=True)
