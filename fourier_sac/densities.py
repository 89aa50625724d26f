"""State-action densities ``n(s, a)``: the diagonal of the paper's ``N``."""

from __future__ import annotations

import difflib
import numbers

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
import scipy.sparse.linalg as spla

from ._limits import DENSE_SOLVE_MAX
from ._linalg import SingularSystemError, solve_linear
from ._validation import (
    as_float_array,
    check_density,
    check_distribution,
    check_policy,
    check_real,
)
from .errors import ValidationError, ValidationTypeError
from .mdp import TabularMDP
from .policies import boltzmann_policy, mix_policy

__all__ = [
    "DENSITY_NAMES",
    "check_density_name",
    "behaviour_policy",
    "density_by_name",
    "state_chain",
    "stationary_state_distribution",
    "stationary_density",
    "discounted_density",
    "behaviour_density",
    "replay_density",
    "resolve_density",
    "density_norm",
]

#: Every density name, with what it is. ``None`` means ``"on-policy"``, and an (S, A)
#: array is accepted wherever a name is. :func:`density_by_name` builds them.
DENSITY_NAMES = {
    "on-policy": "the stationary density d(s) pi(a|s) of the evaluated policy",
    "discounted": "the policy's normalised discounted occupancy from mdp.initial",
    "mixed": "the stationary density of the policy mixed with a uniform floor `mixing`",
    "behaviour": "the stationary density of the broader policy pi^(1/behaviour_factor), "
                 "the Boltzmann policy at behaviour_factor times the temperature",
    "replay": "a replay buffer's: the mixture of the stationary densities of `replay_from` "
              "(default a geometric path of six policies from the uniform one to pi)",
}


def state_chain(mdp: TabularMDP, policy: np.ndarray):
    """The state chain ``P_pi[s, s'] = sum_a pi(a|s) p(s'|s, a)``, (S, S), sparse if the MDP is."""
    pi = check_policy(policy, mdp.n_states, mdp.n_actions)
    return mdp.state_matrix(pi)


def stationary_state_distribution(mdp: TabularMDP, policy: np.ndarray) -> np.ndarray:
    """The stationary distribution ``d`` of the state chain under ``policy``, (S,).

    Solves ``(I - P_pi^T + 1 1^T / S) d = 1 / S``, which is nonsingular exactly when the
    chain has a single closed class, and whose solution is then the stationary law.

    Raises
    ------
    ValueError
        If the chain has several closed classes (no unique stationary distribution).

    Examples
    --------
    >>> P = np.array([[[0.0, 1.0]], [[0.5, 0.5]]])   # S=2, A=1
    >>> mdp = TabularMDP(P, np.zeros((2, 1)), 0.9)
    >>> stationary_state_distribution(mdp, np.ones((2, 1))).round(6)
    array([0.333333, 0.666667])
    """
    pi = check_policy(policy, mdp.n_states, mdp.n_actions)
    return _stationary(mdp, pi)


def _power_stationary(PT, S: int, max_iter: int = 200):
    """Power iteration ``d <- P^T d``; returns ``d`` if it converged, else None.

    Cheap for the fast-mixing chains of random MDPs (tens of sparse products); slowly
    mixing or periodic chains fall through to a Krylov solve.
    """
    d = np.full(S, 1.0 / S)
    for _ in range(max_iter):
        dn = PT @ d
        dn /= dn.sum()
        if np.abs(dn - d).sum() < 1e-14:
            return dn
        d = dn
    return None


def _closed_classes(Ppi) -> int:
    """Number of closed communicating classes of a sparse chain (one means a unique law)."""
    n, labels = csgraph.connected_components(Ppi, directed=True, connection="strong")
    coo = Ppi.tocoo()
    leaving = labels[coo.row] != labels[coo.col]
    has_exit = np.zeros(n, bool)
    has_exit[labels[coo.row[leaving]]] = True
    return int(n - has_exit.sum())


def _several_classes(detail: str) -> SingularSystemError:
    # a SingularSystemError (a ValueError): the stationary system I - P_pi^T is singular
    return SingularSystemError(
        "policy's state chain has several closed classes, so its stationary distribution "
        f"is not unique ({detail}); use discounted_density instead"
    )


