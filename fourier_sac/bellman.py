"""Exact tabular soft-Bellman quantities: the ground truth of every projected solver.

Convention (paper_appendix.md, section 2, "The entropy term's sign"):
``T q = r + discount * P_pi (q - Omega)`` with ``Omega(s, a) = temperature * log pi(a|s) <= 0``,
so that
``(P_pi Omega)(s, a) = -temperature * E_{s'}[H(pi(.|s'))]``. The entropy is always
computed with ``0 log 0 = 0``, never from ``log pi``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.special import logsumexp

from ._linalg import solve_linear
from ._repr import one_line
from ._validation import (
    check_critic,
    check_int,
    check_mdp,
    check_policy,
    check_real,
    check_temperature,
)
from .errors import ValidationError
from .mdp import TabularMDP, block_state_rows
from .policies import boltzmann_policy, entropy

__all__ = [
    "soft_reward",
    "soft_bellman",
    "exact_soft_v",
    "exact_soft_q",
    "soft_optimal_bellman",
    "soft_value_iteration",
    "soft_optimal_policy",
    "SoftValueIteration",
    "soft_state_value",
]


def soft_reward(mdp: TabularMDP, policy: np.ndarray, temperature: float) -> np.ndarray:
    """``r - discount * P_pi Omega = r + discount * temperature * E_{s'}[H(s')]``, (S, A)."""
    temperature = check_temperature(temperature)
    pi = check_policy(policy, mdp.n_states, mdp.n_actions)
    if temperature == 0.0:
        return mdp.rewards.copy()
    return mdp.rewards + mdp.discount * temperature * mdp.expect_next(entropy(pi))


def soft_bellman(mdp: TabularMDP, policy: np.ndarray, temperature: float, q: np.ndarray):
    """The soft Bellman operator ``T q = r + discount * E[sum_a' pi (q - Omega)]``, (S, A).

    Examples
    --------
    >>> from fourier_sac.generators import garnet
    >>> mdp = garnet(6, 4, rng=0)
    >>> pi = np.full((6, 4), 0.25)
    >>> q = exact_soft_q(mdp, pi, 0.5)
    >>> float(np.abs(soft_bellman(mdp, pi, 0.5, q) - q).max()) < 1e-10
    True
    """
    pi = check_policy(policy, mdp.n_states, mdp.n_actions)
    temperature = check_temperature(temperature)
    q = check_critic(q, mdp.n_states, mdp.n_actions)
    v = (pi * q).sum(axis=1) + temperature * entropy(pi)
    return mdp.rewards + mdp.discount * mdp.expect_next(v)


def _check_values_finite(v: np.ndarray, mdp, temperature: float) -> np.ndarray:
    """``v`` if finite, else the one-line report that the values overflow."""
    if not np.isfinite(v).all():
        r = float(np.abs(mdp.rewards).max())
        raise ValidationError(
            f"the soft values overflow the float range (rewards up to {r:.3g}, temperature "
            f"{temperature:g}, discount {mdp.discount:g}: values about max|r| / (1 - "
            "discount)); rescale the rewards or the temperature")
    return v


def exact_soft_v(mdp: TabularMDP, policy: np.ndarray, temperature: float) -> np.ndarray:
    """Soft state value ``V^pi``, (S,), from the ``S x S`` system.

    ``(I - discount * P_pi) V = pi . r + temperature * H``; never an ``SA x SA`` system.
    """
    check_mdp(mdp)
    pi = check_policy(policy, mdp.n_states, mdp.n_actions)
    temperature = check_temperature(temperature)
    S = mdp.n_states
    Ppi = mdp.state_matrix(pi)
    Id = sp.identity(S, format="csr") if sp.issparse(Ppi) else np.eye(S)
    rhs = (pi * mdp.rewards).sum(axis=1) + temperature * entropy(pi)
    with np.errstate(over="ignore", invalid="ignore"):
        v, _ = solve_linear(Id - mdp.discount * Ppi, rhs, "I - discount * P_pi")
    return _check_values_finite(v, mdp, temperature)


def exact_soft_q(mdp: TabularMDP, policy: np.ndarray, temperature: float) -> np.ndarray:
    """Soft action value ``Q^pi = r + discount * E_{s'}[V^pi(s')]``, (S, A).

    Parameters
    ----------
    mdp : TabularMDP
    policy : (S, A) ndarray
    temperature : float, >= 0 (0 gives the ordinary ``Q^pi``)

    Returns
    -------
    (S, A) ndarray

    Examples
    --------
    One state, one action: ``q = r / (1 - discount)``.

    >>> mdp = TabularMDP(np.ones((1, 1, 1)), np.array([[2.0]]), 0.5)
    >>> exact_soft_q(mdp, np.ones((1, 1)), 0.0)
    array([[4.]])
    """
    v = exact_soft_v(mdp, policy, temperature)
    with np.errstate(over="ignore", invalid="ignore"):
        q = mdp.rewards + mdp.discount * mdp.expect_next(v)
    return _check_values_finite(q, mdp, temperature)


def soft_state_value(q: np.ndarray, temperature: float) -> np.ndarray:
    """``temperature * logsumexp(q / temperature)`` per state (the max at temperature 0), (S,).

    Shifted by the row maximum, so tiny temperatures give the max instead of overflowing.

    Examples
    --------
    >>> soft_state_value(np.array([[0.0, 1.0]]), 0.0)
    array([1.])
    >>> soft_state_value(np.array([[0.0, 0.0]]), 1.0)
    array([0.69314718])
    """
    qmax = q.max(axis=1)
    if temperature == 0.0:
        return qmax
    # Shifted so that tiny temperatures give -inf (not overflow) away from the maximum.
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        z = (q - qmax[:, None]) / temperature
    z = np.where(q == qmax[:, None], 0.0, np.nan_to_num(z, nan=-np.inf))
    return qmax + temperature * logsumexp(z, axis=1)


def soft_optimal_bellman(mdp: TabularMDP, temperature: float, q: np.ndarray) -> np.ndarray:
    """``(T* q)(s, a) = r + discount * E_{s'}[temperature * logsumexp(q(s', .) / temperature)]``."""
    temperature = check_temperature(temperature)
    q = check_critic(q, mdp.n_states, mdp.n_actions)
    return mdp.rewards + mdp.discount * mdp.expect_next(soft_state_value(q, temperature))


@dataclass(frozen=True, eq=False)
class SoftValueIteration:
    """Result of :func:`soft_value_iteration`.

    Attributes
    ----------
    q : (S, A) ndarray
        Optimal soft action value ``Q*``.
    v : (S,) ndarray
        ``V*(s) = temperature * logsumexp(Q*(s, .) / temperature)``.
    policy : (S, A) ndarray
        The soft-optimal (Boltzmann) policy.
    iterations : int
    residual : float
        ``max |T* q - q|``.
    method : str
    """

    q: np.ndarray
    v: np.ndarray
    policy: np.ndarray
    iterations: int
    residual: float
    method: str

    def __repr__(self) -> str:
        S, A = self.q.shape
        return one_line(self, n_states=S, n_actions=A, method=self.method,
                        iterations=self.iterations, residual=self.residual)


def soft_value_iteration(mdp: TabularMDP, temperature: float, *, tol: float = 1e-10,
                         max_iter: int = 100_000, method: str = "newton",
                         q0: np.ndarray | None = None) -> SoftValueIteration:
    """The optimal soft ``Q*`` at a temperature.

    Parameters
    ----------
    mdp : TabularMDP
    temperature : float, >= 0 (0 gives the ordinary optimal ``Q*``)
    tol : float
        Target on the Bellman residual ``max |T* q - q|`` (relative to ``1 + max |q|``).
    max_iter : int
    method : {"newton", "value"}
        ``"value"``: plain fixed-point iteration of ``T*`` (a ``discount``-contraction).
        ``"newton"``: soft policy iteration, evaluating each Boltzmann policy exactly by an
        ``S x S`` solve; it is Newton's method on the smooth Bellman equation and
        converges quadratically, in a handful of iterations even at discount 0.99.
    q0 : (S, A) ndarray, optional
        Starting point (zeros by default).

    Raises
    ------
    RuntimeError
        If the residual target is not reached in ``max_iter`` iterations (the message
        gives the residual reached).

    Examples
    --------
    One state: ``V* = temperature * logsumexp(R / temperature) / (1 - discount)``.

    >>> from scipy.special import logsumexp
    >>> R = np.array([[0.0, 1.0, 2.0]])
    >>> mdp = TabularMDP(np.ones((1, 3, 1)), R, 0.9)
    >>> vi = soft_value_iteration(mdp, 0.5)
    >>> closed = 0.5 * logsumexp(R / 0.5) / (1 - 0.9)
    >>> bool(abs(vi.v[0] - closed) < 1e-9)
    True
    """
    temperature, max_iter, tol = _check_soft_iteration(mdp, temperature, max_iter, tol, method)
    S, A = mdp.n_states, mdp.n_actions
    q = None if q0 is None else check_critic(q0, S, A, "q0")
    if method == "newton":
        u, it, residual = _soft_newton(mdp, temperature, tol, max_iter, q)
        q, v, pi = _soft_optimal_blocks(mdp, u, temperature, keep_q=True)
        return SoftValueIteration(q, v, pi, it, residual, method)
    q = np.zeros((S, A)) if q is None else q
    residual = np.inf
    it = 0
    while it < max_iter:
        it += 1
        tq = soft_optimal_bellman(mdp, temperature, q)
        residual = float(np.abs(tq - q).max())
        scale = 1.0 + float(np.abs(tq).max())
        q = tq
        if residual <= tol * scale:
            break
    else:  # while-else: the loop ran out of iterations
        _no_convergence(method, max_iter, residual, tol)
    v = soft_state_value(q, temperature)
    return SoftValueIteration(q, v, boltzmann_policy(q, temperature), it, residual, method)


def soft_optimal_policy(mdp: TabularMDP, temperature: float, *, tol: float = 1e-10,
                        max_iter: int = 100_000) -> np.ndarray:
    """The soft-optimal (Boltzmann) policy, (S, A): :func:`soft_value_iteration`'s
    ``policy`` (Newton), holding no other ``(S, A)`` array (at temperature 0, two boolean
    ``(S, A)`` masks of the greedy supports).

    Soft policy iteration carries state values only (every iterate is
    ``q = r + discount E[u]`` for an ``S``-vector ``u``) and touches the transitions block
    by block (:meth:`TabularMDP.blocks`), so on a store
    (:class:`~fourier_sac.store.ChunkedMDP`) its memory is the policy, a few
    ``S``-vectors and the ``S x S`` chain ``P_pi``.

    Examples
    --------
    >>> from fourier_sac.generators import garnet
    >>> mdp = garnet(30, 8, rng=0)
    >>> pi = soft_optimal_policy(mdp, 0.5)
    >>> bool(np.abs(pi - soft_value_iteration(mdp, 0.5).policy).max() < 1e-12)
    True
    """
    temperature, max_iter, tol = _check_soft_iteration(mdp, temperature, max_iter, tol,
                                                       "newton")
    u, _, _ = _soft_newton(mdp, temperature, tol, max_iter, None)
    return _soft_optimal_blocks(mdp, u, temperature, keep_q=False)[2]


def _check_soft_iteration(mdp, temperature, max_iter, tol, method):
    check_mdp(mdp)
    temperature = check_temperature(temperature)
    max_iter = check_int(max_iter, "max_iter", minimum=1)
    tol = check_real(tol, "tol", low=0.0, low_open=True)
    if method not in ("newton", "value"):
        raise ValidationError(f"method must be 'newton' or 'value', got {method!r}")
    return temperature, max_iter, tol


def _no_convergence(method: str, max_iter: int, residual: float, tol: float):
    raise RuntimeError(
        f"soft_value_iteration ({method}) did not converge in {max_iter} iterations: "
        f"Bellman residual {residual:.3g} > tol {tol:.3g}"
    )


def _block_q(mdp, s0: int, s1: int, rows, u, q0) -> np.ndarray:
    """The iterate ``q`` on states ``s0 .. s1 - 1``: ``r + discount E[u]``, or the start
    ``q0`` (zeros when None) before the first evaluation (``u`` None)."""
    if u is None:
        return np.zeros((s1 - s0, mdp.n_actions)) if q0 is None else q0[s0:s1]
    e = np.asarray(rows @ u).reshape(s1 - s0, mdp.n_actions)
    with np.errstate(over="ignore", invalid="ignore"):
        return mdp.reward_rows(s0, s1) + mdp.discount * e


def _soft_newton(mdp, temperature: float, tol: float, max_iter: int, q0):
    """Soft policy iteration (Newton's method on the smooth Bellman equation) in state
    values: returns ``u`` with ``Q* = r + discount E[u]`` (``u = V*``), the iterations and
    the residual ``max |T* q - q|`` of the last iterate.

    Each iteration makes two passes over the transitions, block by block: the Boltzmann
    policy of ``q``, its chain ``P_pi`` and reward ``pi . r + temperature H``, and the
    state values ``lse(q)``; then ``T* q = r + discount E[lse(q)]`` for the residual. At
    temperature 0 a greedy policy met twice ends the policy steps (greedy policy
    iteration has converged) and value steps finish.
    """
    S, A = mdp.n_states, mdp.n_actions
    gamma = mdp.discount
    u, residual, it = None, np.inf, 0
    prev_support = None
    while it < max_iter:
        it += 1
        lse, rhs, chain = np.empty(S), np.empty(S), []
        support = np.empty((S, A), dtype=bool) if temperature == 0.0 else None
        for s0, s1, rows in mdp.blocks():
            q = _block_q(mdp, s0, s1, rows, u, q0)
            lse[s0:s1] = soft_state_value(q, temperature)
            pi = boltzmann_policy(q, temperature)
            rhs[s0:s1] = (pi * mdp.reward_rows(s0, s1)).sum(axis=1) + temperature * entropy(pi)
            chain.append(block_state_rows(pi, rows))
            if support is not None:
                support[s0:s1] = pi > 0      # a greedy policy: uniform on its support
        residual, top = 0.0, 0.0
        for s0, s1, rows in mdp.blocks():
            q = _block_q(mdp, s0, s1, rows, u, q0)
            tq = _block_q(mdp, s0, s1, rows, lse, None)
            gap = float(np.abs(tq - q).max())
            if not np.isfinite(gap):        # (max() of Python floats would drop a NaN)
                _check_values_finite(np.array([gap]), mdp, temperature)
            residual = max(residual, gap)
            top = max(top, float(np.abs(tq).max()))
        if residual <= tol * (1.0 + top):
            return lse, it, residual            # q* = T* q = r + discount E[lse(q)]
        if support is not None and prev_support is not None and np.array_equal(
                support, prev_support):
            u = lse                             # a value step: q <- T* q
            continue
        prev_support = support
        Ppi = (chain[0] if len(chain) == 1 else sp.vstack(chain, format="csr")
               if sp.issparse(chain[0]) else np.vstack(chain))
        Id = sp.identity(S, format="csr") if sp.issparse(Ppi) else np.eye(S)
        with np.errstate(over="ignore", invalid="ignore"):
            u, _ = solve_linear(Id - gamma * Ppi, rhs, "I - discount * P_pi")
        u = _check_values_finite(u, mdp, temperature)
    _no_convergence("newton", max_iter, residual, tol)


def _soft_optimal_blocks(mdp, u: np.ndarray, temperature: float, *, keep_q: bool):
    """``(Q*, V*, pi*)`` from ``u`` (``Q* = r + discount E[u]``), one pass block by block;
    ``Q*`` is None unless ``keep_q``."""
    S, A = mdp.n_states, mdp.n_actions
    q_all = np.empty((S, A)) if keep_q else None
    v, pi = np.empty(S), np.empty((S, A))
    for s0, s1, rows in mdp.blocks():
        q = _check_values_finite(_block_q(mdp, s0, s1, rows, u, None), mdp, temperature)
        v[s0:s1] = soft_state_value(q, temperature)
        pi[s0:s1] = boltzmann_policy(q, temperature)
        if keep_q:
            q_all[s0:s1] = q
    return q_all, v, pi
