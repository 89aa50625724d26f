"""Soft policy iteration with projected (or exact) policy evaluation.

Each iteration evaluates the current policy with a critic (the exact soft ``Q^pi``, or a
projected fixed point with the classic, band-limited, filtered or low-resolution
target) and improves it to the Boltzmann policy of that critic, optionally mixed with
an exploration floor. With the exact evaluator this is Newton's method on the soft
Bellman equation and reaches the soft optimum; with a projected evaluator it may
converge elsewhere, cycle, or hit a singular target, and each outcome is reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._lazy import pandas as pd
from .._linalg import SingularSystemError
from .._repr import one_line
from .._validation import check_int, check_temperature
from ..basis import FourierBasis
from ..bellman import exact_soft_q, exact_soft_v
from ..errors import ValidationError
from ..fixed_point import solve_fixed_point
from ..mdp import TabularMDP
from ..policies import boltzmann_policy, mix_policy, uniform_policy
from ..targets import Target

__all__ = ["soft_policy_iteration", "SoftPolicyIteration", "EVALUATORS", "cycle_length"]

#: Named evaluators; a filter array or a :class:`~fourier_sac.Target` is also accepted.
EVALUATORS = ("exact", "classic", "bandlimited", "lowres")


@dataclass(frozen=True, eq=False)
class SoftPolicyIteration:
    """Result of :func:`soft_policy_iteration`.

    Attributes
    ----------
    policy : (S, A) ndarray
        The last policy.
    policies : list of (S, A) ndarrays
        Every iterate, starting with the uniform policy.
    status : {"converged", "cycle", "singular", "diverged", "max_iter"}
    cycle_length : int or None
    history : pandas.DataFrame
        One row per iterate: ``iteration``, ``soft_return`` (the true soft return
        ``sum_s mu(s) V^pi(s)`` of that iterate), ``policy_change`` (max absolute change
        from the previous iterate), ``evaluator``.
    """

    policy: np.ndarray
    policies: list
    status: str
    cycle_length: int | None
    history: pd.DataFrame

    def __repr__(self) -> str:
        S, A = self.policy.shape
        h = self.history
        last = {"soft_return": h["soft_return"].iloc[-1]} if len(h) and "soft_return" in h else {}
        return one_line(self, status=self.status, iterates=len(self.policies), n_states=S,
                        n_actions=A, cycle_length=self.cycle_length, **last)


def cycle_length(policies: list, tol: float) -> int | None:
    """Length of the cycle the last iterate closes: ``k >= 2`` with ``pi_t == pi_{t-k}``.

    Examples
    --------
    >>> a, b = np.array([[1.0, 0.0]]), np.array([[0.0, 1.0]])
    >>> cycle_length([a, b, a], 1e-12), cycle_length([a, b], 1e-12)
    (2, None)
    """
    last = policies[-1]
    for back in range(2, len(policies)):
        if np.abs(last - policies[-1 - back]).max() < tol:
            return back
    return None


def _evaluate(mdp, pi, temperature, evaluator, basis, density):
    if isinstance(evaluator, str) and evaluator == "exact":
        return exact_soft_q(mdp, pi, temperature)
    dens = None if isinstance(density, str) and density == "on-policy" else density
    if isinstance(evaluator, str) and evaluator == "lowres":
        return solve_fixed_point(mdp, pi, basis.low_band(), temperature, "classic", dens).q
    return solve_fixed_point(mdp, pi, basis, temperature, evaluator, dens).q


def soft_policy_iteration(mdp: TabularMDP, temperature: float, evaluator="exact",
                          basis: FourierBasis | None = None, *, density="on-policy",
                          floor: float = 0.0, max_iter: int = 50, tol: float = 1e-10,
                          initial_policy: np.ndarray | None = None) -> SoftPolicyIteration:
    """Soft policy iteration from the uniform policy.

    Parameters
    ----------
    mdp : TabularMDP
    temperature : float, > 0 for a Boltzmann improvement (0 gives greedy improvement)
    evaluator : {"exact", "classic", "bandlimited", "lowres"}, filter array or Target
        How each policy is evaluated: the exact soft ``Q^pi`` or a projected fixed point
        (``"lowres"``: the classic target on the low band alone).
    basis : FourierBasis, required unless ``evaluator="exact"``
    density : "on-policy" or (S, A) ndarray
        Weighting of the projected evaluation (on-policy: each iterate's own stationary
        density).
    floor : float in [0, 1]
        Exploration floor mixed into every improved policy.
    max_iter : int
    tol : float
        Convergence when the policy changes by less than ``tol`` (max abs).

    Returns
    -------
    SoftPolicyIteration

    Examples
    --------
    >>> import fourier_sac as fs
    >>> mdp = fs.garnet(8, 6, rng=0)
    >>> spi = soft_policy_iteration(mdp, 0.5)
    >>> vi = fs.soft_value_iteration(mdp, 0.5)
    >>> spi.status, bool(np.abs(spi.policy - vi.policy).max() < 1e-8)
    ('converged', True)
    """
    temperature = check_temperature(temperature)
    max_iter = check_int(max_iter, "max_iter", minimum=1)
    floor = float(floor)
    if not 0.0 <= floor <= 1.0:
        raise ValidationError(f"floor must lie in [0, 1], got {floor}")
    if not (isinstance(evaluator, str) and evaluator == "exact"):
        if basis is None:
            raise ValidationError(f"evaluator {evaluator!r} needs a basis")
        if isinstance(evaluator, str) and evaluator not in EVALUATORS:
            raise ValidationError(f"evaluator must be one of {EVALUATORS}, a filter array or a "
                             f"Target, got {evaluator!r}")
        if not isinstance(evaluator, str):
            evaluator = Target.parse(evaluator, mdp.n_states, mdp.n_actions)
    name = evaluator if isinstance(evaluator, str) else evaluator.name
    pi = (uniform_policy(mdp.n_states, mdp.n_actions) if initial_policy is None
          else np.asarray(initial_policy, dtype=float))
    policies = [pi]
    rows = []
    status, cycle = "max_iter", None

    def record(k, p, change):
        ret = float(mdp.initial @ exact_soft_v(mdp, p, temperature))
        rows.append(dict(iteration=k, soft_return=ret, policy_change=change, evaluator=name))

    record(0, pi, np.nan)
    for k in range(1, max_iter + 1):
        try:
            q = _evaluate(mdp, pi, temperature, evaluator, basis, density)
        except SingularSystemError:
            status = "singular"
            break
        if not np.all(np.isfinite(q)) or np.abs(q).max() > 1e12:
            status = "diverged"
            break
        new = boltzmann_policy(q, temperature)
        if floor > 0:
            new = mix_policy(new, floor)
        change = float(np.abs(new - pi).max())
        policies.append(new)
        record(k, new, change)
        if change < tol:
            status = "converged"
            pi = new
            break
        pi = new
        cycle = cycle_length(policies, tol)
        if cycle is not None:
            status = "cycle"
            break
    return SoftPolicyIteration(pi, policies, status, cycle, pd.DataFrame(rows))