def _stationary(mdp: TabularMDP, pi: np.ndarray, chain=None) -> np.ndarray:
    """The stationary law of ``pi``'s state chain (``chain``, ``P_pi``, when the caller
    has it)."""
    S = mdp.n_states
    Ppi = mdp.state_matrix(pi) if chain is None else chain
    rhs = np.full(S, 1.0 / S)
    if sp.issparse(Ppi) and S > DENSE_SOLVE_MAX:
        classes = _closed_classes(Ppi)
        if classes > 1:
            raise _several_classes(f"{classes} closed classes")
        PT = Ppi.T      # (the CSC view: its products are twice as fast as a CSR copy's)
        d = _power_stationary(PT, S)
        if d is None:
            op = spla.LinearOperator((S, S), matvec=lambda x: x - PT @ x + x.sum() / S,
                                     dtype=float)
            try:
                d, _ = solve_linear(op, rhs, "the stationary system I - P_pi^T + 11^T/S",
                                    method="krylov")
                # slowly mixing chains are ill-conditioned: refine until d is stationary
                for _ in range(4):
                    if np.abs(PT @ d - d).sum() < 1e-14 * np.abs(d).sum():
                        break
                    e, _ = solve_linear(op, rhs - op @ d, "the stationary refinement",
                                        method="krylov")
                    d = d + e
                if np.abs(PT @ d - d).sum() >= 1e-12 * np.abs(d).sum():
                    raise SingularSystemError("the Krylov stationary law is not accurate")
            except SingularSystemError:
                # slowly mixing or periodic chains: a sparse LU of I - P_pi^T with one
                # balance equation replaced by the normalisation (chains fill in little)
                B = (sp.identity(S, format="csr") - PT).tolil()
                B[0, :] = np.ones(S)
                d, _ = solve_linear(B.tocsc(), np.eye(1, S, 0).ravel(),
                                    "the stationary system with sum(d) = 1", method="splu")
    else:
        Pd = Ppi.toarray() if sp.issparse(Ppi) else Ppi
        B = np.eye(S) - Pd.T + 1.0 / S
        try:
            d, _ = solve_linear(B, rhs, "the stationary system I - P_pi^T + 11^T/S",
                                method="dense")
        except SingularSystemError as exc:
            raise _several_classes(str(exc)) from exc
    if d.min() < -1e-8 * max(1.0, d.max()):
        raise ValidationError(
            f"stationary distribution came out negative (min {d.min():.3g}): the state chain is "
            "reducible or numerically degenerate"
        )
    d = np.clip(d, 0.0, None)
    return d / d.sum()


def stationary_density(mdp: TabularMDP, policy: np.ndarray) -> np.ndarray:
    """On-policy stationary state-action density ``d(s) pi(a|s)``, (S, A).

    Examples
    --------
    >>> P = np.full((3, 2, 3), 1 / 3)
    >>> mdp = TabularMDP(P, np.zeros((3, 2)), 0.9)
    >>> stationary_density(mdp, np.full((3, 2), 0.5)).sum()
    np.float64(1.0)
    """
    pi = check_policy(policy, mdp.n_states, mdp.n_actions)
    return _stationary(mdp, pi)[:, None] * pi


def discounted_density(mdp: TabularMDP, policy: np.ndarray, initial=None) -> np.ndarray:
    """Normalised discounted occupancy ``(1 - gamma) sum_t gamma^t Pr(s_t = s, a_t = a)``, (S, A).

    Starts from ``initial`` (default: the MDP's initial distribution). States never
    reached get zero density, which :func:`~fourier_sac.solve_fixed_point` rejects.
    """
    pi = check_policy(policy, mdp.n_states, mdp.n_actions)
    mu = mdp.initial if initial is None else check_distribution(initial, mdp.n_states,
                                                                 "initial")
    Ppi = mdp.state_matrix(pi)
    S = mdp.n_states
    Id = sp.identity(S, format="csr") if sp.issparse(Ppi) else np.eye(S)
    d, _ = solve_linear((Id - mdp.discount * Ppi.T), (1 - mdp.discount) * mu,
                        "I - discount * P_pi^T")
    d = np.clip(d, 0.0, None)
    return (d / d.sum())[:, None] * pi


