"""Projected soft-Bellman fixed points: classic, band-limited and filtered targets.

For a target map ``G`` (see :mod:`fourier_sac.targets`) the projected fixed point solves

    Phi^T N (r + discount P_pi (G omega - Omega) - Phi omega) = 0   <=>   M(G) omega = r_soft

with ``M(G) = Phi^T N (Phi - discount P_pi G)`` and ``r_soft = Phi^T N (r - discount P_pi Omega)``.
``V = Phi^T N Phi`` is block diagonal (one ``K x K`` block ``V_s`` per state) and the target
enters only through the next-state value ``v(s') = m_{s'} . omega_{s'}``, so eliminating
``omega`` leaves the ``S x S`` system (paper_appendix.md, section 4, "The ``S x S``
formulation")::

    w_s = n_s * (phi V_s^{-1} m_s)             P_G[s, s'] = sum_a w_s[a] p(s'|s, a)
    (I - discount P_G) v = b,   b_s = w_s . rs_s,   rs = r - discount P_pi Omega
    omega_s = V_s^{-1} phi^T (n_s * (rs_s + discount E[v](s, .)))

``P_G`` is the next-state map of projected value iteration (``K`` is kept for the number of
basis columns). Cost: ``O(S A K^2)`` for the blocks, two passes over the transitions
(building ``P_G``,
then ``E[v]``) and one ``S x S`` solve. No ``SA x SA`` or ``SA x SK`` matrix is formed.
The low-resolution solution (basis restricted to the low band, the same target) costs
the same again and is computed when first asked for.

:func:`projected_blocks` forms the paper's dense matrices ``V``, ``U``, ``Delta``, ``M`` and
``r_soft`` for small problems, and :func:`block_closed_form` evaluates the paper's
closed forms (eqs. WL_1, WH_2 and their classic versions) on them: an independent route
to the same numbers.
"""

from __future__ import annotations

import hashlib
import warnings
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ._batched import cho_solve_t, cholesky_t, gram_blocks_t, gram_from_factor
from ._blocks import row_blocks
from ._limits import (
    BLOCK_COPY_MAX_BYTES,
    COUPLING_LOWRANK_MAX,
    DENSE_REFERENCE_MAX_BYTES,
    DENSITY_HOLD_MAX_BYTES,
    GRAM_BLOCK_STATES,
    GRAM_HOLD_MAX_BYTES,
)
from ._linalg import (
    RCOND_SINGULAR,
    RCOND_WARN,
    SOLVE_METHODS,
    Deflation,
    IllConditionedWarning,
    LinearSystem,
    SingularSystemError,
    SolveInfo,
    check_rtol,
)
from ._repr import Raw, cached, one_line
from ._validation import (
    check_basis,
    check_density,
    check_mdp,
    check_policy,
    check_temperature,
)
from .basis import FourierBasis
from .bellman import soft_reward
from .densities import _stationary, resolve_density
from .errors import ValidationError, ValidationTypeError
from .mdp import TabularMDP
from .policies import _entropy
from .spectral import chain_radius, coupling_norm, mll_condition
from .targets import Target

__all__ = [
    "FixedPoint",
    "chain_radius",
    "ProjectedSystem",
    "DenseProjectedSystem",
    "projected_system",
    "solve_fixed_point",
    "ProjectedBlocks",
    "projected_blocks",
    "dense_fixed_point",
    "block_closed_form",
]


def _support_hint(density: np.ndarray, n_features: int) -> str:
    """Why a Gram block is singular when the density sits on too few actions, and what to do."""
    support = (density > 0).sum(axis=1)
    thin = np.flatnonzero(support < n_features)
    if thin.size == 0:
        return ""
    s = int(thin[np.argmin(support[thin])])
    return (f"; the density is positive on only {int(support[s])} of {density.shape[1]} "
            f"actions at state {s}, fewer than the {n_features} basis columns. A hard-greedy "
            "policy (temperature 0) visits one action per state: give a density with "
            "support on the action grid, e.g. density='mixed' (the policy with an "
            "exploration floor; on the command line --density mixed) or 'behaviour', or "
            "evaluate a policy with a floor, fs.mix_policy(policy, 0.1)")


def _block_plus_rank_norm_1(blocks: np.ndarray, diag: np.ndarray, col: np.ndarray,
                            weights: np.ndarray) -> float:
    """The 1-norm of ``B[(s, l), (s', l')] = blocks_s[l, l'] delta_ss' + C[(s, l), s']
    weights_s'[l']`` without forming it: ``diag`` (S, L) is ``C[(s', l), s']`` and ``col``
    (S,) the column sums of ``|C|``, so column ``(s', l')`` sums to
    ``|weights_s'[l']| (col_s' - sum_l |diag_s'[l]|) + sum_l |blocks_s'[l, l'] +
    diag_s'[l] weights_s'[l']|`` (``M_LL`` and its low-rank inverse have this form)."""
    off = np.abs(weights) * (col - np.abs(diag).sum(axis=1))[:, None]
    block = blocks + diag[:, :, None] * weights[:, None, :]
    return float((off + np.abs(block).sum(axis=1)).max())


