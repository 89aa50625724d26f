"""Convex ground truth with cvxpy: the soft-optimal dual LP and the minimum-MSPBE critic.

Two independent routes to numbers the rest of the toolkit computes by linear algebra:

:func:`soft_optimal_lp`
    The entropy-regularised dual linear program over normalised discounted state-action
    occupancies ``x(s, a)``::

        maximise   1/(1 - gamma) * sum_{s,a} [ x(s,a) r(s,a) - alpha x(s,a) log(x(s,a) / d(s)) ]
        subject to d(s') = (1 - gamma) mu(s') + gamma sum_{s,a} p(s'|s,a) x(s,a),
                   d(s) = sum_a x(s,a),   x >= 0.

    The entropy term is the discounted *conditional* entropy ``sum_s d(s) H(pi(.|s))``,
    written as ``-sum rel_entr(x, d_rep)`` with ``d_rep(s, a) = d(s)``: jointly concave in
    ``x``, an exponential-cone program. Its optimum is the soft return
    ``sum_s mu(s) V*(s)`` of :func:`~fourier_sac.bellman.soft_value_iteration`, its maximiser
    is the occupancy of the soft-optimal policy ``pi*(a|s) = x(s,a) / d(s)``, and the
    multipliers of the flow constraints are ``V*``. ``alpha = 0`` is the ordinary LP.

:func:`min_mspbe`
    The critic minimising the mean squared projected Bellman error
    ``(M omega - r_soft)^T V^{-1} (M omega - r_soft)`` (``M = M(G)``, ``V = Phi^T N Phi``,
    ``r_soft`` from :func:`~fourier_sac.fixed_point.projected_blocks`). Where ``M`` is
    invertible its minimiser is the projected fixed point (MSPBE 0); for off-policy
    densities or targets where ``M`` is singular it is the least-squares critic.

Both are for small problems (the LP has ``S*A`` exponential cones; the MSPBE uses the
dense ``SA x SA`` reference matrices) and serve as test oracles.
"""

from __future__ import annotations

import numbers
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from scipy.special import rel_entr

from .._linalg import RCOND_SINGULAR, SingularSystemError
from .._repr import one_line
from .._validation import (
    check_basis,
    check_distribution,
    check_mdp,
    check_temperature,
)
from ..basis import FourierBasis
from ..bellman import exact_soft_v, soft_state_value
from ..errors import ValidationError, ValidationTypeError
from ..fixed_point import DenseProjectedSystem, projected_blocks
from ..mdp import TabularMDP

if TYPE_CHECKING:
    import cvxpy as cp

__all__ = [
    "ConvexSolverError",
    "SoftLPResult",
    "soft_optimal_lp",
    "MSPBEResult",
    "min_mspbe",
    "SOLVERS",
    "MASS_TOL",
]

#: Conic solvers accepted by :func:`soft_optimal_lp` and :func:`min_mspbe` (Clarabel first).
SOLVERS = ("CLARABEL", "SCS")

#: A state whose optimal occupancy ``d(s)`` is at most this is reported as unreached.
MASS_TOL = 1e-9

#: Default settings, tighter than the solvers' own: the tests ask for 1e-6 on the value.
_DEFAULT_OPTIONS = {
    "CLARABEL": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10,
                 "max_iter": 200},
    "SCS": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iters": 200_000},
}

#: Relative certified gap below which an "optimal_inaccurate" LP solution is accepted.
_GAP_ACCEPT = 1e-7


class ConvexSolverError(RuntimeError):
    """The conic solver did not return an optimal solution (the message names the status)."""


def _check_solver(solver, solver_options) -> tuple[str, dict]:
    import cvxpy as cp  # imported on use: ``import fourier_sac`` stays fast

    if solver is None:
        solver = "CLARABEL"
    if not isinstance(solver, str) or solver.upper() not in SOLVERS:
        raise ValidationError(f"solver must be one of {SOLVERS} (or None for CLARABEL), "
                         f"got {solver!r}")
    solver = solver.upper()
    if solver not in cp.installed_solvers():
        raise ValidationError(f"solver {solver!r} is not installed for cvxpy "
                         f"(installed: {cp.installed_solvers()})")
    if solver_options is not None and not isinstance(solver_options, dict):
        raise ValidationTypeError(
            f"solver_options must be a dict, got {type(solver_options).__name__}")
    return solver, {**_DEFAULT_OPTIONS[solver], **(solver_options or {})}


