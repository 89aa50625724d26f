"""Tabular MDPs with a discretised one-dimensional action axis.

A :class:`TabularMDP` holds ``p(s' | s, a)`` either as a dense ``(S, A, S)`` array or as
a ``scipy.sparse`` matrix of shape ``(S*A, S)`` whose row ``s*A + a`` is
``p(. | s, a)``. Every solver in the package touches the transitions only through
:meth:`TabularMDP.expect_next` (``sum_s' p(s'|s,a) v(s')``), its adjoint
:meth:`TabularMDP.propagate` (``sum_{s,a} w(s,a) p(s'|s,a)``) and
:meth:`TabularMDP.state_matrix` (``sum_a w(s,a) p(s'|s,a)``), so the sparse form stays
sparse all the way through.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ._limits import TO_DENSE_MAX_BYTES
from ._validation import (
    GRIDS,
    as_float_array,
    as_rng,
    check_action_shape,
    check_discount,
    check_distribution,
    check_finite,
    check_grid,
    check_int,
    check_nonnegative,
    check_row_stochastic,
    check_shape,
)
from .errors import ValidationError

__all__ = ["TabularMDP", "action_grid", "GRIDS"]


def action_grid(n_actions, grid: str = "periodic") -> np.ndarray:
    """Coordinates of the action grid in ``[-1, 1]`` (per axis on a product grid).

    Parameters
    ----------
    n_actions : int or tuple of int
        Number of grid points ``A``, or the axis sizes ``(A_1, ..., A_d)`` of a product
        grid whose actions are flattened in row-major (C) order.
    grid : {"periodic", "interval"}
        ``"periodic"``: ``A`` equispaced points on the circle ``[-1, 1)``,
        ``x_a = -1 + 2a/A`` (the real DFT's natural grid). ``"interval"``: the cell
        centres ``x_a = -1 + (2a + 1)/A`` of ``A`` equal cells of ``[-1, 1]`` (the
        DCT-II's natural grid). Every axis of a product grid has this geometry.

    Returns
    -------
    x : (A,) ndarray, or (A, d) for a product grid of ``d >= 2`` axes

    Examples
    --------
    >>> action_grid(4, "periodic")
    array([-1. , -0.5,  0. ,  0.5])
    >>> action_grid(4, "interval")
    array([-0.75, -0.25,  0.25,  0.75])
    >>> action_grid((2, 3), "interval")[:4]
    array([[-0.5       , -0.66666667],
           [-0.5       ,  0.        ],
           [-0.5       ,  0.66666667],
           [ 0.5       , -0.66666667]])
    """
    check_grid(grid)
    if isinstance(n_actions, (tuple, list)):
        shape = check_action_shape(n_actions)
        if len(shape) == 1:
            return action_grid(shape[0], grid)
        axes = [action_grid(n, grid) for n in shape]
        mesh = np.meshgrid(*axes, indexing="ij")
        return np.stack([m.ravel() for m in mesh], axis=1)
    n_actions = check_int(n_actions, "n_actions", minimum=1)
    a = np.arange(n_actions)
    if grid == "periodic":
        return -1.0 + 2.0 * a / n_actions
    return -1.0 + (2.0 * a + 1.0) / n_actions


def weighted_rows(w: np.ndarray, rows) -> sp.csr_matrix:
    """``W[(j, s), s'] = sum_a w[j, s, a] rows[s*A + a, s']`` for weights ``(m, n, A)`` and
    the CSR rows ``(n*A, S)`` of ``n`` states: the ``(m*n, S)`` stack that
    :meth:`TabularMDP.state_matrix` returns (one sparse product with the block-diagonal
    matrix whose row ``(j, s)`` holds ``w[j, s, :]`` in columns ``s*A .. s*A + A - 1``)."""
    m, n, A = w.shape
    # 32-bit index arrays while they fit (scipy converts 64-bit ones to 32 bits, a copy)
    index = np.int32 if m * n * A < np.iinfo(np.int32).max else np.int64
    cols = np.arange(n * A, dtype=index)
    if m > 1:
        cols = np.tile(cols, m)
    indptr = np.arange(0, m * n * A + 1, A, dtype=index)
    B = sp.csr_matrix((w.ravel(), cols, indptr), shape=(m * n, n * A))
    return (B @ rows).tocsr()


def block_state_rows(weights: np.ndarray, rows):
    """``W[s, s'] = sum_a weights[s, a] p(s'|s, a)`` for the states of one block: ``weights``
    ``(n, A)`` and the block's transition rows ``(n*A, S)`` (CSR, or a dense array), as
    :meth:`TabularMDP.blocks` and :meth:`ChunkedMDP.blocks
    <fourier_sac.store.ChunkedMDP.blocks>` yield them -> ``(n, S)`` (CSR or dense)."""
    n, A = weights.shape
    if sp.issparse(rows):
        return weighted_rows(weights[None], rows)
    return np.matmul(weights[:, None, :], np.reshape(rows, (n, A, -1)))[:, 0]


def _transition_sizes(P) -> tuple[int, int] | None:
    """``(S, A)`` implied by the transitions alone (``None`` when they are malformed)."""
    shape = getattr(P, "shape", None)
    if shape is None:
        shape = np.shape(P)
    if sp.issparse(P) and len(shape) == 2 and shape[1] > 0 and shape[0] % shape[1] == 0:
        return shape[1], shape[0] // shape[1]
    if not sp.issparse(P) and len(shape) == 3 and shape[0] == shape[2]:
        return shape[0], shape[1]
    return None


def _check_rewards_match(P, reward_shape: tuple[int, int]) -> None:
    """Name a transposed ``(A, S)`` reward array as such (a generic shape mismatch would
    blame the well-formed transitions)."""
    sizes = _transition_sizes(P)
    if sizes is None or tuple(reward_shape) == sizes:
        return
    S, A = sizes
    if tuple(reward_shape) != (A, S):
        return  # the shape checks of the transitions name the mismatch
    hint = " (transposed? pass rewards.T)"
    raise ValidationError(
        f"rewards must have shape (S, A) = ({S}, {A}) to match the transitions "
        f"({S} states, {A} actions), got {tuple(reward_shape)}{hint}"
    )


class ActionGridMixin:
    """The action-grid properties of an MDP with ``action_shape`` and ``grid`` (in memory
    or on disk: one definition for both)."""

    @property
    def n_action_dims(self) -> int:
        """Number of action axes ``d`` (``len(action_shape)``)."""
        return len(self.action_shape)

    @property
    def actions(self) -> np.ndarray:
        """Coordinates of the action grid in ``[-1, 1]``: (A,), or (A, d) on a product grid."""
        return action_grid(self.action_shape, self.grid)


@dataclass(frozen=True, eq=False)
class TabularMDP(ActionGridMixin):
    """A finite discounted MDP whose actions sit on a grid (one axis, or a product of axes).

    Parameters
    ----------
    transitions : (S, A, S) ndarray or scipy.sparse matrix of shape (S*A, S)
        ``p(s' | s, a)``. Sparse input is stored as CSR and never densified.
    rewards : (S, A) ndarray
        Expected reward ``r(s, a)``.
    discount : float
        The paper's ``gamma``, in ``[0, 1)``.
    initial : (S,) ndarray, optional
        Initial state distribution (uniform by default).
    grid : {"periodic", "interval"}
        Geometry of the action axis (of every axis); see :func:`action_grid`.
    action_shape : tuple of int, optional
        ``(A_1, ..., A_d)`` for a product action grid, actions flattened in row-major (C)
        order, so every ``(S, A)`` and ``(S*A, S)`` array keeps its meaning; the product
        must equal ``A``. Default ``(A,)``: one axis.

    Examples
    --------
    >>> import numpy as np
    >>> P = np.full((2, 3, 2), 0.5)
    >>> mdp = TabularMDP(transitions=P, rewards=np.zeros((2, 3)), discount=0.9)
    >>> mdp.n_states, mdp.n_actions, mdp.is_sparse
    (2, 3, False)
    >>> mdp.expect_next(np.array([1.0, 3.0]))
    array([[2., 2., 2.],
           [2., 2., 2.]])
    """

    transitions: np.ndarray | sp.csr_matrix
    rewards: np.ndarray
    discount: float
    initial: np.ndarray | None = None
    grid: str = "periodic"
    action_shape: tuple | None = None
    _flat: object = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        rewards = as_float_array(self.rewards, "rewards", ndim=2)
        S, A = rewards.shape
        if S < 1 or A < 1:
            raise ValidationError(
                f"rewards must have at least one state and action, got {rewards.shape}"
            )
        P = self.transitions
        _check_rewards_match(P, rewards.shape)
        if sp.issparse(P):
            P = sp.csr_matrix(P, dtype=float)
            check_shape(P, (S * A, S), "transitions (sparse, rows s*A + a)")
            P.sum_duplicates()
            check_finite(P.data, "transitions.data")
            if (P.data < 0).any():
                k = int(np.flatnonzero(P.data < 0)[0])
                row = int(np.searchsorted(P.indptr, k, side="right") - 1)
                raise ValidationError(
                    f"transitions[{row // A}, {row % A}, {P.indices[k]}] is {P.data[k]:.6g}, "
                    "expected >= 0"
                )
            sums = np.asarray(P.sum(axis=1)).reshape(S, A)
            flat = P
        else:
            P = as_float_array(P, "transitions", ndim=3)
            check_shape(P, (S, A, S), "transitions")
            check_nonnegative(P, "transitions")
            sums = P.sum(axis=2)
            flat = P.reshape(S * A, S)
        check_row_stochastic(sums, "transitions")
        discount = check_discount(self.discount)
        if self.initial is None:
            initial = np.full(S, 1.0 / S)
        else:
            initial = check_distribution(self.initial, S, "initial")
        check_grid(self.grid)
        shape = (A,) if self.action_shape is None else check_action_shape(self.action_shape)
        if int(np.prod(shape)) != A:
            raise ValidationError(
                f"action_shape {shape} holds {int(np.prod(shape))} actions but the MDP has "
                f"{A}; the product of the axis sizes must equal the number of actions")
        object.__setattr__(self, "action_shape", shape)
        object.__setattr__(self, "transitions", P)
        object.__setattr__(self, "rewards", rewards)
        object.__setattr__(self, "discount", discount)
        object.__setattr__(self, "initial", initial)
        object.__setattr__(self, "_flat", flat)

    # ------------------------------------------------------------------ shape
    @property
    def n_states(self) -> int:
        return self.rewards.shape[0]

    @property
    def n_actions(self) -> int:
        return self.rewards.shape[1]

    @property
    def is_sparse(self) -> bool:
        return sp.issparse(self.transitions)

    @property
    def flat_transitions(self):
        """Transitions as an ``(S*A, S)`` matrix (a view for dense, CSR for sparse)."""
        return self._flat

    @property
    def nonzero_transitions(self) -> int:
        """Number of nonzero transition probabilities ``p(s'|s,a) > 0``."""
        data = self._flat.data if self.is_sparse else self._flat
        return int(np.count_nonzero(data))

    @property
    def nnz(self) -> int:
        """Number of stored transition entries (``S*A*S`` when dense)."""
        return int(self._flat.nnz) if self.is_sparse else int(self._flat.size)

    def __repr__(self) -> str:
        from ._repr import one_line

        shape = {} if self.n_action_dims == 1 else {"action_shape": self.action_shape}
        return one_line(self, f"n_states={self.n_states}", f"n_actions={self.n_actions}",
                        "sparse" if self.is_sparse else "dense", nnz=self.nnz,
                        discount=self.discount, grid=self.grid, **shape)

    # ---------------------------------------------------- the streaming operations
    def blocks(self):
        """``(s0, s1, rows)`` for each block of states, as a store yields them
        (:meth:`ChunkedMDP.blocks <fourier_sac.store.ChunkedMDP.blocks>`): in memory one
        block, ``(0, S, flat_transitions)``. Computations written block by block run in
        bounded memory on a store and whole here."""
        yield 0, self.n_states, self._flat

    def reward_rows(self, s0: int, s1: int) -> np.ndarray:
        """The rewards of states ``s0 .. s1 - 1``, (s1 - s0, A) (a view)."""
        return self.rewards[s0:s1]

    def state_ranges(self) -> list[tuple[int, int]]:
        """The blocks of states ``(s0, s1)`` of :meth:`blocks`: in memory ``[(0, S)]``."""
        return [(0, self.n_states)]

    def expect_next(self, values: np.ndarray, reduce=None) -> np.ndarray:
        """``E[values(s') | s, a]`` for every state-action pair.

        Parameters
        ----------
        values : (S,) or (S, m) ndarray
        reduce : callable, optional
            ``reduce(s0, s1, e)`` of each block of states' expectations ``e``
            ``(s1 - s0, A[, m])``, returning an array of ``s1 - s0`` rows: the result is
            then these stacked (on a store, no ``(S, A)`` array is ever formed; in memory
            one block, all the states).

        Returns
        -------
        (S, A) or (S, A, m) ndarray, or the stacked reductions

        Examples
        --------
        >>> from fourier_sac.generators import garnet
        >>> mdp = garnet(5, 3, rng=0)
        >>> v = np.arange(5.0)
        >>> total = mdp.expect_next(v, reduce=lambda s0, s1, e: e.sum(axis=1))
        >>> bool(np.allclose(total, mdp.expect_next(v).sum(axis=1)))
        True
        """
        values = np.asarray(values, dtype=float)
        out = self._flat @ values
        out = np.asarray(out).reshape((self.n_states, self.n_actions) + values.shape[1:])
        return out if reduce is None else reduce(0, self.n_states, out)

    def propagate(self, weights: np.ndarray) -> np.ndarray:
        """``u(s') = sum_{s,a} weights[s, a] p(s' | s, a)``: the adjoint of :meth:`expect_next`.

        With ``weights`` a state-action distribution this is the next-state distribution;
        ``values . propagate(w) == sum(w * expect_next(values))`` for every ``values``.

        Parameters
        ----------
        weights : (S, A) or (S, A, m) ndarray

        Returns
        -------
        (S,) or (S, m) ndarray

        Examples
        --------
        >>> P = np.zeros((2, 1, 2)); P[0, 0, 1] = P[1, 0, 0] = 1.0
        >>> TabularMDP(P, np.zeros((2, 1)), 0.9).propagate(np.array([[0.25], [0.75]]))
        array([0.75, 0.25])
        """
        w = np.asarray(weights, dtype=float)
        S, A = self.n_states, self.n_actions
        out = self._flat.T @ w.reshape((S * A,) + w.shape[2:])
        return np.asarray(out).reshape((S,) + w.shape[2:])

    def state_matrix(self, weights: np.ndarray):
        """``W[s, s'] = sum_a weights[s, a] p(s' | s, a)``.

        With ``weights = policy`` this is the state chain ``P_pi``. Stacked weights of
        shape ``(m, S, A)`` give ``m`` such matrices from one pass over the transitions,
        returned stacked as an ``(m*S, S)`` matrix.

        ``weights`` may also be a function ``weights(s0, s1) -> (s1 - s0, A)`` of a block
        of states (:meth:`state_ranges`; a store makes them one block at a time).

        Returns
        -------
        (S, S) or (m*S, S) ndarray or CSR matrix
            Sparse when the transitions are sparse.
        """
        if callable(weights):
            weights = weights(0, self.n_states)
        w = np.asarray(weights, dtype=float)
        S, A = self.n_states, self.n_actions
        w = w.reshape(-1, S, A)
        m = w.shape[0]
        if self.is_sparse:
            out = weighted_rows(w, self._flat)
        else:
            # one (m x A) @ (A x S) product per state, by BLAS (5x an einsum at m = 5)
            out = np.swapaxes(np.matmul(np.swapaxes(w, 0, 1), self.transitions), 0, 1
                              ).reshape(m * S, S)
        return out

    # --------------------------------------------------------------- sampling
    def sample_next(self, states, actions, rng=None) -> np.ndarray:
        """Draw ``s' ~ p(. | s, a)`` for arrays of states and actions (seeded)."""
        rng = as_rng(rng)
        states = np.asarray(states, dtype=int)
        actions = np.asarray(actions, dtype=int)
        rows = (states * self.n_actions + actions).ravel()
        u = rng.random(rows.size)
        if self.is_sparse:
            # Inverse-CDF sampling on one running sum over all stored entries: row r's
            # cumulative probabilities are cum[lo:hi] - cum[lo - 1], so one searchsorted
            # serves every sample.
            P = self._flat
            cum = np.cumsum(P.data)
            lo, hi = P.indptr[rows], P.indptr[rows + 1]
            base = np.where(lo > 0, cum[np.maximum(lo - 1, 0)], 0.0)
            j = np.searchsorted(cum, base + u * (cum[hi - 1] - base), side="right")
            out = P.indices[np.clip(j, lo, hi - 1)]
        else:
            c = np.cumsum(self._flat[rows], axis=1)
            out = np.minimum((c < (u * c[:, -1])[:, None]).sum(axis=1), self.n_states - 1)
        return out.reshape(states.shape)

    # ------------------------------------------------------------- converters
    def to_sparse(self) -> TabularMDP:
        """The same MDP with CSR transitions of shape ``(S*A, S)``."""
        if self.is_sparse:
            return self
        return TabularMDP(sp.csr_matrix(self._flat), self.rewards, self.discount,
                          self.initial, self.grid, self.action_shape)

    def to_dense(self, max_bytes: float = TO_DENSE_MAX_BYTES) -> TabularMDP:
        """The same MDP with dense ``(S, A, S)`` transitions (refused above ``max_bytes``)."""
        if not self.is_sparse:
            return self
        need = 8.0 * self.n_states**2 * self.n_actions
        if need > max_bytes:
            raise ValidationError(
                f"dense transitions would need {need / 1e9:.1f} GB, above max_bytes="
                f"{max_bytes / 1e9:.1f} GB; keep the sparse form"
            )
        P = self._flat.toarray().reshape(self.n_states, self.n_actions, self.n_states)
        return TabularMDP(P, self.rewards, self.discount, self.initial, self.grid,
                          self.action_shape)

    @classmethod
    def from_mdptoolbox(cls, transitions, rewards, discount: float, **kwargs) -> TabularMDP:
        """Build from pymdptoolbox's layout.

        Parameters
        ----------
        transitions : (A, S, S) ndarray or sequence of A sparse (S, S) matrices
            ``transitions[a][s, s'] = p(s' | s, a)``.
        rewards : (S, A), (S,) or (A, S, S) ndarray
            pymdptoolbox's reward forms; ``(A, S, S)`` holds ``R[a, s, s']`` and is
            reduced to its expectation under the transitions.
        """
        if isinstance(transitions, np.ndarray) and transitions.ndim == 3 and not sp.issparse(
            transitions
        ):
            Pa = as_float_array(transitions, "transitions", ndim=3)
            A, S, S2 = Pa.shape
            if S != S2:
                raise ValidationError(f"transitions must have shape (A, S, S), got {Pa.shape}")
            P = np.transpose(Pa, (1, 0, 2))
            sparse = False
        else:
            mats = [sp.csr_matrix(m, dtype=float) for m in transitions]
            A = len(mats)
            S = mats[0].shape[0]
            for a, m in enumerate(mats):
                if m.shape != (S, S):
                    raise ValidationError(
                        f"transitions[{a}] must have shape ({S}, {S}), got {m.shape}")
            # Interleave rows so that row s*A + a is p(.|s, a).
            stacked = sp.vstack(mats).tocsr()
            order = (np.arange(A)[None, :] * S + np.arange(S)[:, None]).ravel()
            P = stacked[order]
            sparse = True
        R = np.asarray(rewards if not sp.issparse(rewards) else rewards.toarray(), dtype=float)
        if R.shape == (S,):
            R = np.repeat(R[:, None], A, axis=1)
        elif R.shape == (A, S, S):
            if sparse:
                R = np.stack([np.asarray(mats[a].multiply(R[a]).sum(axis=1)).ravel()
                              for a in range(A)], axis=1)
            else:
                R = np.einsum("ast,sat->sa", R, P)
        elif R.shape != (S, A):
            raise ValidationError(
                f"rewards must have shape (S, A), (S,) or (A, S, S), got {R.shape}")
        return cls(P, R, discount, **kwargs)

    @classmethod
    def from_quantecon(cls, ddp, **kwargs) -> TabularMDP:
        """Build from a QuantEcon ``quantecon.markov.DiscreteDP``.

        Both of its forms are taken: the product form (``R`` ``(S, A)``, ``Q``
        ``(S, A, S)``) and the state-action-pair form (``R`` ``(L,)``, ``Q`` ``(L, S)``
        dense or sparse, with ``s_indices`` / ``a_indices``), which must then list every
        action at every state (``L = S * A``): the action grid is a product. The pair form
        stays sparse. ``beta`` becomes ``discount``; ``kwargs`` go to the constructor
        (``initial``, ``grid``).

        Examples
        --------
        >>> from quantecon.markov import DiscreteDP
        >>> R = np.array([[1.0, 0.0], [0.0, 2.0]])
        >>> Q = np.full((2, 2, 2), 0.5)
        >>> mdp = TabularMDP.from_quantecon(DiscreteDP(R, Q, 0.9))
        >>> mdp.n_states, mdp.n_actions, mdp.discount
        (2, 2, 0.9)
        >>> v = DiscreteDP(R, Q, 0.9).evaluate_policy(np.array([0, 1]))
        >>> from fourier_sac.bellman import exact_soft_v
        >>> bool(np.allclose(exact_soft_v(mdp, np.eye(2), 0.0), v))   # same values
        True
        """
        R = np.asarray(ddp.R, dtype=float)
        if getattr(ddp, "_sa_pair", R.ndim == 1):
            s_idx, a_idx = np.asarray(ddp.s_indices), np.asarray(ddp.a_indices)
            S = int(ddp.num_states)
            A = int(a_idx.max()) + 1 if a_idx.size else 0
            counts = np.bincount(s_idx, minlength=S)
            if R.shape[0] != S * A or (counts != A).any():
                s = int(np.flatnonzero(counts != A)[0]) if (counts != A).any() else 0
                raise ValidationError(
                    f"ddp: every state must have all {A} actions (the action grid is a "
                    f"product); state {s} has {int(counts[s])} of {R.shape[0]} pairs")
            order = np.lexsort((a_idx, s_idx))
            if not np.array_equal(s_idx[order] * A + a_idx[order], np.arange(S * A)):
                raise ValidationError("ddp: the state-action pairs repeat an action at a state")
            Q = ddp.Q[order]
            P = sp.csr_matrix(Q) if sp.issparse(Q) else np.asarray(Q, dtype=float).reshape(
                S, A, S)
            R = R[order].reshape(S, A)
        else:
            P = np.asarray(ddp.Q, dtype=float)
        if np.isneginf(R).any():
            s, a = np.argwhere(np.isneginf(R))[0]
            raise ValidationError(
                f"ddp: R[{s}, {a}] is -inf (an infeasible action); every action of the grid "
                "must be feasible here")
        return cls(P, R, float(ddp.beta), **kwargs)

    def to_mdptoolbox(self):
        """Return ``(P, R)`` in pymdptoolbox's layout: P ``(A, S, S)`` (list of CSR if sparse)."""
        S, A = self.n_states, self.n_actions
        if self.is_sparse:
            P = [self._flat[np.arange(S) * A + a] for a in range(A)]
        else:
            P = np.transpose(self.transitions, (1, 0, 2)).copy()
        return P, self.rewards.copy()

    # -------------------------------------------------------------------- I/O
    def save(self, path: str | os.PathLike, *, settings: dict | None = None,
             chunk_states: int | None = None) -> None:
        """Write the MDP to an ``.npz`` file (no pickles), or to a chunked Zarr store when
        ``path`` ends in ``.zarr`` (:func:`fourier_sac.store.save_zarr`; open it for
        streaming with :meth:`open`).

        Parameters
        ----------
        path : str or path-like
            The file; numpy adds ``.npz`` when the name lacks it (a ``.zarr`` path is a
            folder, which must not exist).
        settings : dict, optional
            What produced the MDP (generator, seed, ...), stored with the package and
            library versions as the entry ``provenance`` (a JSON string); see
            :func:`fourier_sac.provenance.read_provenance`.
        chunk_states : int, optional
            States per block of a Zarr store.
        """
        from .provenance import provenance

        if isinstance(path, (str, os.PathLike)) and os.fspath(path).endswith(".zarr"):
            from .store import save_zarr

            save_zarr(self, path, chunk_states=chunk_states, settings=settings)
            return
        if chunk_states is not None:
            raise ValidationError("chunk_states applies to a .zarr store only")

        record = provenance({**(settings or {}), "n_states": self.n_states,
                             "n_actions": self.n_actions, "discount": self.discount,
                             "grid": self.grid, "action_shape": list(self.action_shape),
                             "nonzero_transitions": self.nonzero_transitions})
        arrays = dict(rewards=self.rewards, discount=np.float64(self.discount),
                      initial=self.initial, grid=np.array(self.grid),
                      action_shape=np.array(self.action_shape, dtype=np.int64),
                      provenance=np.array(json.dumps(record, sort_keys=True)))
        if self.is_sparse:
            P = self._flat
            arrays.update(format=np.array("csr"), data=P.data, indices=P.indices,
                          indptr=P.indptr, shape=np.array(P.shape))
        else:
            arrays.update(format=np.array("dense"), transitions=self.transitions)
        np.savez_compressed(path, **arrays)

    @classmethod
    def open(cls, path: str | os.PathLike, *, executor=None):
        """Open an MDP for streaming: a ``.zarr`` store as a
        :class:`~fourier_sac.store.ChunkedMDP` (its transitions stay on disk, read one
        block of states per pass; with ``executor``, e.g. a dask client's, one task per
        block there), an ``.npz`` file loaded as :meth:`load` does."""
        if os.fspath(path).rstrip("/").endswith(".zarr"):
            from .store import open_zarr

            return open_zarr(path, executor=executor)
        if executor is not None:
            raise ValidationError("executor applies to a .zarr store only")
        return cls.load(path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> TabularMDP:
        """Read an MDP from an ``.npz`` file (``allow_pickle=False``), or a ``.zarr`` store
        whole into memory (see :meth:`open` to stream it).

        Besides the files :meth:`save` writes, a plain ``np.savez(path,
        transitions=P, rewards=R, discount=g)`` loads too (``P`` dense ``(S, A, S)``;
        optional ``initial`` and ``grid``), and so do CSR arrays ``data``, ``indices``,
        ``indptr``, ``shape`` in place of ``transitions``.

        Raises
        ------
        ValidationError
            The file is not an ``.npz`` archive, or lacks a required entry (named).
        """
        if os.fspath(path).rstrip("/").endswith(".zarr"):
            from .store import open_zarr

            return open_zarr(path).to_memory()
        try:
            archive = np.load(path, allow_pickle=False)
        except (ValueError, EOFError, zipfile.BadZipFile):
            # numpy's text here would suggest turning pickle loading on: never relay it
            raise ValidationError(f"{os.fspath(path)}: not a fourier_sac MDP file (not an "
                                  ".npz archive)") from None
        if not isinstance(archive, np.lib.npyio.NpzFile):
            raise ValidationError(f"{os.fspath(path)}: not a fourier_sac MDP file (a single "
                                  ".npy array, expected an .npz archive)")
        with archive as f:
            keys = set(f.files)

            def entry(key):
                try:
                    return f[key]
                except ValueError:
                    # an object array: numpy's text would suggest turning pickle loading on
                    raise ValidationError(
                        f"{os.fspath(path)}: not a fourier_sac MDP file: entry {key!r} holds "
                        "Python objects, which are never loaded (they could run code)"
                    ) from None

            def need(key):
                if key not in keys:
                    raise ValidationError(f"{os.fspath(path)}: not a fourier_sac MDP file: "
                                          f"missing key {key!r} (has: "
                                          f"{', '.join(sorted(keys)) or 'nothing'})")
                return entry(key)

            fmt = str(entry("format")) if "format" in keys else (
                "dense" if "transitions" in keys or "data" not in keys else "csr")
            if fmt == "csr":
                try:
                    P = sp.csr_matrix((need("data"), need("indices"), need("indptr")),
                                      shape=tuple(int(v) for v in need("shape")))
                except (ValueError, TypeError) as exc:
                    raise ValidationError(f"{os.fspath(path)}: its CSR transitions are "
                                          f"malformed ({exc})") from None
            elif fmt == "dense":
                P = need("transitions")
            else:
                raise ValidationError(f"{os.fspath(path)}: unknown transitions format {fmt!r} "
                                      "(known: dense, csr)")
            rewards = need("rewards")
            discount = need("discount")
            if np.ndim(discount) != 0 or not np.issubdtype(np.asarray(discount).dtype,
                                                           np.number):
                raise ValidationError(f"{os.fspath(path)}: discount must be a number, got "
                                      f"{discount!r}")
            initial = entry("initial") if "initial" in keys else None
            grid = str(entry("grid")) if "grid" in keys else "periodic"
            shape = None
            if "action_shape" in keys:
                raw = np.atleast_1d(entry("action_shape"))
                if raw.ndim != 1 or not np.issubdtype(raw.dtype, np.integer):
                    raise ValidationError(f"{os.fspath(path)}: action_shape must be a 1-D "
                                          f"array of axis sizes, got {raw.tolist()!r}")
                shape = tuple(int(a) for a in raw)
            return cls(P, rewards, float(discount), initial, grid, shape)
