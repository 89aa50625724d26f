"""The fixed point a SAC critic must converge to on a tabular lift, and the check that it does.

On :class:`~fourier_sac.deep.envs.TabularMDPEnv` a ``fourier-linear`` critic
(:class:`~fourier_sac.deep.sac.FourierLinearCritic`) is ``Q(s, x) = w(x)^T phi omega_s``,
with ``w(x)`` the lift's interpolation weights of the continuous action ``x``. Its TD
update samples ``(s, x, r, s')`` from the replay buffer and regresses on the target
``r + gamma (E_{x'}[(h * Q')(s', x')] - alpha log pi(x'|s'))``. In expectation over the
buffer and the next action the update vanishes where, for every state ``s``,

    phi^T (R_s + gamma alpha C_s H + gamma C_s v - W_s phi omega_s) = 0,
    v(s') = g_{s'} . omega_{s'},

with the buffer's moments at ``s`` (:func:`buffer_moments`): ``W_s = E[w(x) w(x)^T | s]``
``(A, A)`` (not diagonal: an action between two grid points weights both),
``C_s = E[w(x) e_{s'}^T | s]`` ``(A, S)`` (its next states) and ``R_s = E[w(x) r | s]``;
``H(s')`` the actor's differential entropy and ``g_{s'} = m_{s'}^T G_{s'}`` the target's
next-state feature map: ``m = pi`` (the actor on the grid, ``E[w(x')]``) and ``G = phi`` for
the plain target, ``G = [phi^L | 0]`` for the ideal low pass, ``G = H_{s'} phi`` for the
agent's sinc filter (:func:`agent_target`). On an infinite buffer ``C_s = W_s P_s`` and
``R_s = W_s r_s`` (``population=True``); with ``W_s = diag(n_s)`` it is then
:func:`fourier_sac.solve_fixed_point`'s equation. :func:`linear_fixed_point` solves it
densely (the lift is small). For twin MLP critics the minimum in the target is not linear;
the prediction ignores that bias.

The actor's grid policy, its entropy and the filter are computed by quadrature over the
pre-squash Gaussian (2001 nodes per axis), not by sampling, so the prediction carries no
Monte-Carlo error of its own.

:func:`linear_crosscheck` trains a ``fourier-linear`` agent with the actor frozen and
records the relative distances of the learned ``omega`` to the predicted fixed point of
its own target and to the classic and band-limited ones along training;
``fourier-sac crosscheck`` is its command line.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import torch

from .._lazy import pandas as pd
from ..errors import ValidationError
from .envs import TabularMDPEnv

__all__ = ["actor_on_grid", "agent_target", "buffer_moments", "buffer_gram",
           "linear_fixed_point",
           "linear_crosscheck", "refit_on_buffer", "mlp_crosscheck", "CROSSCHECK_COLUMNS",
           "MLP_CROSSCHECK_COLUMNS"]

#: Quadrature nodes per action axis over the standard normal (a uniform grid on [-8, 8]):
#: the integrands are piecewise linear in the action, so the trapezoid error is
#: ``O(h^2)``, about 1e-5 at 2001 nodes; a product grid uses 161 per axis (26 000 nodes).
QUADRATURE_NODES = 2001
_PRODUCT_NODES = 161

#: Columns of :func:`linear_crosscheck`'s table.
CROSSCHECK_COLUMNS = ("step", "rel_error", "rel_error_low", "rel_error_high",
                      "rel_error_classic", "rel_error_bandlimited", "rel_error_filtered",
                      "rel_error_population", "buffer_vs_population", "predicted",
                      "buffer_size")


def _lift(trainer) -> TabularMDPEnv:
    env = trainer.env
    while not isinstance(env, TabularMDPEnv):
        if not hasattr(env, "env"):
            raise ValidationError(f"trainer.env must be a TabularMDPEnv lift (a tabular: "
                                  f"environment), got {trainer.env}")
        env = env.env
    return env


def _nodes(n: int) -> tuple[np.ndarray, np.ndarray]:
    z = np.linspace(-8.0, 8.0, n)
    w = np.exp(-0.5 * z**2)
    return z, w / w.sum()


@torch.no_grad()
def actor_on_grid(agent, mdp, *, n_nodes: int = QUADRATURE_NODES,
                  taps: int | None = None) -> dict:
    """The actor's distribution on the lift's grid, its entropy and its sinc filter.

    Parameters
    ----------
    agent : SACAgent
    mdp : TabularMDP
        The lift's MDP.
    n_nodes : int
        Quadrature nodes per action axis.
    taps : int, optional
        The sinc half-length of the filter to compute (default the agent's own
        ``filter_taps``; 0: none).

    Returns
    -------
    dict
        ``policy`` ``(S, A)``: ``E[w(x)]``, ``x = tanh(u)``, ``u ~ N(mean(s), std(s))``;
        ``entropy`` ``(S,)``: the differential entropy of the squashed Gaussian (what
        ``-log pi`` in SAC's target averages to); and, when the agent filters its target
        (``filter_taps > 0``), ``filtered`` ``(S, A)``: ``E[sum_t c_t w(tanh(u + std
        unit_t))]``, the grid weights of the filtered next-state value, and ``filter``
        ``(S, A, A)``: the grid filter ``H_s[a, :] = E[w_a(x) f(x)] / pi_s(a)`` with
        ``pi_s^T H_s = filtered_s`` (rows sum to 1).
    """
    from .filter import filter_taps

    S, shape = mdp.n_states, tuple(mdp.action_shape or (mdp.n_actions,))
    d = len(shape)
    mean, log_std = agent.actor(torch.eye(S))
    mean, std = mean.double().numpy(), log_std.exp().double().numpy()
    z, wz = _nodes(n_nodes if d == 1 else min(n_nodes, _PRODUCT_NODES))
    lift = TabularMDPEnv(mdp)
    # per-axis entropy: Gaussian entropy plus E[log(1 - tanh(u)^2)] (the squashing)
    u = mean[:, :, None] + std[:, :, None] * z                       # (S, d, n)
    log_det = 2.0 * (math.log(2.0) - u - np.logaddexp(0.0, -2.0 * u))
    entropy = (0.5 * math.log(2 * math.pi * math.e) + np.log(std)).sum(1) + (
        log_det @ wz).sum(1)
    # tensor quadrature over the d axes (d = 1 or 2 in practice)
    grids = np.meshgrid(*([np.arange(z.size)] * d), indexing="ij")
    idx = np.stack([g.ravel() for g in grids], axis=-1)              # (N, d)
    weight = np.prod(wz[idx], axis=1)                                 # (N,)
    keep = weight > 1e-18 * weight.max()
    idx, weight = idx[keep], weight[keep] / weight[keep].sum()
    taps = getattr(agent.config, "filter_taps", 0) if taps is None else int(taps)
    unit, coef = filter_taps(taps, d) if taps else (np.zeros((1, d)), np.ones(1))
    out = dict(policy=np.empty((S, mdp.n_actions)), entropy=entropy)
    if taps:
        out["filtered"] = np.empty((S, mdp.n_actions))
        out["filter"] = np.empty((S, mdp.n_actions, mdp.n_actions))
    for s in range(S):
        us = mean[s] + std[s] * z[idx]                                # (N, d)
        w0 = _weights(lift, np.tanh(us), d)                            # (N, A)
        pi = weight @ w0
        out["policy"][s] = pi
        if taps:
            f = sum(c * _weights(lift, np.tanh(us + std[s] * t), d)
                    for t, c in zip(unit, coef, strict=True))
            out["filtered"][s] = weight @ f
            joint = (w0 * weight[:, None]).T @ f                       # (A, A)
            H = np.where(pi[:, None] > 0, joint / np.where(pi > 0, pi, 1.0)[:, None],
                         np.eye(mdp.n_actions))
            out["filter"][s] = H
    return out


def _weights(lift: TabularMDPEnv, x: np.ndarray, d: int) -> np.ndarray:
    return lift.grid_weights(x[:, 0] if d == 1 else x)


def agent_target(trainer, *, n_nodes: int = QUADRATURE_NODES):
    """The tabular target the agent applies: ``"classic"`` for the plain target, the
    state-dependent ``(S, A, A)`` grid filter its sinc taps implement otherwise (a
    :class:`~fourier_sac.targets.Target` usable as ``solve_fixed_point(..., target=...)``).

    The filter shifts the actor's pre-squash sample by ``std(s') unit_t`` (its own std at
    each state) and maps the shifted actions onto the grid by the lift's interpolation;
    ``H_s[a, :]`` is the mean filtered weight vector of the actions the lift assigns to
    grid point ``a``, so ``pi_s^T H_s`` is exactly the filtered next-state weights.
    """
    from ..targets import Target

    cfg = trainer.config
    if not cfg.filter_taps:
        return "classic"
    grid = actor_on_grid(trainer.agent, _lift(trainer).mdp, n_nodes=n_nodes)
    return Target("filtered", grid["filter"], label=f"agent sinc K={cfg.filter_taps}")


def buffer_moments(trainer) -> dict:
    """The replay buffer's interpolation moments per state: what the TD update averages.

    Returns
    -------
    dict
        ``gram`` ``(S, A, A)``: ``W_s = mean of w(x) w(x)^T`` over the buffer's transitions
        from ``s``; ``next`` ``(S, A, S)``: ``mean of w(x) e_{s'}^T`` (the empirical
        next states); ``reward`` ``(S, A)``: ``mean of w(x) r``; ``counts`` ``(S,)``: the
        transitions from each state.
    """
    lift = _lift(trainer)
    mdp = lift.mdp
    buf = trainer.buffer
    n = len(buf)
    states = buf.obs[:n].argmax(axis=1)
    nxt = buf.next_obs[:n].argmax(axis=1)
    w = _weights(lift, buf.actions[:n].astype(float), mdp.n_action_dims)
    S, A = mdp.n_states, mdp.n_actions
    counts = np.bincount(states, minlength=S).astype(float)
    gram = np.zeros((S, A, A))
    np.add.at(gram, states, w[:, :, None] * w[:, None, :])
    joint = np.zeros((S, A, S))
    for s in range(S):  # per state: (A, S) of w and the one-hot next state
        rows = states == s
        joint[s] = w[rows].T @ np.eye(S)[nxt[rows]]
    reward = np.zeros((S, A))
    np.add.at(reward, states, w * buf.rewards[:n, None].astype(float))
    scale = np.maximum(counts, 1.0)
    return dict(gram=gram / scale[:, None, None], next=joint / scale[:, None, None],
                reward=reward / scale[:, None], counts=counts)


def buffer_gram(trainer) -> tuple[np.ndarray, np.ndarray]:
    """``(W_s (S, A, A), counts (S,))`` of :func:`buffer_moments`."""
    m = buffer_moments(trainer)
    return m["gram"], m["counts"]


def linear_fixed_point(mdp, basis, moments, policy: np.ndarray, entropy: np.ndarray,
                       temperature: float, target="classic", *, discount: float | None = None,
                       population: bool = False) -> np.ndarray:
    """The expected-TD fixed point of a linear critic on a lift; returns ``omega`` ``(S, K)``.

    Parameters
    ----------
    mdp : TabularMDP
    basis : FourierBasis
    moments : dict or (S, A, A) ndarray
        :func:`buffer_moments`, or just the second moments ``W_s`` (then the population
        transitions and rewards are used).
    policy : (S, A) ndarray
        The actor on the grid (:func:`actor_on_grid`).
    entropy : (S,) ndarray
        The actor's differential entropy.
    temperature : float
    target : "classic", "bandlimited", or a Target / (A, A) / (S, A, A) filter
    discount : float, optional
        The agent's discount (default the MDP's).
    population : bool
        Use the MDP's transitions and expected rewards with the buffer's ``W_s``
        (``W_s P_s``, ``W_s r_s``) instead of the buffer's empirical next states and
        rewards: the fixed point the critic approaches as the buffer grows. The default is
        the fixed point of the buffer itself, which SGD on it converges to.

    Raises
    ------
    SingularSystemError
        If a state's Gram block ``phi^T W_s phi`` is singular (too few distinct actions
        in the buffer there) or the system is.
    """
    from .._linalg import SingularSystemError
    from ..targets import Target

    S, A, K = mdp.n_states, mdp.n_actions, basis.n_columns
    phi = basis.matrix
    if not isinstance(moments, dict):
        moments, population = dict(gram=np.asarray(moments, dtype=float)), True
    gram = moments["gram"]
    tgt = Target.parse(target, S, A, policy=policy, grid=mdp.grid,
                       action_shape=mdp.action_shape)
    G = tgt.action_map(basis, S)                                       # (S, A, K)
    g = np.einsum("sa,sak->sk", policy, G)                             # next-state features
    gamma = mdp.discount if discount is None else float(discount)
    if population:
        P = mdp.to_dense().transitions                                 # (S, A, S)
        nxt = gram @ P                                                 # W_s P_s
        rew = np.einsum("sab,sb->sa", gram, mdp.rewards)               # W_s r_s
    else:
        nxt, rew = moments["next"], moments["reward"]
    M = np.zeros((S * K, S * K))
    b = np.zeros(S * K)
    for s in range(S):
        rows = slice(s * K, (s + 1) * K)
        V = phi.T @ gram[s] @ phi
        if np.linalg.matrix_rank(V) < K:
            raise SingularSystemError(f"the buffer's Gram block at state {s} is singular "
                                      "(too few distinct actions there for the basis)")
        M[rows, rows] += V
        coupling = gamma * (phi.T @ nxt[s])                            # (K, S)
        M[rows] -= (coupling[:, :, None] * g[None, :, :]).reshape(K, S * K)
        b[rows] = phi.T @ (rew[s] + gamma * temperature * (nxt[s] @ entropy))
    try:
        omega = np.linalg.solve(M, b)
    except np.linalg.LinAlgError:
        raise SingularSystemError("the linear critic's fixed-point system is singular") from None
    return omega.reshape(S, K)


def _distance(omega, ref, phi, gram, low: int, weights=None) -> tuple[float, float, float]:
    """Relative buffer-norm distance ``|| q - q* ||_W / || q* ||_W`` (``q = phi omega``,
    ``||q||_W^2 = sum_s c_s q_s^T W_s q_s`` with ``c_s`` the buffer's share of state ``s``,
    ``weights``; equal shares if omitted), and its low- and high-band parts."""
    c = np.ones(gram.shape[0]) if weights is None else np.asarray(weights, dtype=float)

    def norm2(x):
        q = x @ phi.T
        return float(np.einsum("s,sa,sab,sb->", c, q, gram, q))

    scale = math.sqrt(max(norm2(ref), 1e-300))
    diff = omega - ref
    lo, hi = diff.copy(), diff.copy()
    lo[:, low:] = 0.0
    hi[:, :low] = 0.0
    return (math.sqrt(max(norm2(diff), 0.0)) / scale, math.sqrt(max(norm2(lo), 0.0)) / scale,
            math.sqrt(max(norm2(hi), 0.0)) / scale)


def linear_crosscheck(config, *, every: int = 1000, out: str | os.PathLike | None = None,
                      progress: bool = False) -> pd.DataFrame:
    """Train a ``fourier-linear`` agent with its actor frozen and compare its ``omega`` with
    the predicted fixed points along training.

    Parameters
    ----------
    config : SACConfig
        A ``tabular:`` environment and ``critic="fourier-linear"``; the actor is frozen
        (``freeze_actor`` is set) and the temperature fixed at ``config.alpha``.
    every : int
        Steps between rows (after ``learning_starts``).
    out : path, optional
        Run directory of the trainer (checkpoints, resumable).
    progress : bool
        One line per row on stderr.

    Returns
    -------
    pandas.DataFrame
        Columns :data:`CROSSCHECK_COLUMNS`: ``rel_error`` the relative buffer-norm distance
        of the learned ``omega`` (the twin critics are equal) to the predicted fixed point
        of the agent's own target (:func:`agent_target`) under the buffer's second moments
        (:func:`buffer_gram`), ``rel_error_low`` / ``_high`` its parts in the low and high
        bands; ``rel_error_classic``, ``rel_error_bandlimited`` (the ideal low pass) and
        ``rel_error_filtered`` (the agent's sinc filter, also for a plain agent) the same
        distances to those targets' fixed points; ``predicted`` the target the agent
        applies.
    """
    import sys

    from .runner import Trainer

    if config.critic != "fourier-linear":
        raise ValidationError(f"critic must be 'fourier-linear' for the linear cross-check, "
                              f"got {config.critic!r}")
    if not config.freeze_actor:
        config = config.replace(freeze_actor=True)
    if config.autotune:
        config = config.replace(autotune=False)
    every = int(every)
    if every < 1:
        raise ValidationError(f"every must be >= 1, got {every}")
    trainer = Trainer(config, out)
    lift = _lift(trainer)
    mdp = lift.mdp
    basis = trainer.agent.critic.basis
    # the actor never changes: one quadrature, with the agent's filter (what agent_target
    # returns) or, for a plain agent, the K = 3 filter it would apply (rel_error_filtered)
    grid = actor_on_grid(trainer.agent, mdp, taps=config.filter_taps or 3)
    own = "filtered" if config.filter_taps else "classic"
    targets = {"classic": "classic", "bandlimited": "bandlimited",
               "filtered": grid["filter"]}
    rows = []
    rows_file = None if out is None else Path(out) / "crosscheck_rows.json"
    if rows_file is not None and rows_file.exists():
        # a resumed run: the rows up to its checkpoint were computed before; the trainer
        # restarts from that checkpoint and recomputes the later ones exactly. They were
        # taken every `every` steps: a resume at another spacing would mix two tables.
        saved = json.loads(rows_file.read_text())
        if isinstance(saved, dict):
            if saved.get("every") != every:
                raise ValidationError(
                    f"every: {out} holds a run evaluated every {saved.get('every')} steps, "
                    f"not {every}; resume it with the same spacing, or start the new one "
                    "in another folder")
            saved = saved["rows"]
        rows = [r for r in saved if r["step"] <= trainer.step]
    for _ in _train_in_stretches(trainer, config, every):
        moments = buffer_moments(trainer)
        gram = moments["gram"]
        share = moments["counts"] / moments["counts"].sum()
        omega = trainer.agent.critic.omega.detach().double().numpy().mean(axis=0)
        row = dict(step=trainer.step, predicted=own, buffer_size=len(trainer.buffer))
        for name, tgt in targets.items():
            ref = linear_fixed_point(mdp, basis, moments, grid["policy"], grid["entropy"],
                                     config.alpha, tgt, discount=config.discount)
            total, low, high = _distance(omega, ref, basis.matrix, gram, basis.n_low, share)
            row[f"rel_error_{name}"] = total
            if name == own:
                row.update(rel_error=total, rel_error_low=low, rel_error_high=high)
                pop = linear_fixed_point(mdp, basis, moments, grid["policy"],
                                         grid["entropy"], config.alpha, tgt,
                                         discount=config.discount, population=True)
                row["rel_error_population"] = _distance(omega, pop, basis.matrix, gram,
                                                        basis.n_low, share)[0]
                row["buffer_vs_population"] = _distance(ref, pop, basis.matrix, gram,
                                                        basis.n_low, share)[0]
        rows.append(row)
        if rows_file is not None:
            tmp = rows_file.with_suffix(".tmp")
            tmp.write_text(json.dumps(dict(every=every, rows=rows)))
            os.replace(tmp, rows_file)
        if progress:
            print(f"[crosscheck] step {trainer.step}: rel_error {row['rel_error']:.4f}",
                  file=sys.stderr, flush=True)
    return pd.DataFrame(rows).reindex(columns=list(CROSSCHECK_COLUMNS))



def refit_on_buffer(trainer, n_updates: int, seed: int) -> np.ndarray:
    """Fit a fresh ``fourier-linear`` critic by ``n_updates`` SAC updates on the trainer's
    buffer as it is now (frozen), the actor frozen too, minibatches drawn with ``seed``;
    returns its ``omega`` ``(S, K)``.

    Runs on the same data differ only by their SGD noise, so their spread measures it:
    :func:`linear_fixed_point` of :func:`buffer_moments` is their common target.
    """
    from .sac import SACAgent

    lift = _lift(trainer)
    mdp = lift.mdp
    cfg = trainer.config.replace(seed=int(seed), steps=int(n_updates) + 1,
                                 learning_starts=1, freeze_actor=True, autotune=False)
    agent = SACAgent(mdp.n_states, mdp.n_action_dims, cfg, mdp=mdp)
    agent.actor.load_state_dict(trainer.agent.actor.state_dict())
    buf = trainer.buffer
    saved = buf.rng
    buf.rng = np.random.default_rng([int(seed), 99])
    try:
        for _ in range(int(n_updates)):
            agent.update(buf.sample(cfg.batch_size))
    finally:
        buf.rng = saved
    return agent.critic.omega.detach().double().numpy().mean(axis=0)


#: Columns of :func:`mlp_crosscheck`'s table.
MLP_CROSSCHECK_COLUMNS = ("step", "variant", "rel_error_predicted", "rel_error_exact",
                          "predicted_vs_exact", "high_fraction_learned",
                          "high_fraction_predicted", "high_fraction_exact", "temperature",
                          "cutoff")


def _train_in_stretches(trainer, config, every: int):
    """Train to every ``every``-th step after ``learning_starts`` (and the last), yielding
    after each stretch; the steps a resumed trainer has already passed are skipped."""
    marks = list(range(config.learning_starts + every, config.steps + 1, every))
    if not marks or marks[-1] != config.steps:
        marks.append(config.steps)
    for mark in marks:
        if mark > trainer.step:
            trainer.run(until=mark)
            yield mark


def _grid_norm(q, density) -> float:
    return math.sqrt(float((density * q**2).sum()))


def mlp_crosscheck(config, *, every: int = 2000, cutoff: int = 2, out=None,
                   progress: bool = False) -> pd.DataFrame:
    """Train a normal (MLP-critic) SAC agent on a lift and measure, along training, how far
    its critic is from what the linear theory predicts for it.

    At every ``every`` steps: the learned critic on the grid (the minimum of the twin
    critics, as in the target), the *predicted* critic, i.e. the fixed point of the
    agent's own target (:func:`agent_target` of the current actor: the plain target, or
    the grid filter its sinc taps implement) under the buffer's moments
    (:func:`buffer_moments`) with a complete basis (every critic on the grid is
    representable, as for a large network), and the exact soft Q of the current actor
    with its differential entropy. Distances are relative ``N``-norms on the grid with the
    buffer's first moments ``n(s, a)``; the band energies use a DFT/DCT basis with
    ``cutoff``.

    Returns
    -------
    pandas.DataFrame
        Columns :data:`MLP_CROSSCHECK_COLUMNS`; ``rel_error_predicted`` is
        ``|q_learned - q_predicted|_N / |q_predicted|_N``, ``rel_error_exact`` the same
        against the exact soft Q, ``predicted_vs_exact`` the prediction's own distance to
        it (zero for the plain target on an infinite buffer; the sinc filter's bias
        otherwise), ``high_fraction_*`` the share of each critic's energy above the
        cutoff.
    """
    import sys

    from ..basis import FourierBasis
    from ..bellman import exact_soft_q
    from .crosscheck import continuous_entropy_mdp, critic_on_grid
    from .runner import Trainer
    from .sac import linear_critic_basis

    if config.critic != "mlp":
        raise ValidationError(f"critic must be 'mlp' for this cross-check, got "
                              f"{config.critic!r}")
    every = int(every)
    if every < 1:
        raise ValidationError(f"every must be >= 1, got {every}")
    trainer = Trainer(config, out)
    mdp = _lift(trainer).mdp
    agent_mdp = mdp
    if not np.isclose(mdp.discount, config.discount):  # the agent's discount is the truth
        from ..mdp import TabularMDP

        agent_mdp = TabularMDP(mdp.transitions, mdp.rewards, config.discount, mdp.initial,
                               mdp.grid, mdp.action_shape)
    complete = linear_critic_basis(mdp, config.replace(cutoff=0, max_frequency=0))
    shape = mdp.action_shape if mdp.n_action_dims > 1 else mdp.n_actions
    bands = FourierBasis.complete(shape, cutoff, FourierBasis.kind_for(mdp.grid))
    rows = []
    for _ in _train_in_stretches(trainer, config, every):
        agent = trainer.agent
        alpha = float(agent.alpha)
        grid = actor_on_grid(agent, mdp)
        moments = buffer_moments(trainer)
        density = np.einsum("sab->sa", moments["gram"]) * moments["counts"][:, None]
        density = density / density.sum()
        target = grid["filter"] if config.filter_taps else "classic"
        try:
            omega = linear_fixed_point(mdp, complete, moments, grid["policy"],
                                       grid["entropy"], alpha, target,
                                       discount=config.discount)
            predicted = omega @ complete.matrix.T
        except ValidationError:
            predicted = np.full((mdp.n_states, mdp.n_actions), np.nan)
        corrected = continuous_entropy_mdp(agent_mdp, grid["policy"], grid["entropy"], alpha)
        exact = exact_soft_q(corrected, grid["policy"], alpha)
        learned = critic_on_grid(agent, mdp)

        def rel(a, b, density=density):
            return _grid_norm(a - b, density) / max(_grid_norm(b, density), 1e-300)

        def high(q):
            lo, hi = bands.band_energy(q)
            return float(hi.sum() / (lo.sum() + hi.sum()))

        rows.append(dict(step=trainer.step, variant=config.label,
                         rel_error_predicted=rel(learned, predicted),
                         rel_error_exact=rel(learned, exact),
                         predicted_vs_exact=rel(predicted, exact),
                         high_fraction_learned=high(learned),
                         high_fraction_predicted=high(predicted),
                         high_fraction_exact=high(exact), temperature=alpha, cutoff=cutoff))
        if progress:
            r = rows[-1]
            print(f"[{config.label}] step {trainer.step}: to prediction "
                  f"{r['rel_error_predicted']:.3f}, to exact {r['rel_error_exact']:.3f}",
                  file=sys.stderr, flush=True)
    return pd.DataFrame(rows).reindex(columns=list(MLP_CROSSCHECK_COLUMNS))