def _solve(problem: cp.Problem, solver: str, options: dict, what: str) -> str:
    """Run the solver; return cvxpy's status or raise :class:`ConvexSolverError`."""
    import cvxpy as cp

    try:
        with warnings.catch_warnings():
            # cvxpy warns on "optimal_inaccurate"; the callers judge that status themselves.
            warnings.filterwarnings("ignore", message="Solution may be inaccurate")
            problem.solve(solver=solver, **options)
    except cp.error.SolverError as exc:
        raise ConvexSolverError(f"{what}: solver {solver} failed ({exc})") from exc
    status = problem.status
    if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        raise ConvexSolverError(
            f"{what}: solver {solver} returned status {status!r}, expected 'optimal'"
        )
    return status


# ============================================================================ the soft LP
@dataclass(frozen=True, eq=False)
class SoftLPResult:
    """Result of :func:`soft_optimal_lp`.

    Attributes
    ----------
    policy : (S, A) ndarray
        ``x(s, a) / d(s)`` on reached states; uniform on unreached ones (see ``reached``).
    occupancy : (S, A) ndarray
        Normalised discounted occupancy ``x`` (sums to 1), clipped at 0.
    value : float
        Expected soft return ``sum_s mu(s) V*(s)``: the LP objective, scaled by
        ``1 / (1 - discount)``.
    state_values : (S,) ndarray
        ``V*`` recovered from the multipliers of the flow constraints; NaN on unreached
        states, where the multipliers only bound ``V*`` from above.
    reached : (S,) ndarray of bool
        States with occupancy ``d(s) > MASS_TOL``. Every state is reached when the initial
        distribution has full support (the default uniform ``mdp.initial``).
    gap : float
        Certified optimality gap ``upper - lower``, independent of the solver's own
        report: ``lower`` is the exact soft return of ``policy`` (an ``S x S`` solve),
        ``upper`` that of the multipliers made dual feasible (``V >= T* V``).
    status : str
        cvxpy's status, ``"optimal"`` (or ``"optimal_inaccurate"`` when the certified gap
        is below ``1e-7`` relative).
    solver : str
    temperature : float
    initial : (S,) ndarray
        The initial distribution ``mu`` used.
    """

    policy: np.ndarray
    occupancy: np.ndarray
    value: float
    state_values: np.ndarray
    reached: np.ndarray
    gap: float
    status: str
    solver: str
    temperature: float
    initial: np.ndarray

    def __repr__(self) -> str:
        S, A = self.policy.shape
        return one_line(self, n_states=S, n_actions=A, temperature=self.temperature,
                        value=self.value, gap=self.gap, reached=int(np.count_nonzero(self.reached)),
                        status=self.status, solver=self.solver)


