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
from .mdp import TabularMDP
from .policies import boltzmann_policy, entropy

__all__ = [
    "soft_reward",
    "soft_bellman",
    "exact_soft_v",
    "exact_soft_q",
    "soft_optimal_bellman",
    "soft_value_iteration",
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
    check_mdp(mdp)
    temperature = check_temperature(temperature)
    max_iter = check_int(max_iter, "max_iter", minimum=1)
    tol = check_real(tol, "tol", low=0.0, low_open=True)
    if method not in ("newton", "value"):
        raise ValidationError(f"method must be 'newton' or 'value', got {method!r}")
    S, A = mdp.n_states, mdp.n_actions
    q = np.zeros((S, A)) if q0 is None else check_critic(q0, S, A, "q0")
    residual = np.inf
    prev_pi = None
    it = 0
    while it < max_iter:
        it += 1
        tq = soft_optimal_bellman(mdp, temperature, q)
        residual = float(np.abs(tq - q).max())
        scale = 1.0 + float(np.abs(tq).max())
        if residual <= tol * scale:
            q = tq
            break
        if method == "value":
            q = tq
        else:
            pi = boltzmann_policy(q, temperature)
            if prev_pi is not None and temperature == 0.0 and np.array_equal(pi, prev_pi):
                q = tq  # greedy policy iteration has converged; finish with value steps
            else:
                q = exact_soft_q(mdp, pi, temperature)
            prev_pi = pi
    else:  # while-else: the loop ran out of iterations
        raise RuntimeError(
            f"soft_value_iteration ({method}) did not converge in {max_iter} iterations: "
            f"Bellman residual {residual:.3g} > tol {tol:.3g}"
        )
    v = soft_state_value(q, temperature)
    return SoftValueIteration(q, v, boltzmann_policy(q, temperature), it, residual, method)
