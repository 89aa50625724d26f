"""Many small SPD systems at once: one ``K x K`` Gram block per state.

numpy's batched ``linalg`` calls LAPACK once per block, which for ``S = 10^4`` blocks of
size 17 costs more in overhead than in arithmetic. Here the blocks are stored
state-last, ``(K, K, S)``, and factorised by a Cholesky loop over the ``K`` columns,
each step a vectorised operation over all states. The Cholesky factor of a leading
principal block is the leading block of the factor, so one factorisation serves the
full and the low-band (``L x L``) systems.
"""

# Why not numpy's batched linalg: ``benchmarks/bench_batched.py`` (numpy 2.4.6, OpenBLAS
# 0.3.31, OPENBLAS_NUM_THREADS=1, a shared 2-core x86-64 machine; best of 5, in ms).
# "numpy" is np.linalg.cholesky on the (S, K, K) stack plus the two triangular systems by
# batched np.linalg.solve (numpy has no batched triangular solve); ratio = numpy / here.
#
#      S   K |  here: factor+solve | numpy: cholesky+solve | ratio | factor alone
#    200   5 |                0.08 |                  0.15 |  1.76 |  0.74
#    200  17 |                0.40 |                  1.30 |  3.23 |  0.66
#    200  81 |               11.8  |                 27.3  |  2.31 |  0.84
#   1000  17 |                1.25 |                  8.87 |  7.10 |  0.93
#   1000  81 |              118    |                271    |  2.30 |  0.83
#   3000   5 |                0.27 |                  2.03 |  7.42 |  3.02
#   3000  17 |                3.87 |                 32.3  |  8.34 |  2.48
#   3000  81 |              556    |                849    |  1.53 |  0.63
#  10000   5 |                0.91 |                 10.8  | 11.9  |  2.85
#  10000  17 |               13.0  |                 55.1  |  4.25 |  1.23
#  10000  33 |              133    |                251    |  1.89 |  0.90
#  10000  81 |             1635    |               1376    |  0.84 |  0.30
#
# numpy is slower for the factor-and-solve the solver does at every size but the largest
# (S = 10^4, K = 81, 0.84x), by 1.5-12x; its per-block LAPACK factor alone wins at K = 81
# and for S = 200, where the whole factorisation takes well under a millisecond. numpy
# also raises on the first block that is not positive definite, where the solver needs
# the pivots of every state to name the singular ones. So this implementation stays.

from __future__ import annotations

import numpy as np

__all__ = ["gram_blocks_t", "cholesky_t", "cho_solve_t"]


def gram_blocks_t(n: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """``V_s = phi^T diag(n_s) phi`` for all states, stored ``(K, K, S)``.

    One BLAS product ``(phi_a phi_a^T)_{a} ^T n^T`` over the ``K(K+1)/2`` distinct
    entries, so the ``(S, A, K)`` intermediate is never formed.
    """
    n_features = phi.shape[1]
    iu, ju = np.triu_indices(n_features)
    Z = phi[:, iu] * phi[:, ju]  # (A, K(K+1)/2)
    upper = Z.T @ n.T  # (K(K+1)/2, S)
    V = np.empty((n_features, n_features, n.shape[0]))
    V[iu, ju] = upper
    V[ju, iu] = upper
    return V


def cholesky_t(V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower Cholesky factors of blocks ``(K, K, S)``.

    Returns
    -------
    L : (K, K, S) ndarray
        Lower-triangular factors (NaN columns where a pivot is not positive).
    pivots : (K, S) ndarray
        The squared diagonal ``L_jj^2``; a non-positive pivot means the block is not
        numerically positive definite.
    """
    n_features, _, S = V.shape
    L = np.zeros_like(V)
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


def cho_solve_t(L: np.ndarray, b: np.ndarray, k: int | None = None) -> np.ndarray:
    """Solve ``V_s x_s = b_s`` from Cholesky factors; ``b`` is ``(k, S)`` or ``(k, S, m)``.

    With ``k`` smaller than the factor size, the leading ``k x k`` blocks are solved
    (the low-band systems ``V_LL``).
    """
    k = L.shape[0] if k is None else k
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