def soft_optimal_lp(mdp: TabularMDP, temperature: float, *, solver: str | None = None,
                    initial=None, solver_options: dict | None = None) -> SoftLPResult:
    """Solve the entropy-regularised dual LP over state-action occupancies with cvxpy.

    Maximises ``(x . r + temperature * sum_s d(s) H(x(s, .) / d(s))) / (1 - discount)``
    over normalised discounted occupancies ``x >= 0`` satisfying the flow constraints
    ``d(s') = (1 - discount) mu(s') + discount * sum_{s,a} p(s'|s, a) x(s, a)`` with
    ``d(s) = sum_a x(s, a)``. The conditional entropy is written with ``cvxpy.rel_entr``
    (exponential cones); the flow constraints are sparse. The solver sees the unscaled
    objective (better conditioned as the discount approaches 1); ``value`` is rescaled.

    Parameters
    ----------
    mdp : TabularMDP
        Dense or sparse transitions.
    temperature : float, >= 0
        Entropy temperature ``alpha``; 0 gives the ordinary LP (whose policy may split
        mass between tied actions).
    solver : {"CLARABEL", "SCS"} or None
        Conic solver (Clarabel by default, an interior-point method; SCS is first-order
        and slower to reach high accuracy).
    initial : (S,) ndarray, optional
        Initial distribution ``mu`` (default ``mdp.initial``, uniform unless the MDP was
        built with another). States it cannot reach get no occupancy: they are flagged
        in ``reached``, their policy row is uniform and their value NaN.
    solver_options : dict, optional
        Passed to the solver, over the defaults (Clarabel: ``tol_gap_abs = tol_gap_rel =
        tol_feas = 1e-10``; SCS: ``eps_abs = eps_rel = 1e-9``).

    Returns
    -------
    SoftLPResult

    Raises
    ------
    ValueError, TypeError
        On invalid input (temperature, initial distribution, solver name).
    ConvexSolverError
        If the solver fails or its status is not ``"optimal"`` (an
        ``"optimal_inaccurate"`` solution is accepted only if its certified gap is below
        ``1e-7`` relative); the message names the status.

    Examples
    --------
    >>> from fourier_sac.generators import garnet
    >>> from fourier_sac.bellman import soft_value_iteration
    >>> mdp = garnet(6, 4, 3, rng=0, discount=0.9)
    >>> lp = soft_optimal_lp(mdp, 0.5)
    >>> vi = soft_value_iteration(mdp, 0.5)
    >>> lp.status, lp.policy.shape, lp.occupancy.shape
    ('optimal', (6, 4), (6, 4))
    >>> bool(abs(lp.value - mdp.initial @ vi.v) < 1e-6 * abs(lp.value))
    True
    >>> bool(np.abs(lp.policy - vi.policy).max() < 1e-4)
    True
    >>> bool(np.abs(lp.state_values - vi.v).max() < 1e-6)
    True
    """
    check_mdp(mdp)
    temperature = check_temperature(temperature)
    solver, options = _check_solver(solver, solver_options)
    S, A = mdp.n_states, mdp.n_actions
    mu = mdp.initial if initial is None else check_distribution(initial, S, "initial")
    gamma = mdp.discount
    r = mdp.rewards.ravel()

    # E[(s, a), s] = 1 sums over actions; the flow matrix (E - gamma P)^T is (S, S*A).
    E = sp.kron(sp.identity(S, format="csr"), np.ones((A, 1)), format="csr")
    P = mdp.flat_transitions
    P = P if sp.issparse(P) else sp.csr_matrix(P)
    flow = (E - gamma * P).T.tocsr()

    import cvxpy as cp

    x = cp.Variable(S * A, name="occupancy")
    d = cp.Variable(S, name="state_occupancy")
    flow_c = flow @ x == (1.0 - gamma) * mu
    constraints = [flow_c, E.T @ x == d]
    if temperature > 0.0:
        objective = r @ x - temperature * cp.sum(cp.rel_entr(x, E @ d))
    else:
        objective = r @ x
        constraints.append(x >= 0)
    problem = cp.Problem(cp.Maximize(objective), constraints)
    status = _solve(problem, solver, options, "soft_optimal_lp")

    occ = np.maximum(np.asarray(x.value, dtype=float), 0.0).reshape(S, A)
    dmass = occ.sum(axis=1)
    reached = dmass > MASS_TOL
    policy = np.full((S, A), 1.0 / A)
    policy[reached] = occ[reached] / dmass[reached, None]
    # The objective from the primal point (cvxpy's own value can be -inf when an
    # unreached state's entries come back as -1e-15).
    ent = rel_entr(occ, dmass[:, None]).sum() if temperature > 0.0 else 0.0
    value = float((r @ occ.ravel() - temperature * ent) / (1.0 - gamma))
    # Multipliers: with the unscaled objective, those of flow @ x == (1-gamma) mu are V*.
    v_dual = np.asarray(flow_c.dual_value, dtype=float).ravel()

    # Certificate: any policy's exact return bounds V* from below; V + c with
    # c = max(T* V - V)^+ / (1 - gamma) satisfies V + c >= T*(V + c), so bounds it above.
    lower = float(mu @ exact_soft_v(mdp, policy, temperature))
    tv = soft_state_value(mdp.rewards + gamma * mdp.expect_next(v_dual), temperature)
    c = max(float((tv - v_dual).max()), 0.0) / (1.0 - gamma)
    upper = float(mu @ v_dual) + c
    gap = max(upper - lower, 0.0)
    if status != cp.OPTIMAL and not gap <= _GAP_ACCEPT * (1.0 + abs(value)):
        raise ConvexSolverError(
            f"soft_optimal_lp: solver {solver} returned status {status!r}, expected "
            f"'optimal' and the certified gap {gap:.3g} exceeds "
            f"{_GAP_ACCEPT:.0e} * (1 + |value|); raise the iteration limit in solver_options "
            "or try the other solver"
        )
    state_values = np.where(reached, v_dual, np.nan)
    return SoftLPResult(policy, occ, value, state_values, reached, gap, status, solver,
                        temperature, mu.copy())