def behaviour_density(mdp: TabularMDP, behaviour: np.ndarray) -> np.ndarray:
    """Stationary state-action density of a behaviour policy (off-policy learning)."""
    return stationary_density(mdp, check_policy(behaviour, mdp.n_states, mdp.n_actions,
                                                "behaviour"))


def replay_density(mdp: TabularMDP, policies, weights=None) -> np.ndarray:
    """A replay buffer's density: a mixture of the stationary densities of ``policies``.

    Parameters
    ----------
    policies : sequence of (S, A) ndarrays, or an (m, S, A) ndarray
    weights : (m,) array_like, optional
        Mixture weights (uniform by default), e.g. how long each policy was run.
    """
    pols = [check_policy(p, mdp.n_states, mdp.n_actions, f"policies[{i}]")
            for i, p in enumerate(policies)]
    if not pols:
        raise ValidationError("policies must hold at least one policy")
    w = np.full(len(pols), 1.0 / len(pols)) if weights is None else as_float_array(
        weights, "weights", ndim=1)
    if w.shape != (len(pols),) or (w < 0).any() or w.sum() <= 0:
        raise ValidationError(
            f"weights must be {len(pols)} nonnegative numbers with a positive sum, "
                         f"got {w}")
    w = w / w.sum()
    return sum(wi * stationary_density(mdp, p) for wi, p in zip(w, pols, strict=True))


def density_norm(x: np.ndarray, density: np.ndarray) -> float:
    """The ``N``-norm ``sqrt(sum_{s,a} n(s, a) x(s, a)^2)`` of a critic-shaped ``x``.

    Examples
    --------
    >>> density_norm(np.array([[3.0, 4.0]]), np.array([[0.5, 0.5]]))
    3.5355339059327378
    """
    x = np.asarray(x, dtype=float)
    scale = float(np.abs(x).max(initial=0.0))
    if scale == 0.0 or not np.isfinite(scale):
        return 0.0 if scale == 0.0 else scale
    # scaled by the largest entry, so values near the float range do not overflow
    return scale * float(np.sqrt((density * (x / scale) ** 2).sum()))


