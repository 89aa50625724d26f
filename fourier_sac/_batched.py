"""Many small SPD systems at once: one ``K x K`` Gram block per state.

numpy's batched ``linalg`` calls LAPACK once per block, which for ``S = 10^4`` blocks of
size 17 costs more in overhead than in arithmetic. Here the blocks are stored
state-last, ``(K, K, S)``, and factorised by a Cholesky loop over the ``K`` columns,
each step a vectorised operation over all states. The Cholesky factor of a leading
principal block is the leading block of the factor, so one factorisation serves the
full and the low-band (``L x L``) systems.

From ``GRAM_STATE_MAJOR_MIN`` columns on (``_limits``; 64) the loop's ``O(K^3 S)``
vector traffic loses to the arithmetic of one LAPACK call per block: the blocks are then
stored state-major, an ``(S, K, K)`` buffer seen as ``(K, K, S)`` (same shape, same
values, other strides), each one factorised by ``potrf`` in place right after it is
copied (so in cache) and solved by ``potrs``. A tensor-product basis passes its per-axis
columns (``FourierBasis.tensor_factors``) and gets its Gram blocks from per-axis
products, with a small fraction of the flops.
"""

# Why not numpy's batched linalg: ``benchmarks/bench_batched.py`` (numpy 2.4.6, OpenBLAS
# 0.3.31, OPENBLAS_NUM_THREADS=1, a shared 2-core x86-64 machine; best of 5, in ms).
# "numpy" is np.linalg.cholesky on the (S, K, K) stack plus the two triangular systems by
# batched np.linalg.solve (numpy has no batched triangular solve); ratio = numpy / here.
# Rows with K = 81 are the state-major path (one potrf / potrs per state).
#
#      S   K |  here: factor+solve | numpy: cholesky+solve | ratio | factor alone
#    200   5 |                0.09 |                  0.15 |  1.65 |  0.73
#    200  17 |                0.41 |                  0.94 |  2.30 |  0.59
#    200  81 |                6.38 |                 22.4  |  3.52 |  0.97
#   1000  17 |                1.16 |                  4.78 |  4.12 |  0.99
#   1000  81 |               47.7  |                136    |  2.86 |  1.22
#   3000   5 |                0.28 |                  1.97 |  7.02 |  2.77
#   3000  17 |                3.76 |                 15.1  |  4.01 |  0.94
#   3000  81 |              141    |                413    |  2.94 |  1.25
#  10000   5 |                1.05 |                  6.91 |  6.60 |  2.62
#  10000  17 |               17.8  |                 57.2  |  3.22 |  0.92
#  10000  33 |               91.1  |                220    |  2.41 |  1.05
#  10000  81 |              501    |               1404    |  2.80 |  1.19
#
# numpy is slower for the factor-and-solve the solver does at every size, by 1.6-7x (its
# per-block LAPACK factor alone takes 0.6-1.25x of our factor from K = 17 on, where the
# arithmetic starts to count). numpy also raises on the first block that is not positive
# definite, where the solver needs the pivots of every state to name the singular ones.
# So this stays.
#
# The K = 81 rows before the state-major path (the column loops): 18.1 / 67.9 / 312 /
# 1212 ms (numpy took 1.1-2.5x as long). Measured and not kept for large K (S = 2000, K = 81):
# a blocked left-looking Cholesky on state-major blocks, diagonal blocks of 6-27 columns
# by the column loop, panels and updates by batched np.matmul, 130-180 ms against 125 ms
# for the loop and 75-80 ms for potrf per state: a batched matmul is one small gemm call
# per state (about 1 us each, 2 per block column), narrow column blocks of a 100 MB
# array stream poorly, and every change of layout between (K, K, S) and (S, K, K) costs
# ~70 ms. Block-column triangular solves the same way: 32 ms against 18 (loops) and 21
# (potrs per state).
#
# Tensor Gram blocks (``benchmarks/bench_nd.py``'s problem: S = 2000, 16 x 16 actions, 81
# columns): 31-39 ms against 87-93 ms for the dense product, ~25 ms of it writing the
# 105 MB of blocks (state-major, gathered from the 45 x 45 distinct per-axis pairs).

from __future__ import annotations

from math import prod

import numpy as np
from scipy.linalg import lapack

from ._limits import GRAM_STATE_MAJOR_MIN

__all__ = ["gram_blocks_t", "cholesky_t", "cho_solve_t", "gram_from_factor"]

#: States per chunk when the Gram entries are gathered into state-major blocks.
_CHUNK = 256


