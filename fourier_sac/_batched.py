"""Many small SPD systems at once: one ``K x K`` Gram block per state.

numpy's batched ``linalg`` calls LAPACK once per block, which for ``S = 10^4`` blocks of
size 17 costs more in overhead than in arithmetic. Here the blocks are stored
state-last, ``(K, K, S)``, and factorised by a Cholesky loop over the ``K`` columns,
each step a vectorised operation over all states. The Cholesky factor of a leading
principal block is the leading block of the factor, so one factorisation serves the
full and the low-band (``L x L``) systems.
"""

from __future__ import annotations

import numpy as np

__all__ = ["gram_blocks_t", "cholesky_t", "cho_solve_t"]


def gram_blocks_t(n: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """``V_s = phi^T diag(n_s) phi`` for all states, stored ``(K, K, S)``.

    One BLAS product ``(phi_a phi_a^T)_{a} ^T n^T`` over the ``K(K+1)/2`` distinct
    entries, so the ``(S, A, K)`` intermediate is never formed.
    """
    K = phi.shape[1]
    iu, ju = np.triu_indices(K)
    Z = phi[:, iu] * phi[:, ju]  # (A, K(K+1)/2)
    upper = Z.T @ n.T  # (K(K+1)/2, S)
    V = np.empty((K, K, n.shape[0]))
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
    K, _, S = V.shape
    L = np.zeros_like(V)
    piv = np.empty((K, S))
    for j in range(K):
        Lj = L[j, :j]  # (j, S)
        d = V[j, j] - np.einsum("ks,ks->s", Lj, Lj)
        piv[j] = d
        root = np.sqrt(np.where(d > 0, d, np.nan))
        L[j, j] = root
        if j + 1 < K:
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