# ============================================================================ min MSPBE
@dataclass(frozen=True, eq=False)
class MSPBEResult:
    """Result of :func:`min_mspbe`.

    Attributes
    ----------
    omega : (S, K) ndarray
        Minimising coefficients, columns ``[low | high]`` (as ``FixedPoint.omega``).
    q : (S, A) ndarray
        The critic ``Phi omega``.
    mspbe : float
        ``(M omega - r_soft)^T V^{-1} (M omega - r_soft)`` at ``omega`` (regulariser
        excluded), evaluated in numpy.
    gradient_norm : float
        ``|M^T V^{-1} (M omega - r_soft) + regularization * omega|``, the residual of the
        normal equations (0 at an exact minimiser).
    status : str
        cvxpy's status, ``"optimal"`` (or ``"optimal_inaccurate"`` when the normal
        equations hold to ``1e-7`` relative).
    solver : str
    regularization : float
    """

    omega: np.ndarray
    q: np.ndarray
    mspbe: float
    gradient_norm: float
    status: str
    solver: str
    regularization: float

    def __repr__(self) -> str:
        S, K = self.omega.shape
        return one_line(self, S=S, K=K, mspbe=self.mspbe, gradient_norm=self.gradient_norm,
                        regularization=self.regularization, status=self.status,
                        solver=self.solver)


def _whitened_system(twin: DenseProjectedSystem) -> tuple[np.ndarray, np.ndarray]:
    """``W = V^{-1/2} M`` and ``c = V^{-1/2} r_soft`` in the twin's state-major order.

    ``V`` is block diagonal in state-major order, so ``V^{-1/2}`` is one symmetric
    ``K x K`` inverse square root per state.
    """
    S, n_features = twin.n_states, twin.n_features
    Vs = np.stack([twin.V[i * n_features:(i + 1) * n_features,
                          i * n_features:(i + 1) * n_features] for i in range(S)])
    lam, Q = np.linalg.eigh(Vs)
    top = lam[:, -1]
    bad = np.flatnonzero(~(lam[:, 0] > RCOND_SINGULAR * np.maximum(top, 1e-300)))
    if bad.size:
        shown = ", ".join(map(str, bad[:8])) + (", ..." if bad.size > 8 else "")
        raise SingularSystemError(
            f"the Gram block V_s = phi^T diag(n_s) phi is singular at {bad.size} state(s) "
            f"[{shown}] (the density has too little support on the action grid for the "
            f"{n_features} basis columns)"
        )
    inv_sqrt = np.einsum("sij,sj,skj->sik", Q, 1.0 / np.sqrt(lam), Q)
    M = twin.M.reshape(S, n_features, S * n_features)
    W = np.einsum("sij,sjc->sic", inv_sqrt, M).reshape(S * n_features, S * n_features)
    c = np.einsum("sij,sj->si", inv_sqrt, twin.reward_features).ravel()
    return W, c