def _gram_condition(chol: np.ndarray, diag: np.ndarray, pivots: np.ndarray,
                    what: str, offset: int = 0) -> tuple[float, int]:
    """Check the Gram blocks and return the largest condition number; ``chol`` and
    ``diag`` hold them (``cholesky_t(..., overwrite=True)``: the factors, the blocks'
    strict upper triangle and their diagonal).

    The Cholesky pivots bound each block's condition number from below,
    ``max_j p_j / min_j p_j``; the blocks with the largest bounds, and any block with a
    non-positive pivot, get an exact eigenvalue check. Singular blocks are named (as
    states ``offset + j`` for a block of states starting there). Returns the largest
    condition and its state (:func:`_warn_ill_conditioned` reports it).
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = np.where(pivots.min(axis=0) > 0, pivots.max(axis=0) / pivots.min(axis=0),
                         np.inf)
    bound = np.nan_to_num(bound, nan=np.inf)
    suspects = np.flatnonzero(~(bound < 1.0 / RCOND_SINGULAR))
    worst = np.union1d(np.argsort(bound)[-16:], suspects)
    blocks = gram_from_factor(np.ascontiguousarray(chol[:, :, worst]), diag[:, worst])
    lam = np.linalg.eigvalsh(np.moveaxis(blocks, -1, 0))
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = np.where(lam[:, 0] > 0, lam[:, -1] / lam[:, 0], np.inf)
    # a block is singular if its exact condition, or a failed Cholesky, says so
    singular = ~(cond < 1.0 / RCOND_SINGULAR) | np.isin(worst, suspects)
    cond = np.where(singular & (cond < 1.0 / RCOND_SINGULAR), np.inf, cond)
    if singular.any():
        bad = worst[singular] + offset
        shown = ", ".join(map(str, bad[:8])) + (", ..." if bad.size > 8 else "")
        i = int(np.flatnonzero(singular)[0])
        raise SingularSystemError(
            f"{what} is singular at {bad.size} state(s) [{shown}]: condition "
            f"{cond[i]:.3g} at state {bad[0]} (the density has too little support "
            f"on the action grid for the {chol.shape[0]} basis columns)"
        )
    return float(cond.max()), int(worst[cond.argmax()]) + offset


def _warn_ill_conditioned(top: float, state: int, what: str) -> float:
    """Warn when the largest Gram condition ``top`` (at ``state``) passes ``1 / RCOND_WARN``."""
    if top > 1.0 / RCOND_WARN:
        warnings.warn(f"{what} is ill-conditioned: condition {top:.3g} at state {state}",
                      IllConditionedWarning, stacklevel=4)
    return top


class _Density:
    """The state-action density ``N`` of a projected system, (S, A): held whole, or, for
    the on-policy density of a problem above
    :data:`~fourier_sac._limits.DENSITY_HOLD_MAX_BYTES`, as its factors, the stationary
    state distribution ``d`` (S,) and the policy (``N = d pi``; :meth:`rows` makes a
    block of states' rows on use, so a streamed solve holds no (S, A) array but the
    policy)."""

    def __init__(self, full: np.ndarray | None = None, state: np.ndarray | None = None,
                 policy: np.ndarray | None = None):
        self._full, self._state, self._policy = full, state, policy
        self.shape = full.shape if full is not None else policy.shape

    @property
    def factored(self) -> bool:
        return self._full is None

    def rows(self, s0: int, s1: int) -> np.ndarray:
        """``N`` on states ``s0 .. s1 - 1``, (s1 - s0, A) (a view when held)."""
        if self._full is not None:
            return self._full[s0:s1]
        return self._state[s0:s1, None] * self._policy[s0:s1]

    def whole(self) -> np.ndarray:
        """``N`` whole, (S, A): the held array, or made (not kept) from the factors."""
        return self._full if self._full is not None else self.rows(0, self.shape[0])

    def norm(self) -> float:
        """The Frobenius norm of ``N`` (BLAS nrm2, scaled; block by block when factored)."""
        if self._full is not None:
            return float(sla.norm(self._full.ravel(), check_finite=False))
        parts = [sla.norm(self.rows(s0, s1).ravel(), check_finite=False)
                 for s0, s1 in row_blocks(*self.shape)]
        return float(sla.norm(np.asarray(parts), check_finite=False))


def _on_policy_density(mdp, pi: np.ndarray, chain) -> _Density:
    """The on-policy density ``d(s) pi(a|s)`` (unit total) as :class:`_Density`, from the
    state chain ``chain = P_pi``: held up to
    :data:`~fourier_sac._limits.DENSITY_HOLD_MAX_BYTES`, else factored."""
    d = _stationary(mdp, pi, chain)
    if 8.0 * mdp.n_states * mdp.n_actions <= DENSITY_HOLD_MAX_BYTES:
        # (as resolve_density(mdp, pi, None): checked, scaled to a unit total in place)
        n = check_density(d[:, None] * pi, mdp.n_states, mdp.n_actions)
        n /= n.sum()
        return _Density(n)
    check_density(d[:, None], mdp.n_states, 1)      # the same checks as a held one's
    total = float(d @ pi.sum(axis=1))
    return _Density(state=d / total, policy=pi)


def _chain_from(mdp, weights, pi: np.ndarray, shared: dict, solved=None, features=None,
                density: _Density | None = None):
    """The state matrix of chain weights ``weights(s0, s1)``: the on-policy ``P_pi`` kept in
    ``shared`` where the weights equal the policy to rounding (:data:`_SAME_AS_POLICY`; the
    classic target under ``d(s) pi(a|s)``, where ``P_G = P_pi``), else a pass.

    Weights of the form ``n_s(a) (features(a) . solved_s)`` (``solved`` (S, k), ``features``
    (A, k), ``density`` the on-policy ``n``) are told from the features where they can be
    (:func:`_weights_are_policy`: ``O(S k)``, and the weights of the few states its bound
    leaves undecided); otherwise the weights are compared
    with the policy, on a few states first (weights that are not the policy are told at
    once)."""
    state_chain = shared.get("state_chain")
    if state_chain is None:
        return mdp.state_matrix(weights)
    if solved is not None and _weights_are_policy(mdp, solved, features, density, pi, shared):
        return state_chain
    if all(np.abs(weights(s0, s1) - pi[s0:s1]).max(initial=0.0) <= _SAME_AS_POLICY
           for s0, s1 in _probe_first(pi.shape[0], lambda n: row_blocks(n, pi.shape[1]))):
        return state_chain
    return mdp.state_matrix(weights)


def _state_density(mdp, density: _Density, pi: np.ndarray, shared: dict) -> np.ndarray:
    """``d(s)`` of an on-policy density ``n_s(a) = d(s) pi(a|s)``: ``sum_a n_s(a) / sum_a
    pi(a|s)`` (a policy's rows may sum to 1 only within 1e-8), (S,), kept in ``shared``."""
    if "state_density" not in shared:
        shared["state_density"] = np.concatenate(
            [density.rows(s0, s1).sum(axis=1) / pi[s0:s1].sum(axis=1)
             for s0, s1 in mdp.state_ranges()])
    return shared["state_density"]


def _weights_are_policy(mdp, solved, features, density, pi, shared) -> bool:
    """Whether on-policy chain weights ``w = n_s(a) (features(a) . x_s)`` (``x = solved``)
    are the policy to :data:`_SAME_AS_POLICY`, from ``x`` alone.

    With ``n_s(a) = d_s pi(a|s)`` and the constant ``c0`` as the first feature, write
    ``x_s = e_0 / (c0 d_s) + delta_s``: then ``w - pi = pi d_s features(a) . delta_s``, at
    most ``d_s max|features| |delta_s|_1`` (``pi <= 1``), plus the density's rounding
    (``2u``). This sufficient test costs ``O(S k)`` instead of forming the ``(S, A)``
    weights; it holds for the classic target, where ``x_s = V_s^{-1} m_s = e_0 / (c0
    d_s)`` up to rounding. The bound ignores the policy's weight: where ``V_s`` is ill
    conditioned, ``delta_s`` is large along actions the policy hardly takes, so the few
    states whose bound fails (at most :data:`_WEIGHT_CHECK_SHARE` of them) are decided
    by their weights, ``pi (d_s features(a) . x_s - 1)``, ``O(k A)`` each. ``False``
    leaves the decision to the weights themselves.
    """
    if features.shape[1] == 0 or np.ptp(features[:, 0]) != 0.0 or features[0, 0] == 0.0:
        return False
    d = _state_density(mdp, density, pi, shared)
    if not np.all(d > 0):
        return False
    delta = np.array(solved, dtype=float)
    delta[:, 0] -= 1.0 / (features[0, 0] * d)
    bound = d * float(np.abs(features).max()) * np.abs(delta).sum(axis=1)
    allowed = _SAME_AS_POLICY - 4.0 * np.finfo(float).eps
    failed = np.flatnonzero(~(bound <= allowed))            # (a NaN fails)
    if failed.size > _WEIGHT_CHECK_SHARE * bound.size:
        return False
    for i0, i1 in row_blocks(failed.size, pi.shape[1]):      # (no (S, A) temporaries)
        rows = failed[i0:i1]
        off = pi[rows] * np.abs(d[rows, None] * (solved[rows] @ features.T) - 1.0)
        if not np.all(off <= allowed):
            return False
    return True


def _probe_first(n_states: int, blocks) -> list[tuple[int, int]]:
    """The first :data:`PROBE_STATES` states, then the rest in ``blocks(n)`` ranges: a
    whole-array test that usually fails fails at once."""
    first = min(n_states, PROBE_STATES)
    return [(0, first)] + [(first + a, first + b) for a, b in blocks(n_states - first)]


#: Chain weights within this of the policy (whose entries are at most 1) are the policy:
#: a chain from them differs from ``P_pi`` by at most ``A`` times this in each row's
#: absolute sum, far below the solvers' tolerances (the classic target on-policy gives
#: about ``K u cond(V_s)``).
_SAME_AS_POLICY = 1e-12
#: :func:`_weights_are_policy` decides by the weights themselves the states whose
#: ``O(k)`` bound fails while they are at most this share of the states (beyond it, the
#: weights are not the policy's or the caller's whole comparison is as cheap).
_WEIGHT_CHECK_SHARE = 0.25
#: :meth:`ProjectedSystem._deflation` deflates ``I - discount P_pi`` only for a policy
#: whose rows sum to 1 within this (a policy is accepted within 1e-8): rows off by 1e-8
#: left BiCGSTAB's iterations unchanged in a review's measurement.
_DEFLATION_ROW_SUM_TOL = 1e-12


@dataclass(eq=False)
class ProjectedSystem:
    """The projected system of one (MDP, policy, basis, temperature, target, density).

    Holds the per-state pieces of the ``S x S`` formulation and applies the blocks of
    ``M(G)`` as operators; :func:`solve_fixed_point` and the analyses build on it.
    Arrays: ``n`` (S, A) density (:attr:`density` holds it, or on a large problem its
    factors: see :attr:`n`), ``entropy`` (S,) the policy's entropy, ``chol_t``
    (K, K, S) the Cholesky factors of the Gram blocks ``V_s`` (lower triangle) in one
    buffer with the blocks' strict upper triangle, ``gram_diag`` (K, S) their diagonal
    (so the blocks are held once: :attr:`gram_t` rebuilds them whole on first use, and
    :attr:`gram_lh` / :attr:`gram_ll` give the parts the solvers need); both None above
    :data:`~fourier_sac._limits.GRAM_HOLD_MAX_BYTES`, where :meth:`solve_gram` rebuilds
    and factorises the blocks one block of states at a time,
    ``mean_features`` (S, K) the vectors ``m_s``, ``gram_solved`` (S, K)
    ``V_s^{-1} m_s``; ``chain`` the ``S x S`` next-state map ``P_G`` of projected value
    iteration. The low-resolution twins
    ``gram_low_solved`` and ``chain_low`` are built on first use (one more pass over
    the transitions).
    """

    mdp: TabularMDP
    policy: np.ndarray
    basis: FourierBasis
    temperature: float
    target: Target
    density: _Density
    entropy: np.ndarray
    gram_diag: np.ndarray
    chol_t: np.ndarray
    mean_features: np.ndarray
    gram_solved: np.ndarray
    chain: object
    condition_blocks: float
    method: str = "auto"
    #: Pieces shared by the systems of several targets at one (policy, density), built
    #: with ``like=`` (:func:`projected_system`): those that do not depend on the target
    #: (the Gram blocks' derived parts, ``X_L``, the on-policy ``P_pi``) and the low
    #: problems, one per set of low mean features (:meth:`ProjectedSystem._low_problem`).
    shared: dict = field(default_factory=dict, repr=False, compare=False)

    def __repr__(self) -> str:
        return one_line(self, target=self.target.name, S=self.n_states,
                        A=self.mdp.n_actions, K=self.basis.n_columns, n_low=self.n_low,
                        temperature=self.temperature, discount=self.discount,
                        chain=self.chain, condition_blocks=self.condition_blocks)

    @property
    def discount(self) -> float:
        return self.mdp.discount

    @property
    def n(self) -> np.ndarray:
        """The state-action density ``N``, (S, A) (made whole on each use when it is held
        as factors, above :data:`~fourier_sac._limits.DENSITY_HOLD_MAX_BYTES`; the
        solvers take it a block of states at a time)."""
        return self.density.whole()

    @property
    def n_states(self) -> int:
        return self.mdp.n_states

    @property
    def n_low(self) -> int:
        return self.basis.n_low

    @cached_property
    def gram_low_solved(self) -> np.ndarray:
        """``V_LL,s^{-1} m^L_s``, (S, L)."""
        return self.solve_gram(self.mean_features[:, : self.n_low], low=True)

    @cached_property
    def chain_low(self):
        """The ``S x S`` map ``P_G^low`` of the low-resolution problem (``P_pi`` itself
        where its weights are the policy, as for the classic target on-policy; shared by
        the systems of :meth:`_low_problem`)."""
        low_problem = self._low_problem()
        if "chain" not in low_problem:
            rows, solved, low = self.density.rows, self.gram_low_solved, self.basis.low

            def weights(s0, s1):        # the (S, A) weights one block of states at a time
                return rows(s0, s1) * (solved[s0:s1] @ low.T)

            low_problem["chain"] = _chain_from(self.mdp, weights, self.policy, self.shared,
                                               solved, low, self.density)
        return low_problem["chain"]

    @property
    def holds_gram(self) -> bool:
        """Whether the Gram blocks and their factors are held (:attr:`chol_t`), or rebuilt
        where used (above :data:`~fourier_sac._limits.GRAM_HOLD_MAX_BYTES`)."""
        return self.chol_t is not None

    def gram_factor(self) -> tuple[np.ndarray, np.ndarray]:
        """``(chol_t, gram_diag)`` whole: the held ones, or rebuilt (all ``8 K^2 S``
        bytes) when the system does not hold them."""
        if self.holds_gram:
            return self.chol_t, self.gram_diag
        factor, diag, _ = _factor_states(self.density, self.basis, 0, self.n_states,
                                         self.basis.n_columns)
        return factor, diag

    def _gram_part(self, rows: slice, cols: slice, states: tuple[int, int] | None = None
                   ) -> np.ndarray:
        """``V_s[rows, cols]`` for every state (or for ``states = (s0, s1)``), (S, r, c),
        from the density (one product over the actions; used when the blocks are not
        held)."""
        phi = self.basis.matrix
        a, b = phi[:, rows], phi[:, cols]
        Z = (a[:, :, None] * b[:, None, :]).reshape(phi.shape[0], -1)
        s0, s1 = (0, self.n_states) if states is None else states
        out = np.empty((s1 - s0, Z.shape[1]))
        for t0, t1 in _gram_ranges(s1 - s0):     # (the density's rows per block)
            out[t0:t1] = self.density.rows(s0 + t0, s0 + t1) @ Z
        return out.reshape(s1 - s0, a.shape[1], b.shape[1])

    @cached_property
    def gram_t(self) -> np.ndarray:
        """The Gram blocks ``V_s = phi^T diag(n_s) phi`` whole, (K, K, S), rebuilt on first
        use from :attr:`chol_t` and :attr:`gram_diag` (same layout as ``chol_t``), or from
        the density when they are not held."""
        if not self.holds_gram:
            return gram_blocks_t(self.n, self.basis.matrix, self.basis.tensor_factors())
        return gram_from_factor(self.chol_t, self.gram_diag)

    @property
    def gram(self) -> np.ndarray:
        """The Gram blocks ``V_s = phi^T diag(n_s) phi``, (S, K, K) (a view of :attr:`gram_t`)."""
        return np.moveaxis(self.gram_t, -1, 0)

    @property
    def gram_lh(self) -> np.ndarray:
        """The off-diagonal blocks ``V_LH,s``, (S, L, n_high), read-only: a view of the
        strict upper triangle kept in :attr:`chol_t`, or, when the blocks are not held,
        built from the density on first use (and kept in :attr:`shared`)."""
        L = self.n_low
        if not self.holds_gram:
            return self._gram_lh_built
        view = np.moveaxis(self.chol_t[:L, L:], -1, 0)
        view.flags.writeable = False     # the buffer is shared by systems built alike
        return view

    @cached_property
    def _gram_lh_built(self) -> np.ndarray:
        L = self.n_low
        if "gram_lh" not in self.shared:
            part = self._gram_part(slice(0, L), slice(L, None))
            part.flags.writeable = False
            self.shared["gram_lh"] = part
        return self.shared["gram_lh"]

    @property
    def gram_ll(self) -> np.ndarray:
        """The low blocks ``V_LL,s``, (S, L, L), rebuilt on first use (small; kept in
        :attr:`shared` while the Gram blocks are held, else rebuilt at each use)."""
        L = self.n_low
        if not self.holds_gram:
            return self._gram_part(slice(0, L), slice(0, L))
        if "gram_ll" not in self.shared:
            part = np.ascontiguousarray(np.moveaxis(
                gram_from_factor(self.chol_t, self.gram_diag, L), -1, 0))
            part.flags.writeable = False
            self.shared["gram_ll"] = part
        return self.shared["gram_ll"]

    def solve_gram(self, b: np.ndarray, low: bool = False) -> np.ndarray:
        """``V_s^{-1} b_s`` (or ``V_LL,s^{-1} b_s``) for ``b`` (S, k[, m]) -> (S, k[, m])."""
        k = self.n_low if low else self.basis.n_columns
        bt = np.ascontiguousarray(np.moveaxis(b, 1, 0))
        if self.holds_gram:
            return np.moveaxis(cho_solve_t(self.chol_t, bt, k), 0, 1)
        out = np.empty_like(bt)
        for s0, s1 in _gram_ranges(self.n_states):    # (checked when the system was built)
            factor = _factor_states(self.density, self.basis, s0, s1, k)[0]
            out[:, s0:s1] = cho_solve_t(factor, np.ascontiguousarray(bt[:, s0:s1]))
        return np.moveaxis(out, 0, 1)

    # ------------------------------------------------------------- S x S systems
    @cached_property
    def solver(self) -> LinearSystem:
        """``I - discount P_G`` under the toolkit's one factorisation policy (built once)."""
        return LinearSystem(self.system_matrix(), "I - discount * P_G (the projected system)",
                            method=self.method, deflation=self._deflation(self.chain))

    @cached_property
    def solver_low(self) -> LinearSystem:
        """``I - discount P_G^low``, the low-resolution twin of :attr:`solver` (shared by
        the systems of :meth:`_low_problem`)."""
        low = self._low_problem()
        if "solver" not in low:
            low["solver"] = LinearSystem(self.system_matrix(low=True),
                                         "I - discount * P_G^low (the low-resolution system)",
                                         method=self.method,
                                         deflation=self._deflation(self.chain_low))
        return low["solver"]

    def _deflation(self, chain) -> Deflation | None:
        """For a chain that is the on-policy ``P_pi`` kept in :attr:`shared` (the classic
        chain, and the low chain of the classic and band-limited targets, under ``d(s)
        pi(a|s)``, sparse): the eigenvalue ``1 - discount`` of ``I - discount P_pi`` with
        its vectors ``1`` and the stationary law ``d``
        (:class:`~fourier_sac._linalg.Deflation`); else None, and None for a policy whose
        rows sum to 1 only to more than :data:`_DEFLATION_ROW_SUM_TOL` (``P_pi 1 != 1``
        then by more than the solves' tolerance, and deflating saves nothing)."""
        if chain is not self.shared.get("state_chain") or not sp.issparse(chain):
            return None
        if np.abs(self.policy.sum(axis=1) - 1.0).max(initial=0.0) > _DEFLATION_ROW_SUM_TOL:
            return None
        d = _state_density(self.mdp, self.density, self.policy, self.shared)
        return Deflation(np.ones(self.n_states), d / d.sum(), 1.0 - self.discount)

    def _low_problem(self) -> dict:
        """The pieces of the low-resolution problem, kept in :attr:`shared` for the systems
        built alike whose low mean features ``m_L`` are the same: ``M_LL``, ``P_G^low``
        and ``omega^lowres`` depend on the target only through them, and the classic and
        band-limited targets have the same (the band-limited one keeps the low band of
        ``m``), so a sweep point or ``fourier-sac solve`` forms them once for both (the
        low system's solver too: its factorisation and its conditioning warning are then
        those of the pair). Keyed by the solver method and a 128-bit digest of ``m_L``."""
        return self.shared.setdefault("low_problems", {}).setdefault(self._low_key, {})

    @cached_property
    def _low_key(self) -> tuple[str, str]:
        mL = np.ascontiguousarray(self.mean_features[:, :self.n_low])
        return self.method, hashlib.blake2b(mL.tobytes(), digest_size=16).hexdigest()

    @cached_property
    def reward_features(self) -> np.ndarray:
        """``r_soft = Phi^T N (r - discount P_pi Omega)`` per state, (S, K)."""
        return (self.n * self.soft_reward) @ self.basis.matrix

    # ------------------------------------------------ the whole M and its inverse
    def _features_at(self, omega: np.ndarray) -> np.ndarray:
        """``(Phi omega)(s, a)`` for ``omega`` (S, K[, m]) -> (S, A[, m])."""
        return np.einsum("ak,sk...->sa...", self.basis.matrix, omega)

    def _project(self, values: np.ndarray) -> np.ndarray:
        """``phi^T (n_s * values_s)`` for ``values`` (S, A[, m]) -> (S, K[, m])."""
        n = self.n
        n = n.reshape(n.shape + (1,) * (values.ndim - 2))
        return np.einsum("ak,sa...->sk...", self.basis.matrix, n * values)

    def _times_mean(self, t: np.ndarray) -> np.ndarray:
        """``m_s t_s`` for ``t`` (S[, m]) -> (S, K[, m])."""
        m = self.mean_features
        return m[..., None] * t[:, None, :] if t.ndim == 2 else m * t[:, None]

    def apply_m(self, omega: np.ndarray) -> np.ndarray:
        """``M(G) omega = phi^T (n_s * (q_s - discount E[v](s, .)))`` for ``omega`` (S, K[, m]).

        ``q = Phi omega`` and ``v(s') = m_{s'} . omega_{s'}``: one pass over the transitions.
        """
        v = np.einsum("sk,sk...->s...", self.mean_features, omega)
        return self._project(self._features_at(omega) - self.discount * self.mdp.expect_next(v))

    def apply_m_t(self, y: np.ndarray) -> np.ndarray:
        """``M(G)^T y`` for ``y`` (S, K[, m]): ``V_s y_s - discount m_s t_s`` with
        ``t = sum_{s,a} n_s(a) (phi y_s)(a) p(. | s, a)`` (:meth:`TabularMDP.propagate`)."""
        n = self.n
        t = self.mdp.propagate(n.reshape(n.shape + (1,) * (y.ndim - 2))
                               * self._features_at(y))
        return np.einsum("kjs,sj...->sk...", self.gram_t, y) - self.discount * self._times_mean(t)

    def apply_m_inv(self, y: np.ndarray) -> np.ndarray:
        """``M(G)^{-1} y`` for ``y`` (S, K[, m]) through the ``S x S`` system.

        ``omega_s = V_s^{-1} (y_s + discount phi^T (n_s * E[v](s, .)))`` with
        ``(I - discount P_G) v = b``, ``b_s = m_s . V_s^{-1} y_s``.
        """
        b = np.einsum("sk,sk...->s...", self.mean_features, self.solve_gram(y))
        v = self.solver.solve(b)
        return self.solve_gram(y + self.discount * self._project(self.mdp.expect_next(v)))

    def apply_m_inv_t(self, z: np.ndarray) -> np.ndarray:
        """``M(G)^{-T} z`` for ``z`` (S, K[, m]): ``x_s = V_s^{-1} (z_s + discount m_s t_s)``
        with ``(I - discount P_G)^T t = propagate(n * Phi V^{-1} z)``."""
        z0 = self.solve_gram(z)
        n = self.n
        t0 = self.mdp.propagate(n.reshape(n.shape + (1,) * (z.ndim - 2))
                                * self._features_at(z0))
        t = self.solver.solve(t0, transpose=True)
        return z0 + self.discount * self.solve_gram(self._times_mean(t))

    def dense(self) -> DenseProjectedSystem:
        """The dense twin: the same operators from the paper's explicit matrices
        (:func:`projected_blocks`, an independent construction; small problems only)."""
        blocks = projected_blocks(self.mdp, self.policy, self.basis, self.temperature,
                                  self.target, self.n)
        return DenseProjectedSystem(blocks)

    @property
    def gram_low_inv(self) -> np.ndarray:
        """Inverses of the low Gram blocks ``V_LL,s^{-1}``, (S, L, L), built on first use
        (kept in :attr:`shared`)."""
        if "gram_low_inv" not in self.shared:
            if self.holds_gram:     # V_LL's Cholesky factor is the leading block of V's
                L, S = self.n_low, self.n_states
                eye = np.ascontiguousarray(np.broadcast_to(np.eye(L)[:, None, :], (L, S, L)))
                inv = np.ascontiguousarray(np.moveaxis(cho_solve_t(self.chol_t, eye, L), 0, 1))
            else:
                inv = np.linalg.inv(self.gram_ll)
            inv.flags.writeable = False
            self.shared["gram_low_inv"] = inv
        return self.shared["gram_low_inv"]

    @cached_property
    def soft_reward(self) -> np.ndarray:
        """``r - discount P_pi Omega``, (S, A)."""
        return soft_reward(self.mdp, self.policy, self.temperature)

    def system_matrix(self, low: bool = False):
        """``I - discount * P_G`` (or its low-resolution twin), dense or sparse."""
        chain = self.chain_low if low else self.chain
        S = self.n_states
        Id = sp.identity(S, format="csr") if sp.issparse(chain) else np.eye(S)
        return Id - self.discount * chain

    def lowres_solution(self) -> np.ndarray:
        """``omega^lowres = M_LL^{-1} r_soft^L``, (S, L), through the low ``S x S`` system
        (solved once for the systems of :meth:`_low_problem`: each call returns its own
        copy)."""
        low_problem = self._low_problem()
        if "lowres" not in low_problem:
            low_problem["lowres"] = self._lowres_solved()
        return low_problem["lowres"].copy()

    def _lowres_solved(self) -> np.ndarray:
        mdp, n = self.mdp, self.density
        gamma, alpha = self.discount, self.temperature
        low = self.basis.low
        c = _reward_features(mdp, n, low)
        b = np.einsum("sk,sk->s", self.gram_low_solved, c)
        if alpha > 0:
            b = b + gamma * alpha * (self.chain_low @ self.entropy)
        vL = self.solver_low.solve(b)
        rhs = c + gamma * _project_next(mdp, alpha * self.entropy + vL, n, low)
        return self.solve_gram(rhs, low=True)

    # ------------------------------------------------- solves of the S x S form
    def _solve_low(self, rhs: np.ndarray, transpose: bool = False,
                   rtol: float | None = None) -> np.ndarray:
        """``(I - discount P_G^low)^{-1} rhs`` (or the transpose), by :attr:`solver_low`
        (``rtol``: :meth:`LinearSystem.solve <fourier_sac._linalg.LinearSystem.solve>`'s)."""
        return self.solver_low.solve(rhs, transpose=transpose, rtol=rtol)

    # ------------------------------------------------------- block operators
    def _x_low(self, u: np.ndarray) -> np.ndarray:
        """``X_L u = phi_L^T (n_s * E[u](s, .))`` for ``u`` (S,) or (S, m) -> (S, L[, m]).

        Uses the cached ``(L*S, S)`` matrix ``X_L`` (one L-fold pass over the transitions,
        then every product costs only its nonzeros).
        """
        S, L = self.n_states, self.n_low
        out = np.asarray(self._x_low_matrix @ u).reshape((L, S) + u.shape[1:])
        return np.moveaxis(out, 0, 1)

    def _x_low_t(self, z: np.ndarray) -> np.ndarray:
        """``X_L^T z`` for ``z`` (S, L[, m]) -> (S[, m])."""
        S, L = self.n_states, self.n_low
        flat = np.moveaxis(z, 1, 0).reshape((L * S,) + z.shape[2:])
        return np.asarray(self._x_low_matrix.T @ flat)

    def apply_mll_inv(self, y: np.ndarray, rtol: float | None = None) -> np.ndarray:
        """``M_LL^{-1} y`` for ``y`` (S, L[, m]) by Woodbury through the ``S x S`` system
        (by the :meth:`coupling_lowrank` form once that has been computed); ``rtol``
        relaxes a Krylov solve of that system (:meth:`_solve_low`)."""
        L = self.n_low
        mL = self.mean_features[:, :L]
        z0 = self._low_inv_times(y)
        t = np.einsum("sk,sk...->s...", mL, z0)
        if "_lowrank" in self.__dict__:          # M_LL^{-1} = V^{-1} + F T V^{-1}
            F = self._lowrank[1]
            return z0 + np.tensordot(F, t, axes=(2, 0))
        u = self._solve_low(t, rtol=rtol)
        return z0 + self.discount * self._low_inv_times(self._x_low(u))

    def apply_mll_inv_t(self, y: np.ndarray, rtol: float | None = None) -> np.ndarray:
        """``M_LL^{-T} y`` for ``y`` (S, L[, m]) (``rtol`` as in :meth:`apply_mll_inv`)."""
        L = self.n_low
        mL = self.mean_features[:, :L]
        z0 = self._low_inv_times(y)             # (V^{-1} has symmetric blocks)
        if "_lowrank" in self.__dict__:          # M_LL^{-T} = V^{-1} + V^{-1} T^T F^T
            F = self._lowrank[1]
            u = np.tensordot(F, y, axes=([0, 1], [0, 1]))          # (S[, m])
            mu = mL[..., None] * u[:, None, ...] if u.ndim == 2 else mL * u[:, None]
            return z0 + self._low_inv_times(mu)
        u = self._solve_low(self._x_low_t(z0), transpose=True, rtol=rtol)
        mu = mL[..., None] * u[:, None, ...] if u.ndim == 2 else mL * u[:, None]
        return z0 + self.discount * self._low_inv_times(mu)

    def _low_inv_times(self, y: np.ndarray) -> np.ndarray:
        """``V_LL,s^{-1} y_s`` for ``y`` (S, L[, m]) -> (S, L[, m]), by the block-diagonal
        form of :attr:`gram_low_inv` (kept in :attr:`shared`)."""
        if "block_diagonal_low_inv" not in self.shared:
            self.shared["block_diagonal_low_inv"] = _block_diagonal(self.gram_low_inv)
        return _times_block_diagonal(self.shared["block_diagonal_low_inv"], y)

    def _apply_gram_lh(self, x: np.ndarray, transpose: bool = False) -> np.ndarray:
        """``V_LH,s x_s`` for ``x`` (S, n_high[, m]) (or ``V_HL,s z_s`` for (S, L[, m])).

        From the held blocks, or, when the Gram blocks are not held, from the density:
        ``phi_L^T (n_s * (phi_H x_s))`` a block of states at a time (``O(S A K)``, never
        the (S, L, n_high) blocks).
        """
        if self.holds_gram or "gram_lh" in self.shared:
            key = "block_diagonal_hl" if transpose else "block_diagonal_lh"
            if key not in self.shared:
                V = np.swapaxes(self.gram_lh, 1, 2) if transpose else self.gram_lh
                # contiguous copies of the strided views within BLOCK_COPY_MAX_BYTES
                self.shared[key] = (_block_diagonal(V) if 16.0 * V.size <= BLOCK_COPY_MAX_BYTES
                                    else V)
            return _times_block_diagonal(self.shared[key], x)
        L, phi = self.n_low, self.basis.matrix
        into, outof = (phi[:, :L], phi[:, L:]) if not transpose else (phi[:, L:], phi[:, :L])
        out = np.empty((x.shape[0], into.shape[1]) + x.shape[2:])
        for s0, s1 in row_blocks(x.shape[0], phi.shape[0] * int(np.prod(x.shape[2:]))):
            n = self.density.rows(s0, s1).reshape((s1 - s0, phi.shape[0])
                                                  + (1,) * (x.ndim - 2))
            values = np.einsum("ak,sk...->sa...", outof, x[s0:s1])
            out[s0:s1] = np.einsum("ak,sa...->sk...", into, n * values)
        return out

    def apply_mlh(self, x: np.ndarray) -> np.ndarray:
        """``M_LH x`` for ``x`` (S, n_high[, m]) -> (S, L[, m])."""
        L = self.n_low
        mH = self.mean_features[:, L:]
        t = np.einsum("sk,sk...->s...", mH, x)
        return self._apply_gram_lh(x) - self.discount * self._x_low(t)

    def apply_mlh_t(self, z: np.ndarray) -> np.ndarray:
        """``M_LH^T z`` for ``z`` (S, L[, m]) -> (S, n_high[, m])."""
        L = self.n_low
        mH = self.mean_features[:, L:]
        t = self.discount * self._x_low_t(z)
        out = self._apply_gram_lh(z, transpose=True)
        # (in place: one (S, n_high) temporary, not three)
        out -= mH[..., None] * t[:, None, ...] if t.ndim == 2 else mH * t[:, None]
        return out

    def apply_mll(self, y: np.ndarray) -> np.ndarray:
        """``M_LL y`` for ``y`` (S, L[, m])."""
        L = self.n_low
        mL = self.mean_features[:, :L]
        t = np.einsum("sk,sk...->s...", mL, y)
        return np.einsum("skl,sl...->sk...", self.gram_ll, y) - self.discount * (
            self._x_low(t))

    def apply_mll_t(self, y: np.ndarray) -> np.ndarray:
        """``M_LL^T y`` for ``y`` (S, L[, m])."""
        L = self.n_low
        mL = self.mean_features[:, :L]
        t = self._x_low_t(y)
        mt = mL[..., None] * t[:, None, ...] if t.ndim == 2 else mL * t[:, None]
        return np.einsum("skl,sl...->sk...", self.gram_ll, y) - self.discount * mt

    @cached_property
    def _x_low_matrix(self):
        """``X_L`` as (L*S, S), rows ``(k, s)``: ``sum_a phi[a,k] n_s[a] p(s'|s,a)``
        (the same for every target at this density: kept in :attr:`shared`)."""
        if "x_low" not in self.shared:
            low = self.basis.low
            if self.mdp.is_sparse:
                # one pass per low column, its weights made per block of states: the
                # (L, S, A) stack of weights would hold L times the density's memory (1 GB
                # at S = 2e5, A = 128, L = 5); as fast, L passes for a store
                rows = self.density.rows
                blocks = [None] * self.n_low
                state_chain = self.shared.get("state_chain")
                if state_chain is not None and np.ptp(low[:, 0]) == 0.0:
                    # the constant column on-policy: c d(s) P_pi (no pass), with
                    # n_s(a) = d(s) pi(a|s): d(s) = sum_a n_s(a) / sum_a pi(a|s) (a policy's
                    # rows may sum to 1 only within 1e-8)
                    d = _state_density(self.mdp, self.density, self.policy, self.shared)
                    blocks[0] = (sp.diags(low[0, 0] * d) @ state_chain).tocsr()
                for k in range(self.n_low):
                    if blocks[k] is None:
                        blocks[k] = self.mdp.state_matrix(
                            lambda s0, s1, k=k: rows(s0, s1) * low[:, k])
                self.shared["x_low"] = sp.vstack(blocks, format="csr")
            else:    # dense transitions hold S times more: one batched product
                w = low.T[:, None, :] * self.n[None, :, :]  # (L, S, A)
                self.shared["x_low"] = self.mdp.state_matrix(w)
        return self.shared["x_low"]

    def dense_low_blocks(self) -> tuple[np.ndarray, np.ndarray]:
        """Dense ``M_LL`` (S*L, S*L) and ``M_LH`` (S*L, S*n_high), state-major (small problems)."""
        S, L = self.n_states, self.n_low
        X = self._x_low_matrix
        X = (X.toarray() if sp.issparse(X) else np.asarray(X)).reshape(L, S, S)
        Xs = np.transpose(X, (1, 0, 2))  # [s, k, s']
        m = self.mean_features
        blocks = []
        for cols in (slice(0, L), slice(L, None)):
            f = m[:, cols]
            M = -self.discount * Xs[:, :, :, None] * f[None, None, :, :]
            idx = np.arange(S)
            M[idx, :, idx, :] += self.gram[:, :L, cols]
            blocks.append(M.reshape(S * L, S * f.shape[1]))
        return blocks[0], blocks[1]

    def lh_norms(self) -> dict:
        """Frobenius norms of the off-diagonal blocks ``V_LH``, ``U_LH``, ``Delta_LH``, ``M_LH``.

        Computed from the structure (``U = discount X Y`` with ``Y`` the classic mean
        features ``pi^T phi``, ``M_LH = V_LH - discount X_L Y_H`` with the target's), never
        forming the blocks: ``|X_L diag(|y_H|) |^2`` plus a cross term on the diagonal
        state pairs.
        """
        L = self.n_low
        X = self._x_low_matrix
        VLH = self.gram_lh
        v2 = float((VLH**2).sum())
        X2 = X.multiply(X) if sp.issparse(X) else X**2
        diag = self._x_low_diagonal

        def off_diagonal(features):
            """|discount X_L Y_H|_F and |V_LH - discount X_L Y_H|_F for mean features Y."""
            fH = features[:, L:]
            x2 = self.discount**2 * float(np.asarray(X2 @ (fH**2).sum(axis=1)).sum())
            cross = self.discount * float(np.einsum("skh,sk,sh->", VLH, diag, fH))
            return np.sqrt(x2), np.sqrt(max(v2 + x2 - 2.0 * cross, 0.0))

        u_lh, delta_lh = off_diagonal(self.policy @ self.basis.matrix)
        _, m_lh = off_diagonal(self.mean_features)
        return {"v_lh_norm": np.sqrt(v2), "u_lh_norm": u_lh, "delta_lh_norm": delta_lh,
                "m_lh_norm": m_lh}

    def mll_condition(self) -> float:
        """Condition number of ``M_LL`` (:func:`fourier_sac.spectral.mll_condition`; once
        for the systems of :meth:`_low_problem`)."""
        low = self._low_problem()
        if "mll_condition" not in low:
            low["mll_condition"] = mll_condition(self)
        return low["mll_condition"]

    def mll_norm_1(self) -> float:
        """The exact 1-norm of ``M_LL``, from its structure (never formed).

        ``M_LL[(s, l), (s', l')] = V_LL,s[l, l'] delta_ss' - discount X[(s, l), s'] m_s'[l']``
        with ``X = X_L``: a column ``(s', l')`` holds the block column of ``V_LL,s'`` less
        the diagonal part of ``X`` at ``s'``, and the rest of column ``s'`` of ``X``
        scaled by ``discount |m_s'[l']|``. ``O(nnz(X_L) + S L^2)``.
        """
        X = self._x_low_matrix                                   # (L*S, S), rows (k, s)
        col = np.asarray(abs(X).sum(axis=0)).ravel()             # (S,)
        mL = self.mean_features[:, :self.n_low]
        # C = -discount X_L, weights m_L
        return _block_plus_rank_norm_1(self.gram_ll, -self.discount * self._x_low_diagonal,
                                       self.discount * col, mL)

    def mll_inv_norm_1(self) -> float:
        """The exact 1-norm of ``M_LL^{-1}`` from the :meth:`coupling_lowrank` form
        ``M_LL^{-1} = V^{-1} + F T V^{-1}`` (never formed; up to
        :data:`~fourier_sac._limits.COUPLING_LOWRANK_MAX` states).

        ``M_LL^{-1}[(s, l), (s', l')] = V_LL,s^{-1}[l, l'] delta_ss' + F[s, l, s'] tau_s'[l']``
        with ``tau_s' = V_LL,s'^{-1} m_L,s'``, whose column sums cost ``O(S^2 L)``.
        """
        F = self.coupling_lowrank()[1]      # (S, L, S); refused above COUPLING_LOWRANK_MAX
        Vi = self.gram_low_inv
        tau = np.einsum("slj,sj->sl", Vi, self.mean_features[:, :self.n_low])
        idx = np.arange(self.n_states)
        return _block_plus_rank_norm_1(Vi, F[idx, :, idx], np.abs(F).sum(axis=(0, 1)), tau)

    @cached_property
    def _x_low_diagonal(self) -> np.ndarray:
        """``X_L[(k, s), s]``, the diagonal of each of the L stacked (S, S) blocks, (S, L)."""
        S, X = self.n_states, self._x_low_matrix
        return np.stack([(X[k * S:(k + 1) * S].diagonal() if sp.issparse(X)
                          else np.diagonal(X[k * S:(k + 1) * S])) for k in range(self.n_low)],
                        axis=1)

    def local_coupling_norm(self) -> float | None:
        """``|Gamma^LH|_2`` when the coupling is local (block diagonal), else ``None``.

        By Woodbury (:meth:`coupling_lowrank`), ``Gamma^LH = D + discount V^{-1} X_L W G^T``
        with the per-state blocks ``D_s = V_LL,s^{-1} V_LH,s`` and
        ``g_s = D_s^T m_L,s - m_H,s``. Where every ``g_s`` vanishes the second term does,
        ``Gamma^LH = D`` and its norm is ``max_s |D_s|_2``: exact, from ``S`` small
        eigenproblems, with no solve of the low system. This happens for the classic target
        under any density ``d(s) pi(a|s)`` (the on-policy and discounted ones) with the
        constant in the basis, where ``m_s`` is proportional to ``V_s e_0``.

        It is decided from the numbers, not from the target's name: every state must have
        ``|g_s| <= c u (tau_s |m_L,s| + |m_s|)``, the rounding error of forming ``g_s``
        (``u`` the unit roundoff, ``c = LOCAL_COUPLING_ROUNDING * K``,
        ``tau_s = trace(V_s) / lambda_min(V_LL,s)``: the Gram entries' rounding, of the
        size of their trace, through ``V_LL,s^{-1}``), and that error must itself be
        small, ``c u tau_s <= LOCAL_COUPLING_MAX_ERROR``. Otherwise (any state fails, or a
        low block is singular) this returns ``None`` and the norm needs the low system
        (:func:`~fourier_sac.spectral.coupling_norm`). Computed a block of states at a
        time (never the (S, L, n_high) blocks whole when the Gram blocks are not held).

        A ``g`` accepted as zero but not exactly zero leaves out ``|F| |g|`` with
        ``F = discount V^{-1} X_L W``, and ``|W|`` grows like ``1 / (1 - discount rho)``:
        "exact" rests on the allowance being at rounding level, which the cap
        ``LOCAL_COUPLING_MAX_ERROR`` keeps (the route through the low system carries
        rounding of the same kind in its products).

        Returns
        -------
        float or None

        Examples
        --------
        >>> from fourier_sac import garnet, FourierBasis, boltzmann_policy
        >>> mdp, basis = garnet(30, 16, rng=0), FourierBasis(16, 1, 4)
        >>> pi = boltzmann_policy(mdp.rewards, 0.5)
        >>> system = projected_system(mdp, pi, basis, 0.5, "classic")   # on-policy
        >>> local = system.local_coupling_norm()
        >>> bool(abs(local - np.linalg.norm(system.coupling(), 2)) < 1e-12 * local)
        True
        >>> projected_system(mdp, pi, basis, 0.5, "bandlimited").local_coupling_norm() is None
        True
        """
        S, L, n_high = self.n_states, self.n_low, self.basis.n_high
        if n_high == 0:
            return 0.0
        c = LOCAL_COUPLING_ROUNDING * self.basis.n_columns * np.finfo(float).eps
        m = self.mean_features
        phi_sq = (self.basis.matrix ** 2).sum(axis=1)         # |phi(a)|^2, (A,)
        top = 0.0
        # a few states first: a coupling that is not local is told at once
        for s0, s1 in _probe_first(S, _gram_ranges):
            if self.holds_gram:
                VLL, VLH = self.gram_ll[s0:s1], self.gram_lh[s0:s1]
            else:       # (the L rows of V_s in one product over the actions)
                rows = self._gram_part(slice(0, L), slice(None), (s0, s1))
                VLL, VLH = rows[:, :, :L], rows[:, :, L:]
            low = np.linalg.eigvalsh(VLL)[:, 0]
            if not np.all(low > 0):
                return None
            # the Gram entries carry rounding of the size of their trace (a sum over the
            # actions of n_s(a) |phi(a)|^2), V_LL^{-1} amplifies it by 1 / lambda_min
            tau = (self.density.rows(s0, s1) @ phi_sq) / low
            if not np.all(c * tau <= LOCAL_COUPLING_MAX_ERROR):
                return None
            D = np.linalg.solve(VLL, VLH)                              # (n, L, n_high)
            mL = m[s0:s1, :L]
            g = np.einsum("slh,sl->sh", D, mL) - m[s0:s1, L:]
            allowed = c * (tau * np.linalg.norm(mL, axis=1)
                           + np.linalg.norm(m[s0:s1], axis=1))
            if not np.all(np.linalg.norm(g, axis=1) <= allowed):
                return None
            # max_s |D_s|_2 (L x L eigenproblems of D_s D_s^T) only where the Frobenius
            # norm, an upper bound, exceeds the largest found: the states of the largest
            # bounds first (about 5 % of the states at 10^4 then remain)
            bound = np.sqrt(np.einsum("slh,slh->s", D, D))
            first = np.argsort(bound)[-8:]
            top = max(top, _largest_two_norm(D[first]))
            rest = np.flatnonzero(bound > top)
            if rest.size:
                top = max(top, _largest_two_norm(D[rest]))
        return top

    def coupling(self) -> np.ndarray:
        """Dense ``Gamma^LH = M_LL^{-1} M_LH``, (S*n_low, S*n_high), state-major (refused
        above :data:`~fourier_sac._limits.DENSE_REFERENCE_MAX_BYTES`)."""
        S, L, n_high = self.n_states, self.n_low, self.basis.n_high
        need = 8.0 * S * L * S * (n_high + L)
        if need > DENSE_REFERENCE_MAX_BYTES:
            raise MemoryError(f"the dense coupling would need {need / 1e9:.1f} GB; use "
                              "coupling_operator or coupling_norm instead")
        M_LL, M_LH = self.dense_low_blocks()
        return sla.solve(M_LL, M_LH)

    @property
    def uses_lowrank(self) -> bool:
        """Whether the spectral diagnostics use :meth:`coupling_lowrank` (``S`` up to
        :data:`~fourier_sac._limits.COUPLING_LOWRANK_MAX` and a high band)."""
        return self.n_states <= COUPLING_LOWRANK_MAX and self.basis.n_high > 0

    def coupling_lowrank(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``Gamma^LH = D + F G^T``: block diagonal plus rank ``S``, for small ``S``.

        With ``V`` the low Gram blocks, ``X = X_L``, ``W = (I - discount P_G^low)^{-1}`` and
        ``m`` the target's mean features, Woodbury gives ``M_LL^{-1} X = V^{-1} X W``, so

            Gamma^LH = V^{-1} V_LH + discount V^{-1} X W G^T,
            (G^T x)_s = g_s . x_s,   g_s = V_LH,s^T V_LL,s^{-1} m_L,s - m_H,s.

        Returns ``D`` (S, L, n_high) (the blocks ``V_LL,s^{-1} V_LH,s``), ``F`` (S, L, S)
        (``discount V^{-1} X W``) and ``g`` (S, n_high), computed once. ``W`` is formed
        densely: refused above :data:`~fourier_sac._limits.COUPLING_LOWRANK_MAX` states.
        The same ``F`` gives ``M_LL^{-1} = V^{-1} + F T V^{-1}`` (``(T y)_s = m_L,s . y_s``),
        which :meth:`apply_mll_inv` then uses.
        """
        S = self.n_states
        if S > COUPLING_LOWRANK_MAX:
            raise ValidationError(f"coupling_lowrank forms the S x S inverse of the low "
                                  f"system densely: S = {S} exceeds {COUPLING_LOWRANK_MAX}")
        return self._lowrank

    @cached_property
    def _lowrank(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        S, L = self.n_states, self.n_low
        Vi = self.gram_low_inv
        VLH = self.gram_lh
        D = Vi @ VLH
        W = self._solve_low(np.eye(S))
        F = self.discount * (Vi @ self._x_low(W))
        g = np.einsum("slh,sl->sh", D, self.mean_features[:, :L]) - self.mean_features[:, L:]
        return D, F, g

    def coupling_start(self) -> np.ndarray | None:
        """A start for Lanczos on ``Gamma^LH (Gamma^LH)^T``: ``u = V_LL^{-1} X_L 1``,
        ``u_s = V_LL,s^{-1} phi_L^T n_s``, (S*n_low,) state-major, or ``None`` when the
        low side is the longer one (``n_low > n_high``).

        In the Woodbury form ``Gamma^LH = D + discount V^{-1} X_L W G^T`` the low
        system's inverse ``W = (I - discount P_G^low)^{-1}`` is largest, about
        ``1 / (1 - discount)``, along the chain's Perron direction, the constant vector
        for a stochastic chain: ``u`` is where ``V^{-1} X_L`` sends it, the column space
        of the coupling's dominant term when the discount is near 1 (``e_0 / phi_0`` in
        every state when the basis holds the constant). Only a start:
        :func:`~fourier_sac.spectral.top_singular_pair` mixes it with its random one, so
        a poor guess costs about nothing: one of 5 Lanczos steps saved on a Garnet of
        10^4 states at discount 0.99; none at discount 0.9 under soft-optimal policies,
        where it is about orthogonal to the top vector.
        """
        S, L = self.n_states, self.n_low
        if L > self.basis.n_high:
            return None
        low = self.basis.low
        b = np.concatenate([self.density.rows(s0, s1) @ low
                            for s0, s1 in _gram_ranges(S)])       # X_L 1 = phi_L^T n_s
        u = self.solve_gram(b, low=True).ravel()
        return u if np.all(np.isfinite(u)) and np.linalg.norm(u) > 0 else None

    @cached_property
    def _coupling_g(self) -> np.ndarray:
        """``g_s = V_HL,s V_LL,s^{-1} m_L,s - m_H,s``, (S, n_high): the vectors of the
        Woodbury form of :meth:`coupling_lowrank` (zero for a local coupling)."""
        mH = self.mean_features[:, self.n_low:]
        return self._apply_gram_lh(self.gram_low_solved, transpose=True) - mH

    def coupling_operator(self, rtol: float | None = None) -> spla.LinearOperator:
        """``Gamma^LH = M_LL^{-1} M_LH`` as a LinearOperator on state-major vectors: by
        the :meth:`coupling_lowrank` form up to
        :data:`~fourier_sac._limits.COUPLING_LOWRANK_MAX` states (each product a few
        BLAS calls), else by a solve with the low system per product (to the residual
        ``rtol`` when given, for an estimator that needs less than the default 1e-12)."""
        check_rtol(rtol)
        S, L = self.n_states, self.n_low
        n_high = self.basis.n_high
        if self.uses_lowrank:
            D, F, g = self.coupling_lowrank()
            F2 = F.reshape(S * L, S)

            def mv_lowrank(x):
                tail = np.shape(x)[1:]
                X = np.asarray(x).reshape((S, n_high, -1))
                out = D @ X + (F2 @ np.einsum("sh,shm->sm", g, X)).reshape(S, L, -1)
                return out.reshape((S * L,) + tail)

            def rmv_lowrank(z):
                tail = np.shape(z)[1:]
                Z = np.asarray(z).reshape((S, L, -1))
                u = F2.T @ Z.reshape(S * L, -1)                    # (S, m)
                out = np.swapaxes(D, 1, 2) @ Z + g[:, :, None] * u[:, None, :]
                return out.reshape((S * n_high,) + tail)

            return spla.LinearOperator((S * L, S * n_high), matvec=mv_lowrank,
                                       rmatvec=rmv_lowrank, matmat=mv_lowrank,
                                       rmatmat=rmv_lowrank, dtype=float)

        # the same Woodbury form applied, not formed: Gamma x = V^{-1} (V_LH x + discount
        # X_L W (g . x)) and Gamma^T z = V_HL V^{-1} z + discount g (W^T X_L^T V^{-1} z),
        # one solve, one product with X_L and two with the blocks each (M_LL^{-1} M_LH
        # taken apart costs two products with X_L and twice the block products)
        g, gamma = self._coupling_g, self.discount

        def mv(x):
            tail = np.shape(x)[1:]
            X = np.asarray(x, dtype=float).reshape((S, n_high) + tail)
            u = self._solve_low(np.einsum("sh,sh...->s...", g, X), rtol=rtol)
            y = self._apply_gram_lh(X)
            y += gamma * self._x_low(u)
            return self._low_inv_times(y).reshape((S * L,) + tail)

        def rmv(z):
            tail = np.shape(z)[1:]
            Z = np.asarray(z, dtype=float).reshape((S, L) + tail)
            z0 = self._low_inv_times(Z)
            u = gamma * self._solve_low(self._x_low_t(z0), transpose=True, rtol=rtol)
            out = self._apply_gram_lh(z0, transpose=True)
            out += g[..., None] * u[:, None, :] if u.ndim == 2 else g * u[:, None]
            return out.reshape((S * n_high,) + tail)

        return spla.LinearOperator((S * L, S * n_high), matvec=mv, rmatvec=rmv, matmat=mv,
                                   rmatmat=rmv, dtype=float)


def projected_system(mdp: TabularMDP, policy: np.ndarray, basis: FourierBasis,
                     temperature: float, target="classic", density=None, *,
                     method: str = "auto", like: ProjectedSystem | None = None
                     ) -> ProjectedSystem:
    """Validate the inputs and build the per-state pieces of the projected system.

    Parameters are those of :func:`solve_fixed_point`; ``method`` is the solver of its
    ``S x S`` systems (:class:`~fourier_sac._linalg.LinearSystem`). ``like``, a system of
    the same MDP and basis (the same objects), policy and density (equal, the density
    to 1e-12 relative; ``density=None`` takes the lender's) for another target,
    lends its target-free pieces (Gram blocks, factors, ``X_L``) instead of recomputing
    them; anything else is refused.

    Examples
    --------
    >>> from fourier_sac import garnet, FourierBasis, uniform_policy
    >>> mdp, basis = garnet(8, 8, rng=0), FourierBasis(8, 1, 3)
    >>> system = projected_system(mdp, uniform_policy(8, 8), basis, 0.5, "bandlimited")
    >>> omega = system.apply_m_inv(system.reward_features)      # the fixed point
    >>> bool(np.abs(system.apply_m(omega) - system.reward_features).max() < 1e-12)
    True
    """
    if method not in SOLVE_METHODS:
        raise ValidationError(f"method must be one of {', '.join(SOLVE_METHODS)}, got "
                              f"{method!r}")
    check_mdp(mdp)
    pi = check_policy(policy, mdp.n_states, mdp.n_actions)
    temperature = check_temperature(temperature)
    check_basis(basis, mdp.n_actions, action_shape=mdp.action_shape)
    tgt = Target.parse(target, mdp.n_states, mdp.n_actions, policy=pi, grid=mdp.grid,
                       action_shape=mdp.action_shape)
    phi = basis.matrix
    if like is not None:
        if not isinstance(like, ProjectedSystem):
            raise ValidationTypeError(f"like must be a ProjectedSystem (another target's), "
                                      f"got {type(like).__name__}")
        if (like.mdp is not mdp or like.basis is not basis
                or not (like.policy is policy or np.array_equal(like.policy, pi))
                or like.temperature != temperature):
            raise ValidationError("like: a system of the same mdp, policy, basis and "
                                  "temperature (another target's), got another problem")
        if density is not None and (like.density.factored or density is not like.n):
            # (to rounding, 1e-12 relative: a named density is rebuilt, a factored one
            # made whole)
            if not np.allclose(resolve_density(mdp, pi, density), like.n, rtol=1e-12,
                               atol=0.0):
                raise ValidationError("like: its density differs from this one")
        n = like.density  # (one density for all the systems built alike)
        diag, chol, cond, shared = (like.gram_diag, like.chol_t, like.condition_blocks,
                                    like.shared)
        ent = like.entropy
    else:
        on_policy = density is None or (isinstance(density, str) and density == "on-policy")
        shared, ent = {}, _entropy(pi)     # (pi checked above)
        if on_policy:       # P_pi kept: the classic chain and a block of X_L can be it
            shared["state_chain"] = mdp.state_matrix(pi)
            n = _on_policy_density(mdp, pi, shared["state_chain"])
        else:
            n = _Density(resolve_density(mdp, pi, density))
        chol = diag = cond = None
        if 8.0 * basis.n_columns**2 * mdp.n_states <= GRAM_HOLD_MAX_BYTES:
            # the blocks kept once, with L
            chol, diag, pivots = _factor_states(n, basis, 0, mdp.n_states, basis.n_columns)
            cond = _warn_ill_conditioned(*_checked_condition(n, basis, chol, diag, pivots),
                                         _GRAM)
    m = tgt.mean_features(pi, basis)
    mt = np.ascontiguousarray(m.T)
    if chol is not None:
        Vm = cho_solve_t(chol, mt).T
    else:       # the blocks one block of states at a time, factorised and dropped
        Vm, worst = np.empty_like(m), (0.0, 0)
        for s0, s1 in _gram_ranges(mdp.n_states):
            factor, d, pivots = _factor_states(n, basis, s0, s1, basis.n_columns)
            if cond is None:        # (a lender's blocks were checked when it was built)
                try:
                    worst = max(worst, _checked_condition(n, basis, factor, d, pivots, s0))
                except SingularSystemError:
                    _report_singular_blocks(n, basis)    # all the singular states named
                    raise
            Vm[s0:s1] = cho_solve_t(factor, np.ascontiguousarray(mt[:, s0:s1])).T
        if cond is None:
            cond = _warn_ill_conditioned(*worst, _GRAM)

    def weights(s0, s1):     # the chain's (S, A) weights, one block of states at a time
        return n.rows(s0, s1) * (Vm[s0:s1] @ phi.T)

    chain = _chain_from(mdp, weights, pi, shared, Vm, phi, n)  # (classic on-policy: P_pi)
    return ProjectedSystem(mdp, pi, basis, temperature, tgt, n, ent, diag, chol, m, Vm,
                           chain, cond, method, shared)


_GRAM = "the Gram block V_s = phi^T diag(n_s) phi"


#: :meth:`ProjectedSystem.local_coupling_norm` takes ``g_s`` as zero when it is within
#: this many ``K u`` of its rounding scale: 516 classic problems under d(s) pi(a|s)
#: (Garnets of 50 and 300 states, 16 to 128 actions, temperatures 0.2 to 100, DFT and
#: DCT bases, product grids) measure at most 0.08; 612 others (the band-limited target,
#: a behaviour density) at least 3e8. The margin is wide on both sides.
LOCAL_COUPLING_ROUNDING = 4.0
#: ... and only when that rounding allowance, ``c u tau_s``, is at most this: a larger
#: one could hide a real, small ``g_s`` (the Krylov route is then taken).
LOCAL_COUPLING_MAX_ERROR = 1e-8
#: Whole-array tests that usually fail at once (a local coupling, chain weights that are
#: the policy) look at this many states before the rest.
PROBE_STATES = 64


def _block_diagonal(blocks: np.ndarray):
    """The block-diagonal matrix of per-state blocks (S, p, q), (S p, S q), as BSR (a
    view of C-contiguous blocks, else a contiguous copy), or the blocks themselves when
    ``p`` or ``q`` is 0. Its products cost 0.27-0.53 ms at ``S = 10^4`` with 5 x 5 to
    12 x 5 blocks, against 0.6-0.8 ms for the same ``einsum`` (which the Woodbury
    coupling products make four of per Lanczos step)."""
    S, p, q = blocks.shape
    if p == 0 or q == 0:
        return blocks
    return sp.bsr_matrix((np.ascontiguousarray(blocks), np.arange(S), np.arange(S + 1)),
                         shape=(S * p, S * q))


def _times_block_diagonal(matrix, x: np.ndarray) -> np.ndarray:
    """``matrix`` from :func:`_block_diagonal` (or per-state blocks (S, p, q)) times ``x``
    (S, q, ...) -> (S, p, ...)."""
    if isinstance(matrix, np.ndarray):
        return np.einsum("skl,sl...->sk...", matrix, x)
    S = x.shape[0]
    flat = np.reshape(x, (S * x.shape[1],) if x.ndim == 2 else (S * x.shape[1], -1))
    return np.asarray(matrix @ flat).reshape((S, matrix.shape[0] // S) + x.shape[2:])


def _largest_two_norm(blocks: np.ndarray) -> float:
    """``max_s |B_s|_2`` of blocks (n, r, c), from the r x r eigenproblems of
    ``B_s B_s^T``."""
    return float(np.sqrt(max(np.linalg.eigvalsh(blocks @ np.swapaxes(blocks, 1, 2))[:, -1]
                             .max(initial=0.0), 0.0)))


def _gram_ranges(n_states: int) -> list[tuple[int, int]]:
    """The blocks of states in which Gram blocks that are not held are rebuilt."""
    return row_blocks(n_states, rows=GRAM_BLOCK_STATES)


def _factor_states(n: _Density, basis: FourierBasis, s0: int, s1: int, k: int):
    """``(factor, diag, pivots)`` of the leading ``k x k`` Gram blocks of states
    ``s0 .. s1 - 1``, built from the density ``n`` and factorised in place
    (:func:`~fourier_sac._batched.cholesky_t`)."""
    full = k == basis.n_columns
    V = gram_blocks_t(n.rows(s0, s1), basis.matrix[:, :k],
                      basis.tensor_factors() if full else None)
    diag = np.einsum("jjs->js", V).copy()
    factor, pivots = cholesky_t(V, overwrite=True)
    return factor, diag, pivots


def _report_singular_blocks(n: _Density, basis: FourierBasis):
    """Raise the held path's error, naming every singular state (a failed block's check
    names only its own; the error path may hold all the blocks at once)."""
    _checked_condition(n, basis, *_factor_states(n, basis, 0, n.shape[0], basis.n_columns))


def _checked_condition(n, basis, chol, diag, pivots, offset: int = 0) -> tuple[float, int]:
    """:func:`_gram_condition` of the factorised blocks of states ``offset ..``; a
    singular block raises with the density's support hint."""
    try:
        return _gram_condition(chol, diag, pivots, _GRAM, offset)
    except SingularSystemError as exc:
        raise SingularSystemError(f"{exc}{_support_hint(n.whole(), basis.n_columns)}"
                                  ) from None


@dataclass(frozen=True, eq=False)
class FixedPoint:
    """A projected soft-Bellman fixed point.

    Attributes
    ----------
    omega : (S, K) ndarray
        Coefficients, columns ``[low | high]``.
    q : (S, A) ndarray
        The critic ``Phi omega`` (formed on first access).
    n_low : int
    target : Target
    residual : float
        Bound on the relative projected Bellman residual
        ``|Phi^T N (T_G q - q)| / |Phi^T N T_G q|``, computed from the ``S x S`` solution
        without another pass over the transitions.
    condition_blocks : float
        Largest condition number of the Gram blocks ``V_s``.
    condition_system : float or None
        1-norm condition estimate of ``I - discount P_G`` (dense solves only).
    solve_info : SolveInfo
    system : ProjectedSystem
        The pieces, for operators and analyses.

    Notes
    -----
    ``omega_lowres``, ``coupling`` (dense), ``coupling_operator``, ``radius`` and
    ``coupling_norm`` are computed on first access, so large problems never build the
    dense coupling and pay for the low-resolution system only when asked.
    """

    omega: np.ndarray
    n_low: int
    target: Target
    residual: float
    condition_blocks: float
    condition_system: float | None
    solve_info: SolveInfo
    system: ProjectedSystem = field(repr=False)

    def __repr__(self) -> str:
        S, K = self.omega.shape
        # lazy quantities only once computed: a repr never starts a solve
        lazy = cached(self, "radius", "coupling_norm")
        if "radius" in lazy:  # enough digits to tell 0.99999 from divergence
            lazy["radius"] = Raw(f"{lazy['radius']:.6g}")
        return one_line(self, target=self.target.name, S=S, K=K, n_low=self.n_low,
                        residual=self.residual, method=self.solve_info.method,
                        condition_blocks=self.condition_blocks,
                        condition_system=self.condition_system, **lazy)

    @cached_property
    def q(self) -> np.ndarray:
        """The critic ``Phi omega``, (S, A), formed on first access (an ``(S, A)`` array:
        :meth:`q_rows` gives it a block of states at a time)."""
        return self.omega @ self.system.basis.matrix.T

    def q_rows(self, s0: int, s1: int) -> np.ndarray:
        """The critic on states ``s0 .. s1 - 1``, (s1 - s0, A)."""
        return self.omega[s0:s1] @ self.system.basis.matrix.T

    @cached_property
    def omega_lowres(self) -> np.ndarray:
        """The low-resolution solution ``M_LL^{-1} r_soft^L``, (S, n_low).

        The same target on the low band alone (eq. WL_1_OLS); computed on first access.
        """
        return self.system.lowres_solution()

    @property
    def omega_low(self) -> np.ndarray:
        """``omega^L``, (S, n_low)."""
        return self.omega[:, : self.n_low]

    @property
    def omega_high(self) -> np.ndarray:
        """``omega^H``, (S, K - n_low)."""
        return self.omega[:, self.n_low :]

    @property
    def value(self) -> np.ndarray:
        """The value the actor sees, ``E_{a ~ pi}[q(s, a)]``, (S,)."""
        return (self.system.policy * self.q).sum(axis=1)

    @cached_property
    def coupling_operator(self) -> spla.LinearOperator:
        """``Gamma^LH`` as a LinearOperator (state-major rows and columns)."""
        return self.system.coupling_operator()

    @cached_property
    def coupling(self) -> np.ndarray:
        """Dense ``Gamma^LH = M_LL^{-1} M_LH``, (S*n_low, S*(K - n_low)), state-major."""
        return self.system.coupling()

    @cached_property
    def coupling_norm(self) -> float:
        """Spectral norm of ``Gamma^LH`` (:func:`fourier_sac.spectral.coupling_norm`)."""
        return coupling_norm(self.system, dense=lambda: self.coupling)

    @cached_property
    def radius(self) -> float:
        """Spectral radius of projected value iteration, ``rho(discount * P_G)``
        (:func:`fourier_sac.spectral.chain_radius`)."""
        return chain_radius(self.system.chain, self.system.discount)

    @property
    def diverges(self) -> bool:
        """Whether projected value iteration on this target diverges (``radius >= 1``)."""
        return self.radius >= 1.0


def solve_fixed_point(mdp: TabularMDP, policy: np.ndarray, basis: FourierBasis,
                      temperature: float, target="classic", density=None, *,
                      method: str = "auto") -> FixedPoint:
    """Solve the projected soft Bellman equation ``M(G) omega = r_soft``.

    Parameters
    ----------
    mdp : TabularMDP
    policy : (S, A) ndarray
        Row-stochastic policy being evaluated.
    basis : FourierBasis
        Per-state action basis ``phi``; must have ``mdp.n_actions`` actions.
    temperature : float, >= 0
        Entropy temperature (the paper's alpha); 0 gives hard evaluation.
    target : str, (A, A) or (S, A, A) ndarray, or Target
        ``"classic"``, ``"bandlimited"``, ``"sinc:TAPS"`` or ``"gaussian"``, a filter, or
        a :class:`~fourier_sac.targets.Target`.
        The target critic: ``Phi omega``, the ideal low-pass ``Phi^L omega^L``, or a
        filter ``H`` applied along the action axis to ``Phi omega`` (``"sinc:TAPS"`` and
        ``"gaussian"``: the paper's sinc filter and the Gaussian kernel at the policy's
        own width, :meth:`~fourier_sac.targets.Target.parse_spec`).
    density : None, a name of :data:`~fourier_sac.densities.DENSITY_NAMES` or (S, A) ndarray
        The state-action weighting ``N`` (default: on-policy stationary ``d(s) pi(a|s)``);
        a name is built by :func:`~fourier_sac.densities.resolve_density` with its default
        options (``mixing=0.1``, ``behaviour_factor=4.0``), pass an array for others.
    method : {"auto", "dense", "krylov", "gmres", "splu"}
        How to solve the ``S x S`` system.

    Returns
    -------
    FixedPoint

    Raises
    ------
    ValueError
        On invalid input (shapes, stochasticity, temperature, density, target).
    SingularSystemError
        If a Gram block ``V_s`` or ``I - discount P_G`` is singular to working precision
        (the target has no unique fixed point); an ``IllConditionedWarning`` is issued
        when they are merely ill-conditioned.

    Examples
    --------
    >>> from fourier_sac import garnet, FourierBasis, uniform_policy, exact_soft_q
    >>> mdp = garnet(20, 16, rng=0)
    >>> basis = FourierBasis(16, cutoff=2, max_frequency=5)
    >>> pi = uniform_policy(20, 16)
    >>> fp = solve_fixed_point(mdp, pi, basis, temperature=0.3, target="classic")
    >>> fp.omega_low.shape, fp.omega_high.shape, fp.coupling.shape
    ((20, 5), (20, 6), (100, 120))
    >>> fp.residual < 1e-10
    True

    At the uniform policy the band-limited target gives the same fixed point:

    >>> bl = solve_fixed_point(mdp, pi, basis, 0.3, target="bandlimited")
    >>> bool(np.abs(bl.q - fp.q).max() < 1e-10)
    True
    """
    system = projected_system(mdp, policy, basis, temperature, target, density, method=method)
    return _solve(system)


def _reward_features(mdp, n: _Density, features: np.ndarray) -> np.ndarray:
    """``phi^T (n_s * r_s)`` per state, (S, k), for ``features`` (A, k): block by block of
    states (:meth:`~fourier_sac.mdp.TabularMDP.state_ranges`; no (S, A) product)."""
    return np.concatenate([(n.rows(s0, s1) * mdp.reward_rows(s0, s1)) @ features
                           for s0, s1 in mdp.state_ranges()])


def _project_next(mdp, values: np.ndarray, n: _Density, features: np.ndarray,
                  discount: float | None = None) -> np.ndarray:
    """``phi^T (n_s * E[values](s, .))`` per state, (S, k): one pass, reduced per block;
    with ``discount``, ``phi^T (n_s * (r_s + discount E[values](s, .)))``."""
    if discount is None:
        def reduce(s0, s1, e):
            return (n.rows(s0, s1) * e) @ features
    else:
        def reduce(s0, s1, e):
            return (n.rows(s0, s1) * (mdp.reward_rows(s0, s1) + discount * e)) @ features
    return mdp.expect_next(values, reduce=reduce)


def _solve(system: ProjectedSystem) -> FixedPoint:
    mdp, basis, n = system.mdp, system.basis, system.density
    gamma, alpha = mdp.discount, system.temperature
    phi, L = basis.matrix, basis.n_low
    m = system.mean_features
    # The entropy term enters through the chain: w_s . E[entropy](s) = (P_G entropy)(s), so
    # the soft reward r - discount P_pi Omega = r + discount alpha E[entropy] needs no pass.
    # The chain's reward b_s = (V_s^-1 m_s) . Phi^T N_s r_s is w_s . r_s; where the chain is
    # P_pi (classic, on-policy) w_s = pi_s, so neither the reward features nor the weights
    # are needed before the solve, and the features of r + discount E[...] are one product
    # (in memory, where the rewards are a view: a store would read them twice)
    by_policy = (system.chain is system.shared.get("state_chain")
                 and isinstance(mdp, TabularMDP))
    if by_policy:
        b = np.einsum("sa,sa->s", system.policy, mdp.rewards)
        c = None
    else:
        c = _reward_features(mdp, n, phi)
        b = np.einsum("sk,sk->s", system.gram_solved, c)
    if alpha > 0:
        b = b + gamma * alpha * (system.chain @ system.entropy)
    v = system.solver.solve(b)
    info = system.solver.info
    aH = alpha * system.entropy
    if c is None:
        rhs = _project_next(mdp, aH + v, n, phi, discount=gamma)
    else:
        rhs = c + gamma * _project_next(mdp, aH + v, n, phi)
    omega = system.solve_gram(rhs)
    # A-posteriori check of Phi^T N (T_G q - q) = 0 from omega alone: with v' = m . omega
    # the block equations leave the residual discount * phi^T (n_s * E[v' - v]), whose norm
    # is at most discount * max|v' - v| * |n|_F because every E[.] is an average.
    dv = float(np.abs(np.einsum("sk,sk->s", m, omega) - v).max())
    # (BLAS nrm2, scaled: no overflow for values near the float range)
    scale = sla.norm(rhs.ravel(), check_finite=False) or 1.0
    residual = float(gamma * dv * n.norm() / scale)
    if not np.isfinite(residual) or residual > 1e-6:
        raise SingularSystemError(
            f"the projected fixed point failed its residual check: relative residual "
            f"{residual:.3g} (condition of the Gram blocks {system.condition_blocks:.3g})"
        )
    cond_sys = None if info.rcond is None else 1.0 / info.rcond
    return FixedPoint(omega, L, system.target, residual, system.condition_blocks,
                      cond_sys, info, system)


# --------------------------------------------------------------------------
# Dense reference: the paper's matrices, formed explicitly (small problems).
# --------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class ProjectedBlocks:
    """The paper's dense matrices for one problem, in the paper's ordering.

    Rows and columns are band-major then state-major: the first ``S * n_low`` indices
    are ``(s, k)`` for the low columns (``s * n_low + k``), the rest ``(s, k)`` for the
    high columns. ``V = Phi^T N Phi``, ``U = discount Phi^T N P_pi Phi``, ``Delta = V - U``
    (the classic system), ``M = Phi^T N (Phi - discount P_pi G)`` (the target's system),
    ``r_soft = Phi^T N (r - discount P_pi Omega)``.
    """

    V: np.ndarray
    U: np.ndarray
    Delta: np.ndarray
    M: np.ndarray
    r_soft: np.ndarray
    n_states: int
    n_low: int
    n_high: int
    target: Target

    def __repr__(self) -> str:
        return one_line(self, target=self.target.name, S=self.n_states, n_low=self.n_low,
                        n_high=self.n_high, M=self.M, r_soft=self.r_soft)

    def block(self, name: str, part: str) -> np.ndarray:
        """A sub-block, e.g. ``block("V", "LH")`` for ``V_LH``."""
        mat = getattr(self, name)
        cut = self.n_states * self.n_low
        rows = slice(0, cut) if part[0] == "L" else slice(cut, None)
        if mat.ndim == 1:
            return mat[rows]
        cols = slice(0, cut) if part[1] == "L" else slice(cut, None)
        return mat[rows, cols]

    def to_state_major(self, x: np.ndarray) -> np.ndarray:
        """Band-major coefficient vector ``(S*K,)`` -> ``(S, K)`` array."""
        S, L = self.n_states, self.n_low
        return np.hstack([x[: S * L].reshape(S, L), x[S * L :].reshape(S, self.n_high)])


class DenseProjectedSystem:
    """The dense twin of :class:`ProjectedSystem`: the same operators, from the paper's
    explicit matrices (:func:`projected_blocks`).

    Attributes ``M`` and ``V`` are ``(S*K, S*K)`` and ``reward_features`` ``(S, K)``, all
    state-major (row ``s * K + k``); ``M_LL`` and ``M_LH`` are the paper's blocks
    (state-major within each band). For small problems and for tests: every ``apply_*``
    method takes and returns the same state-major arrays as its structured counterpart
    (``(S, K[, m])`` for ``M``, ``(S, n_low[, m])`` and ``(S, n_high[, m])`` for the
    blocks), computed by dense products and one LU of ``M`` and of ``M_LL``.

    Parameters
    ----------
    blocks : ProjectedBlocks

    Examples
    --------
    >>> from fourier_sac import garnet, FourierBasis, uniform_policy
    >>> mdp, basis = garnet(6, 8, rng=0), FourierBasis(8, 1, 3)
    >>> system = projected_system(mdp, uniform_policy(6, 8), basis, 0.5, "bandlimited")
    >>> twin = system.dense()
    >>> y = np.random.default_rng(0).standard_normal((6, 7))
    >>> bool(np.allclose(twin.apply_m_inv(y), system.apply_m_inv(y), atol=1e-12))
    True
    """

    def __init__(self, blocks: ProjectedBlocks):
        S, L, n_high = blocks.n_states, blocks.n_low, blocks.n_high
        self.blocks, self.n_states, self.n_low, self.n_high = blocks, S, L, n_high
        self.n_features = K = L + n_high
        s, k = np.divmod(np.arange(S * K), K)
        # state-major (s, k) -> the band-major index of the paper's ordering
        self._perm = np.where(k < L, s * L + k, S * L + s * n_high + (k - L))
        ix = np.ix_(self._perm, self._perm)
        self.M, self.V = blocks.M[ix], blocks.V[ix]
        self.reward_features = blocks.r_soft[self._perm].reshape(S, K)
        self.M_LL, self.M_LH = blocks.block("M", "LL"), blocks.block("M", "LH")

    @cached_property
    def _lu(self):
        return sla.lu_factor(self.M)

    @cached_property
    def _lu_low(self):
        return sla.lu_factor(self.M_LL)

    def __repr__(self) -> str:
        return one_line(self, target=self.blocks.target.name, S=self.n_states,
                        K=self.n_features, n_low=self.n_low)

    @staticmethod
    def _apply(matrix_or_lu, x: np.ndarray, rows: int, *, solve=False, trans=False):
        flat = x.reshape((x.shape[0] * x.shape[1],) + x.shape[2:])
        if solve:
            out = sla.lu_solve(matrix_or_lu, flat, trans=1 if trans else 0)
        else:
            out = (matrix_or_lu.T if trans else matrix_or_lu) @ flat
        return out.reshape((x.shape[0], rows) + x.shape[2:])

    def apply_m(self, omega):
        """``M omega`` for ``omega`` (S, K[, m])."""
        return self._apply(self.M, omega, self.n_features)

    def apply_m_t(self, y):
        """``M^T y`` for ``y`` (S, K[, m])."""
        return self._apply(self.M, y, self.n_features, trans=True)

    def apply_m_inv(self, y):
        """``M^{-1} y`` for ``y`` (S, K[, m])."""
        return self._apply(self._lu, y, self.n_features, solve=True)

    def apply_m_inv_t(self, z):
        """``M^{-T} z`` for ``z`` (S, K[, m])."""
        return self._apply(self._lu, z, self.n_features, solve=True, trans=True)

    def apply_mll(self, y):
        """``M_LL y`` for ``y`` (S, n_low[, m])."""
        return self._apply(self.M_LL, y, self.n_low)

    def apply_mll_t(self, y):
        """``M_LL^T y`` for ``y`` (S, n_low[, m])."""
        return self._apply(self.M_LL, y, self.n_low, trans=True)

    def apply_mll_inv(self, y):
        """``M_LL^{-1} y`` for ``y`` (S, n_low[, m])."""
        return self._apply(self._lu_low, y, self.n_low, solve=True)

    def apply_mll_inv_t(self, y):
        """``M_LL^{-T} y`` for ``y`` (S, n_low[, m])."""
        return self._apply(self._lu_low, y, self.n_low, solve=True, trans=True)

    def apply_mlh(self, x):
        """``M_LH x`` for ``x`` (S, n_high[, m]) -> (S, n_low[, m])."""
        return self._apply(self.M_LH, x, self.n_low)

    def apply_mlh_t(self, z):
        """``M_LH^T z`` for ``z`` (S, n_low[, m]) -> (S, n_high[, m])."""
        return self._apply(self.M_LH, z, self.n_high, trans=True)

    def coupling(self) -> np.ndarray:
        """``Gamma^LH = M_LL^{-1} M_LH``, (S*n_low, S*n_high), state-major."""
        return sla.lu_solve(self._lu_low, self.M_LH)

    def coupling_operator(self) -> spla.LinearOperator:
        """``Gamma^LH`` as a LinearOperator, like :meth:`ProjectedSystem.coupling_operator`."""
        return spla.aslinearoperator(self.coupling())


def projected_blocks(mdp: TabularMDP, policy: np.ndarray, basis: FourierBasis,
                     temperature: float, target="classic", density=None, *,
                     max_bytes: float = DENSE_REFERENCE_MAX_BYTES) -> ProjectedBlocks:
    """Form ``V``, ``U``, ``Delta``, ``M`` and ``r_soft`` densely (explicit ``P_pi`` and ``Phi``).

    An independent reference for :func:`solve_fixed_point`: it builds the
    ``SA x SA`` matrix ``P_pi`` and the ``SA x SK`` matrix ``Phi``, so it is only for
    small problems (refused above ``max_bytes`` of memory).

    Examples
    --------
    >>> from fourier_sac import garnet, FourierBasis, uniform_policy
    >>> mdp = garnet(5, 8, rng=1)
    >>> blk = projected_blocks(mdp, uniform_policy(5, 8), FourierBasis(8, 1, 3), 0.5)
    >>> blk.V.shape, blk.block("V", "LH").shape
    ((35, 35), (15, 20))
    >>> float(np.abs(blk.block("V", "LH")).max()) < 1e-14    # uniform policy, on-policy
    True
    """
    pi = check_policy(policy, mdp.n_states, mdp.n_actions)
    temperature = check_temperature(temperature)
    check_basis(basis, mdp.n_actions, action_shape=mdp.action_shape)
    tgt = Target.parse(target, mdp.n_states, mdp.n_actions, policy=pi, grid=mdp.grid,
                       action_shape=mdp.action_shape)
    S, A = mdp.n_states, mdp.n_actions
    need = 8.0 * (S * A) ** 2 * 2
    if need > max_bytes:
        raise ValidationError(f"projected_blocks would need {need / 1e9:.1f} GB for P_pi at "
                         f"S*A = {S * A}; it is a dense reference for small problems")
    n = resolve_density(mdp, pi, density).ravel()
    P = mdp.to_dense().transitions.reshape(S * A, S)
    P_pi = (P[:, :, None] * pi[None, :, :]).reshape(S * A, S * A)
    L = basis.n_low
    eye = np.eye(S)
    # Columns band-major: [kron(I, phi_L) | kron(I, phi_H)].
    Phi = np.hstack([np.kron(eye, basis.low), np.kron(eye, basis.high)])
    Gs = tgt.action_map(basis, S)
    G = np.zeros((S * A, S * basis.n_columns))
    for s in range(S):
        rows = slice(s * A, (s + 1) * A)
        G[rows, s * L : (s + 1) * L] = Gs[s][:, :L]
        G[rows, S * L + s * basis.n_high : S * L + (s + 1) * basis.n_high] = Gs[s][:, L:]
    # Omega = temperature * log pi; entries with pi = 0 never matter (P_pi weights them by 0).
    with np.errstate(divide="ignore"):
        Omega = np.where(pi > 0, temperature * np.log(np.where(pi > 0, pi, 1.0)), 0.0).ravel()
    PhiTN = Phi.T * n[None, :]
    V = PhiTN @ Phi
    U = mdp.discount * PhiTN @ (P_pi @ Phi)
    M = PhiTN @ (Phi - mdp.discount * (P_pi @ G))
    r_soft = PhiTN @ (mdp.rewards.ravel() - mdp.discount * (P_pi @ Omega))
    return ProjectedBlocks(V, U, V - U, M, r_soft, S, L, basis.n_high, tgt)


def dense_fixed_point(blocks: ProjectedBlocks) -> np.ndarray:
    """``omega = M^{-1} r_soft`` by ``numpy.linalg.solve``; returns ``(S, K)``."""
    return blocks.to_state_major(np.linalg.solve(blocks.M, blocks.r_soft))


def block_closed_form(blocks: ProjectedBlocks) -> tuple[np.ndarray, np.ndarray]:
    """The paper's block closed forms; returns ``(omega_low (S, L), omega_high (S, n_high))``.

    Classic (eqs. WH_2_classic, WL_1_classic)::

        omega^H = (Delta_HH - Delta_HL Delta_LL^{-1} Delta_LH)^{-1}
                  (r^H - Delta_HL Delta_LL^{-1} r^L)
        omega^L = Delta_LL^{-1} (r^L - Delta_LH omega^H)

    Band-limited (eqs. WH_2, WL_1): the same with ``V_HH`` for ``Delta_HH`` and
    ``V_LH`` for ``Delta_LH``. A filtered target uses the Schur complement of its ``M``.
    """
    b = blocks
    r_L, r_H = b.block("r_soft", "L"), b.block("r_soft", "H")
    D_LL, D_HL = b.block("Delta", "LL"), b.block("Delta", "HL")
    if b.target.kind == "classic":
        M_LH, M_HH = b.block("Delta", "LH"), b.block("Delta", "HH")
        M_LL, M_HL = D_LL, D_HL
    elif b.target.kind == "bandlimited":
        M_LH, M_HH = b.block("V", "LH"), b.block("V", "HH")
        M_LL, M_HL = D_LL, D_HL
    else:
        M_LL, M_LH = b.block("M", "LL"), b.block("M", "LH")
        M_HL, M_HH = b.block("M", "HL"), b.block("M", "HH")
    lu = sla.lu_factor(M_LL)
    schur = M_HH - M_HL @ sla.lu_solve(lu, M_LH)
    omega_H = np.linalg.solve(schur, r_H - M_HL @ sla.lu_solve(lu, r_L))
    omega_L = sla.lu_solve(lu, r_L - M_LH @ omega_H)
    S = b.n_states
    return omega_L.reshape(S, b.n_low), omega_H.reshape(S, b.n_high)