def check_density_name(name) -> str:
    """``name`` if it is in :data:`DENSITY_NAMES` (``None`` gives ``"on-policy"``).

    Examples
    --------
    >>> check_density_name(None)
    'on-policy'
    >>> check_density_name("on-polcy")
    Traceback (most recent call last):
    ...
    fourier_sac.errors.ValidationError: density: unknown name 'on-polcy' (did you mean \
'on-policy'?); known: on-policy, discounted, mixed, behaviour, replay
    """
    if name is None:
        return "on-policy"
    if not isinstance(name, str):
        raise ValidationTypeError(f"density: a name must be a string, got "
                                  f"{type(name).__name__}")
    if name not in DENSITY_NAMES:
        close = difflib.get_close_matches(name, list(DENSITY_NAMES), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValidationError(f"density: unknown name {name!r}{hint}; known: "
                              f"{', '.join(DENSITY_NAMES)}")
    return name


def behaviour_policy(policy: np.ndarray, factor: float) -> np.ndarray:
    """``pi^(1/factor)`` normalised: the Boltzmann policy at ``factor`` times the temperature.

    A Boltzmann policy ``pi ~ exp(q / T)`` becomes ``exp(q / (factor T))``; zero
    entries stay zero.

    Examples
    --------
    >>> behaviour_policy(np.array([[0.8, 0.2, 0.0]]), 2.0).round(4)
    array([[0.6667, 0.3333, 0.    ]])
    """
    if not isinstance(factor, numbers.Real) or isinstance(factor, bool):
        raise ValidationTypeError(f"behaviour_factor must be a real number, got "
                                  f"{type(factor).__name__}")
    if not (np.isfinite(factor) and factor > 0):
        raise ValidationError(f"behaviour_factor must be finite and > 0, got {factor}")
    pi = as_float_array(policy, "policy", ndim=2)
    check_policy(pi, *pi.shape)
    with np.errstate(divide="ignore"):
        logp = np.log(pi)
    return boltzmann_policy(np.where(np.isfinite(logp), logp, -1e300), float(factor))


def density_by_name(mdp: TabularMDP, policy: np.ndarray, name, *, mixing: float = 0.1,
                    behaviour_factor: float = 4.0, replay_from=None) -> np.ndarray:
    """The ``(S, A)`` density called ``name`` (:data:`DENSITY_NAMES`) for ``policy``.

    Parameters
    ----------
    mdp : TabularMDP
    policy : (S, A) ndarray
        The evaluated policy.
    name : str or None
        ``None`` or ``"on-policy"``: :func:`stationary_density`; ``"discounted"``:
        :func:`discounted_density`; ``"mixed"``: the stationary density of
        ``mix_policy(policy, mixing)``; ``"behaviour"``: of
        ``behaviour_policy(policy, behaviour_factor)``; ``"replay"``:
        :func:`replay_density` of ``replay_from``.
    mixing : float in [0, 1]
        The exploration floor of ``"mixed"``.
    behaviour_factor : float, > 0
        The temperature factor of ``"behaviour"``.
    replay_from : sequence of (S, A) ndarrays, optional
        The policies of ``"replay"`` (default: ``behaviour_policy(policy, 1 / t)`` for
        ``t`` in ``linspace(0, 1, 6)``, ``t = 0`` the uniform policy).

    Returns
    -------
    (S, A) ndarray
        Unvalidated (it may vanish on states); :func:`resolve_density` checks and
        normalises it.

    Examples
    --------
    >>> P = np.full((3, 2, 3), 1 / 3)
    >>> mdp = TabularMDP(P, np.zeros((3, 2)), 0.9)
    >>> pi = np.array([[0.9, 0.1]] * 3)
    >>> density_by_name(mdp, pi, "mixed", mixing=0.5)[0].round(4)
    array([0.2333, 0.1   ])
    """
    name = check_density_name(name)
    if name == "on-policy":
        return stationary_density(mdp, policy)
    if name == "discounted":
        return discounted_density(mdp, policy)
    if name == "mixed":
        mixing = check_real(mixing, "mixing", low=0.0, high=1.0)
        return stationary_density(mdp, mix_policy(policy, mixing))
    if name == "behaviour":
        return stationary_density(mdp, behaviour_policy(policy, behaviour_factor))
    if replay_from is None:
        # a geometric path from the uniform policy to pi, as a buffer would have seen it
        pi = check_policy(policy, mdp.n_states, mdp.n_actions)
        replay_from = [behaviour_policy(pi, 1.0 / t) if t > 0
                       else np.full_like(pi, 1 / pi.shape[1]) for t in np.linspace(0.0, 1.0, 6)]
    return replay_density(mdp, replay_from)


def resolve_density(mdp: TabularMDP, policy: np.ndarray, density, *, mixing: float = 0.1,
                    behaviour_factor: float = 4.0, replay_from=None) -> np.ndarray:
    """Turn a density specification into a validated ``(S, A)`` array.

    ``None`` or a name of :data:`DENSITY_NAMES`: :func:`density_by_name` (with
    ``mixing``, ``behaviour_factor`` and ``replay_from``); an array: validated. The
    result is normalised to sum to 1 (the fixed points do not depend on the scale of
    ``N``).
    """
    built = density is None or isinstance(density, str)
    if built:
        n = density_by_name(mdp, policy, density, mixing=mixing,
                            behaviour_factor=behaviour_factor, replay_from=replay_from)
    else:
        n = density
    n = check_density(n, mdp.n_states, mdp.n_actions)
    # the fixed point does not depend on the scale of N; a unit total keeps the block
    # norms comparable and far from overflow (a density built here is scaled in place:
    # no second (S, A) array; a given one is never changed)
    if built:
        n /= n.sum()
        return n
    return n / n.sum()