def _is_state_major(x: np.ndarray) -> bool:
    """Whether a ``(K, K, S)`` array is a view of a C-contiguous ``(S, K, K)`` buffer."""
    return np.moveaxis(x, -1, 0).flags.c_contiguous


# ---------------------------------------------------------------------- Gram blocks
def gram_blocks_t(n: np.ndarray, phi: np.ndarray, factors=None) -> np.ndarray:
    """``V_s = phi^T diag(n_s) phi`` for all states, stored ``(K, K, S)``.

    One BLAS product ``(phi_a phi_a^T)_{a} ^T n^T`` over the ``K(K+1)/2`` distinct
    entries, so the ``(S, A, K)`` intermediate is never formed.

    ``factors``, optional, describes a tensor-product basis (``(columns, index)`` from
    :meth:`FourierBasis.tensor_factors <fourier_sac.basis.FourierBasis.tensor_factors>`:
    column ``c`` of ``phi`` is the product over the axes ``i`` of
    ``columns[i][:, index[c, i]]``). The blocks are then
    ``V_s[c, c'] = sum_a n_s(a) prod_i B_i[a_i, (index[c, i], index[c', i])]`` with the
    per-axis products ``B_i[a_i, (j, k)] = columns[i][a_i, j] columns[i][a_i, k]``,
    contracted one axis at a time (for a 16 x 16 grid and 81 columns, 19 times fewer
    flops than the dense product).

    From ``K = GRAM_STATE_MAJOR_MIN`` columns on the array is a view of a state-major
    ``(S, K, K)`` buffer (what :func:`cholesky_t` factorises there); the shape and the
    values do not depend on the layout.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> n, phi = rng.random((3, 8)), np.linalg.qr(rng.standard_normal((8, 4)))[0]
    >>> V = gram_blocks_t(n, phi)
    >>> V.shape, bool(np.allclose(V[:, :, 1], phi.T @ np.diag(n[1]) @ phi))
    ((4, 4, 3), True)
    """
    n_features = phi.shape[1]
    state_major = n_features >= GRAM_STATE_MAJOR_MIN
    if factors is not None:
        upper, position = _tensor_entries(n, factors)
    elif not state_major:
        iu, ju = np.triu_indices(n_features)
        Z = phi[:, iu] * phi[:, ju]  # (A, K(K+1)/2)
        upper = Z.T @ n.T  # (K(K+1)/2, S)
        V = np.empty((n_features, n_features, n.shape[0]))
        V[iu, ju] = upper
        V[ju, iu] = upper
        return V
    else:
        iu, ju = np.triu_indices(n_features)
        upper = n @ (phi[:, iu] * phi[:, ju])  # (S, K(K+1)/2)
        position = np.empty((n_features, n_features), dtype=np.intp)
        position[iu, ju] = position[ju, iu] = np.arange(iu.size)
    return _gather(upper, position.ravel(), n_features, state_major)


def _tensor_entries(n: np.ndarray, factors) -> tuple[np.ndarray, np.ndarray]:
    """The distinct Gram entries of a tensor basis, ``(S, P_1 ... P_d)``, and the position
    of each ``(c, c')`` among them, ``(K, K)``."""
    columns, index = factors
    index = np.asarray(index)
    S = n.shape[0]
    shape = tuple(c.shape[0] for c in columns)
    pairs, position = [], []
    for i, cols in enumerate(columns):
        used = int(index[:, i].max()) + 1
        iu, ju = np.triu_indices(used)
        pairs.append(cols[:, iu] * cols[:, ju])  # (A_i, P_i)
        tri = np.empty((used, used), dtype=np.intp)
        tri[iu, ju] = tri[ju, iu] = np.arange(iu.size)
        position.append(tri[np.ix_(index[:, i], index[:, i])])
    sizes = tuple(p.shape[1] for p in pairs)
    # Y[s, p_1, ..., p_d] = sum_a n_s(a) prod_i B_i[a_i, p_i], the last axis first
    Y = n.reshape(-1, shape[-1]) @ pairs[-1]
    rest = sizes[-1]
    for i in range(len(shape) - 2, -1, -1):
        Y = np.matmul(pairs[i].T, Y.reshape(S * prod(shape[:i]), shape[i], rest))
        rest *= sizes[i]
    return Y.reshape(S, rest), np.ravel_multi_index(tuple(position), sizes)