def min_mspbe(mdp: TabularMDP, policy: np.ndarray, basis: FourierBasis, temperature: float,
              target="classic", density=None, *, solver: str | None = None,
              regularization: float = 0.0, solver_options: dict | None = None) -> MSPBEResult:
    """Minimise the mean squared projected Bellman error over ``omega`` with cvxpy.

    ``MSPBE(omega) = |Phi^T N (T_G Phi omega - Phi omega)|^2_{V^{-1}}
    = (M omega - r_soft)^T V^{-1} (M omega - r_soft)`` with the dense twin of the projected
    system (:class:`~fourier_sac.fixed_point.DenseProjectedSystem`, from the reference
    blocks of :func:`~fourier_sac.fixed_point.projected_blocks`). With ``W = V^{-1/2} M`` and
    ``c = V^{-1/2} r_soft`` (``V`` block diagonal, so ``V^{-1/2}`` costs one ``K x K``
    eigendecomposition per state) the program is the second-order cone problem
    ``minimise |[W omega - c; sqrt(regularization) omega]|_2``, whose minimiser is that of
    the squared objective but which the solver resolves to its tolerance in ``omega``
    rather than in its square.

    Where ``M`` is invertible the minimum is 0 at the projected fixed point
    (:func:`~fourier_sac.fixed_point.solve_fixed_point`). Where it is singular (off-policy
    densities, or targets such as a filter whose DC gain makes ``discount * rho = 1``) the
    fixed point is not unique or does not exist, and the result is a least-squares critic:
    any solution of the normal equations ``M^T V^{-1} (M omega - r_soft) = 0``, the one of
    least norm in the limit ``regularization -> 0+``.

    Parameters
    ----------
    mdp, policy, basis, temperature, target, density
        As for :func:`~fourier_sac.fixed_point.solve_fixed_point`: ``policy`` (S, A),
        ``basis`` with ``mdp.n_actions`` actions, ``target`` ``"classic"``,
        ``"bandlimited"``, an ``(A, A)`` or ``(S, A, A)`` filter or a Target, ``density``
        ``None`` (on-policy), a name of :data:`~fourier_sac.densities.DENSITY_NAMES` or an
        (S, A) array.
    solver : {"CLARABEL", "SCS"} or None
    regularization : float, >= 0
        Ridge weight on ``|omega|^2`` (0 by default).
    solver_options : dict, optional
        Passed to the solver over the defaults (see :func:`soft_optimal_lp`).

    Returns
    -------
    MSPBEResult

    Raises
    ------
    ValueError, TypeError
        On invalid input.
    SingularSystemError
        If a Gram block ``V_s`` is singular (``V^{-1}`` does not exist).
    ConvexSolverError
        If the solver fails or its status is not ``"optimal"`` (an
        ``"optimal_inaccurate"`` solution is accepted only if the normal equations hold to
        ``1e-7`` relative); the message names the status.

    Examples
    --------
    >>> from fourier_sac.generators import garnet
    >>> from fourier_sac.basis import FourierBasis
    >>> from fourier_sac.policies import uniform_policy
    >>> from fourier_sac.fixed_point import solve_fixed_point
    >>> mdp = garnet(4, 6, 2, rng=0)
    >>> basis = FourierBasis(6, cutoff=1, max_frequency=2)
    >>> pi = uniform_policy(4, 6)
    >>> res = min_mspbe(mdp, pi, basis, 0.5)
    >>> fp = solve_fixed_point(mdp, pi, basis, 0.5)
    >>> res.omega.shape, bool(res.mspbe < 1e-12)
    ((4, 5), True)
    >>> bool(np.abs(res.omega - fp.omega).max() < 1e-6)
    True
    """
    check_mdp(mdp)
    if (not isinstance(regularization, numbers.Real) or isinstance(regularization, bool)
            or not np.isfinite(regularization) or regularization < 0):
        raise ValidationError(
            f"regularization must be a finite number >= 0, got {regularization!r}")
    regularization = float(regularization)
    solver, options = _check_solver(solver, solver_options)
    check_basis(basis)
    twin = DenseProjectedSystem(projected_blocks(mdp, policy, basis, temperature, target,
                                                 density))
    W, c = _whitened_system(twin)
    S, n_features = twin.n_states, basis.n_columns

    import cvxpy as cp

    omega = cp.Variable(S * n_features, name="omega")
    residual = W @ omega - c
    if regularization > 0.0:
        residual = cp.hstack([residual, np.sqrt(regularization) * omega])
    problem = cp.Problem(cp.Minimize(cp.norm(residual, 2)))
    status = _solve(problem, solver, options, "min_mspbe")

    w = np.asarray(omega.value, dtype=float)
    res = W @ w - c
    mspbe = float(res @ res)
    grad = W.T @ res + regularization * w
    gnorm = float(np.linalg.norm(grad))
    # Scale of the normal equations: |W^T W| |omega| + |W^T c| (Frobenius bounds).
    scale = (np.linalg.norm(W) ** 2 + regularization) * np.linalg.norm(w) + np.linalg.norm(W.T @ c)
    if status != cp.OPTIMAL and not gnorm <= _GAP_ACCEPT * max(scale, 1e-300):
        raise ConvexSolverError(
            f"min_mspbe: solver {solver} returned status {status!r}, expected 'optimal' "
            f"and the normal-equation residual {gnorm:.3g} exceeds {_GAP_ACCEPT:.0e} * "
            f"{scale:.3g}; raise the iteration limit in solver_options or try the other solver"
        )
    om = w.reshape(S, n_features)
    return MSPBEResult(om, om @ basis.matrix.T, mspbe, gnorm, status, solver, regularization)