def _gather(upper: np.ndarray, position: np.ndarray, n_features: int,
            state_major: bool) -> np.ndarray:
    """``V[c, c', s] = upper[s, position[c K + c']]`` as ``(K, K, S)``."""
    S = upper.shape[0]
    if not state_major:
        rows = np.ascontiguousarray(upper.T)
        return np.take(rows, position, axis=0).reshape(n_features, n_features, S)
    V = np.empty((S, n_features * n_features))
    for s0 in range(0, S, _CHUNK):
        np.take(upper[s0:s0 + _CHUNK], position, axis=1, out=V[s0:s0 + _CHUNK], mode="clip")
    return np.moveaxis(V.reshape(S, n_features, n_features), 0, -1)


# ---------------------------------------------------------------------- Cholesky
def cholesky_t(V: np.ndarray, *, overwrite: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Lower Cholesky factors of blocks ``(K, K, S)``.

    Parameters
    ----------
    V : (K, K, S) ndarray
        Symmetric blocks (only their lower triangle is read, and their upper one with
        ``overwrite``).
    overwrite : bool
        Factorise in ``V``'s own buffer: its lower triangle (diagonal included) becomes
        ``L`` and its strict upper triangle keeps the blocks' upper triangle, so
        :func:`gram_from_factor` gives the blocks back from ``L`` and their diagonal
        (half the memory of a separate factor). ``L`` is then ``V`` itself.

    Returns
    -------
    L : (K, K, S) ndarray
        Lower-triangular factors (NaN columns where a pivot is not positive); their
        strict upper triangle is zero, or the blocks' with ``overwrite``.
    pivots : (K, S) ndarray
        The squared diagonal ``L_jj^2``; a non-positive pivot means the block is not
        numerically positive definite.

    Below ``GRAM_STATE_MAJOR_MIN`` columns, a loop over the ``K`` columns vectorised over the
    states. From there on one LAPACK ``potrf`` per state on the state-major blocks (``L``
    then is a view of a state-major buffer): the block is factorised in cache where it was
    just copied, and its ``K^3 / 6`` flops outweigh the call. Either way no block raises:
    a block that ``potrf`` refuses is factorised again by the column loop, which gives it
    a non-positive pivot (and NaN from there on), as below the switch.

    Examples
    --------
    >>> V = np.stack([np.array([[4.0, 2.0], [2.0, 2.0]]), np.eye(2)], axis=-1)
    >>> L, pivots = cholesky_t(V)
    >>> L[:, :, 0].tolist(), pivots[:, 0].tolist()
    ([[2.0, 0.0], [1.0, 1.0]], [4.0, 1.0])
    >>> bool(cholesky_t(np.stack([np.eye(2), -np.eye(2)], axis=-1))[1][0, 1] < 0)
    True
    >>> diag = np.einsum("jjs->js", V).copy()
    >>> L, _ = cholesky_t(V.copy(), overwrite=True)         # in place: L holds V too
    >>> bool(np.array_equal(gram_from_factor(L, diag), V))
    True
    """
    n_features, _, S = V.shape
    if n_features < GRAM_STATE_MAJOR_MIN:
        return _cholesky_loop(V, out=V if overwrite else None)
    A = np.moveaxis(V, -1, 0)  # (S, K, K), a view (contiguous when V is state-major)
    if overwrite and not A.flags.c_contiguous:
        raise ValueError("cholesky_t(overwrite=True) needs state-major blocks from "
                         f"{GRAM_STATE_MAJOR_MIN} columns on (gram_blocks_t's layout)")
    diag = np.einsum("sjj->js", A).copy() if overwrite else None
    L = A if overwrite else np.empty((S, n_features, n_features))
    potrf = lapack.dpotrf
    refused = []
    for s in range(S):
        block = L[s]
        if not overwrite:
            block[...] = A[s]
        # the C-ordered lower factor is the Fortran-ordered upper one: potrf in place
        # (clean=1 zeroes the other triangle; in place it keeps the blocks' upper one)
        if potrf(block.T, lower=0, clean=0 if overwrite else 1, overwrite_a=1)[1]:
            refused.append(s)
    piv = np.einsum("sjj->js", L) ** 2
    refused = np.union1d(np.asarray(refused, dtype=np.intp),
                         np.flatnonzero(~np.isfinite(piv).all(axis=0)))
    if refused.size:  # the column loop names the first non-positive pivot
        Vt = np.moveaxis(L, 0, -1)
        Vr = (gram_from_factor(Vt[:, :, refused], diag[:, refused]) if overwrite
              else np.ascontiguousarray(V[:, :, refused]))
        Lr, pr = _cholesky_loop(Vr)
        L[refused] = np.moveaxis(Lr, -1, 0)
        if overwrite:   # the loop's strict upper triangle is zero: the blocks' goes back
            iu = np.triu_indices(n_features, 1)
            L[refused[:, None], iu[0], iu[1]] = np.moveaxis(Vr, -1, 0)[:, iu[0], iu[1]]
        piv[:, refused] = pr
    return np.moveaxis(L, 0, -1), piv


def _cholesky_loop(V: np.ndarray, out: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`cholesky_t` by one loop over the columns, vectorised over the states
    (into ``out``, which may be ``V`` itself: column ``j`` of ``V`` below the diagonal is
    read only before it is overwritten)."""
    n_features, _, S = V.shape
    # (zeros, not zeros_like: untouched pages cost nothing)
    L = np.zeros(V.shape) if out is None else out
    piv = np.empty((n_features, S))
    for j in range(n_features):
        Lj = L[j, :j]  # (j, S)
        d = V[j, j] - np.einsum("ks,ks->s", Lj, Lj)
        piv[j] = d
        root = np.sqrt(np.where(d > 0, d, np.nan))
        L[j, j] = root
        if j + 1 < n_features:
            L[j + 1 :, j] = (V[j + 1 :, j] - np.einsum("iks,ks->is", L[j + 1 :, :j], Lj)) / root
    return L, piv


def gram_from_factor(L: np.ndarray, diag: np.ndarray, k: int | None = None) -> np.ndarray:
    """The symmetric blocks ``(k, k, S)`` kept in an in-place factor (``cholesky_t(...,
    overwrite=True)``: their strict upper triangle) and their ``diag`` ``(K, S)``; ``k``
    (default ``K``) gives the leading blocks. Same layout as ``L`` (state-major or
    state-last)."""
    k = L.shape[0] if k is None else k
    S = L.shape[2]
    state_major = _is_state_major(L) and not L.flags.c_contiguous
    src = np.moveaxis(L[:k, :k], -1, 0)                  # (S, k, k) views
    out = np.empty((S, k, k))
    iu, ju = np.triu_indices(k, 1)
    upper = src[:, iu, ju]
    out[:, iu, ju] = upper
    out[:, ju, iu] = upper
    idx = np.arange(k)
    out[:, idx, idx] = diag[:k].T
    if state_major:
        return np.moveaxis(out, 0, -1)
    return np.ascontiguousarray(np.moveaxis(out, 0, -1))


# ---------------------------------------------------------------------- solves
def cho_solve_t(L: np.ndarray, b: np.ndarray, k: int | None = None) -> np.ndarray:
    """Solve ``V_s x_s = b_s`` from Cholesky factors; ``b`` is ``(k, S)`` or ``(k, S, m)``.

    With ``k`` smaller than the factor size, the leading ``k x k`` blocks are solved
    (the low-band systems ``V_LL``). State-major factors (those :func:`cholesky_t` gives
    from ``GRAM_STATE_MAJOR_MIN`` columns on) are solved by one LAPACK ``potrs`` per state,
    state-last ones by two sweeps over the ``k`` rows vectorised over the states.

    Examples
    --------
    >>> V = np.stack([np.array([[4.0, 2.0], [2.0, 2.0]]), np.eye(2)], axis=-1)
    >>> x = cho_solve_t(cholesky_t(V)[0], np.array([[8.0, 1.0], [6.0, 2.0]]))
    >>> x.tolist()
    [[1.0, 1.0], [2.0, 2.0]]
    """
    k = L.shape[0] if k is None else k
    if _is_state_major(L) and not L.flags.c_contiguous:
        return _cho_solve_states(L, b, k)
    extra = b.ndim - 2
    Lk = L[:k, :k]
    if extra:
        Lk = Lk[..., None]
    y = np.empty_like(b)
    for i in range(k):
        y[i] = (b[i] - (Lk[i, :i] * y[:i]).sum(axis=0)) / Lk[i, i]
    x = np.empty_like(b)
    for i in range(k - 1, -1, -1):
        x[i] = (y[i] - (Lk[i + 1 :, i] * x[i + 1 :]).sum(axis=0)) / Lk[i, i]
    return x


def _cho_solve_states(L: np.ndarray, b: np.ndarray, k: int) -> np.ndarray:
    """:func:`cho_solve_t` for state-major factors: one ``potrs`` per state."""
    Ls = np.moveaxis(L, -1, 0)  # (S, K, K), C-contiguous
    x = np.array(np.moveaxis(b, 1, 0), dtype=float)  # (S, k[, m]), a copy
    potrs = lapack.dpotrs
    for s in range(Ls.shape[0]):
        # the Fortran-ordered upper factor of the leading k x k block
        x[s] = potrs(Ls[s, :k, :k].T, x[s], lower=0)[0]
    return np.moveaxis(x, 0, 1)
