"""Spectral diagnostics of a projected system: radius, condition numbers, coupling norm.

Each takes the structured :class:`~fourier_sac.fixed_point.ProjectedSystem` (or its
next-state map ``P_G``) and uses its operators, so large problems never form a dense
``S*K x S*K`` matrix:

- :func:`chain_radius`, the spectral radius of projected value iteration
  ``rho(discount * P_G)`` (divergence above 1). Exact and free when ``P_G`` is
  nonnegative with equal row sums (Perron-Frobenius: the radius is that row sum), as for
  the classic target with a complete basis; dense eigenvalues up to
  :data:`~fourier_sac._limits.RADIUS_DENSE_MAX` states; above, ``|c|`` for a chain whose
  rows all sum to ``c`` when a power check of the chain with that eigenvalue deflated
  reads the rest of the spectrum well inside, else ARPACK checked against a power-method
  growth rate.
- :func:`mll_condition`, the condition number of ``M_LL``: exact 2-norm up to
  :data:`~fourier_sac._limits.DENSE_SPECTRAL_MAX` rows, else in the 1-norm: exact while
  the low-rank form of ``M_LL^{-1}`` is available, else the exact ``|M_LL|_1`` times a
  reproducible estimate of ``|M_LL^{-1}|_1``.
- :func:`coupling_norm`, the spectral norm of ``Gamma^LH = M_LL^{-1} M_LH``: a dense SVD
  when small; exact from the per-state blocks where the coupling is local (block
  diagonal: :meth:`~fourier_sac.fixed_point.ProjectedSystem.local_coupling_norm`); else
  :func:`top_singular_value` (Lanczos on the shorter side of ``Gamma Gamma^T``, with
  thick restarts, warm-startable) on the operator.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import _limits
from ._validation import as_float_array, check_int
from .errors import ValidationError

__all__ = ["chain_radius", "mll_condition", "coupling_norm", "coupling_norm_pair",
           "growth_rate", "top_singular_value", "top_singular_pair"]

#: Row sums within this of each other count as equal in the Perron-Frobenius shortcut.
_ROW_SUM_TOL = 1e-12


def growth_rate(chain, n_iter: int = 3000, seed: int = 0) -> float:
    """``lim ||P^m v||^(1/m)`` from a seeded random start: the spectral radius of ``chain``
    by the power method (mean log growth over the second half of the iterations, past the
    transient of a non-normal ``P``).

    Examples
    --------
    >>> round(growth_rate(np.array([[0.5, 0.5], [0.2, 0.8]]), n_iter=200), 10)
    1.0
    """
    v = np.random.default_rng(seed).standard_normal(chain.shape[0])
    v /= np.linalg.norm(v)
    logs = np.empty(n_iter)
    for i in range(n_iter):
        v = chain @ v
        nv = np.linalg.norm(v)
        if nv == 0.0:
            return 0.0
        logs[i] = np.log(nv)
        v /= nv
    return float(np.exp(logs[n_iter // 2:].mean()))


def _perron_radius(chain) -> float | None:
    """The spectral radius of a nonnegative matrix with equal row sums (that sum), else None."""
    data = chain.data if sp.issparse(chain) else chain
    if data.size and data.min() < 0:
        return None
    sums = np.asarray(chain.sum(axis=1)).ravel()
    if sums.max() - sums.min() <= _ROW_SUM_TOL * max(1.0, abs(sums.max())):
        return float(sums.max())
    return None


#: The deflated check of :func:`chain_radius`: row sums within this (relative) of their
#: mean count as one value ``c`` (the eigenvalue of the ones vector, accurate to about
#: ``sqrt(S)`` times this) ...
_DEFLATED_ROW_SUM_TOL = 1e-10
#: ... the power steps on the deflated chain (a rest of the spectrum at or above ``|c|``
#: outgrows a bulk below ``_DEFLATED_MARGIN |c|`` from a random start's ``1 / sqrt(S)``
#: share by ``1.25^50 = 7e4`` before the measured half of the steps begins) ...
_DEFLATED_STEPS = 100
#: ... and how far below ``|c|`` the rest must measure for the radius to be ``|c|``.
_DEFLATED_MARGIN = 0.8


def _deflated_radius(chain) -> float | None:
    """``|c|`` for a chain whose rows all sum to ``c`` (so ``chain 1 = c 1``) when the rest
    of its spectrum reads clearly inside ``|c|``; else None.

    Wielandt's deflation ``B = P - c 1 1^T / S`` has the eigenvalues of ``P`` with ``c``
    replaced by 0. The power-method :func:`growth_rate` of ``B`` from a seeded random
    start over :data:`_DEFLATED_STEPS` steps measures the largest of the others; at most
    :data:`_DEFLATED_MARGIN` ``|c|`` gives the radius ``|c|``. An eigenvalue at or above
    ``|c|`` (a second one of modulus ``|c|``, as in a periodic or reducible chain, or a
    larger one), or a transient growth of a non-normal ``B``, reads higher and sends the
    caller to its eigensolver. Like any power method this is a probabilistic check, not
    a certificate: it misses a larger eigenvalue only if the random start's share along
    it is below about ``1.25^-50`` of the typical ``1 / sqrt(S)``. 100 sparse products,
    where an eigensolver on the bulk of a random chain's spectrum takes a second or more
    at ``S = 10^4``.
    """
    S = chain.shape[0]
    sums = np.asarray(chain.sum(axis=1)).ravel()
    c = float(sums.mean())
    if S < 2 or c == 0.0 or sums.max() - sums.min() > _DEFLATED_ROW_SUM_TOL * abs(c):
        return None
    deflated = spla.LinearOperator((S, S), matvec=lambda v: chain @ v - c * v.mean(),
                                   dtype=float)
    if growth_rate(deflated, n_iter=_DEFLATED_STEPS) <= _DEFLATED_MARGIN * abs(c):
        return abs(c)
    return None


def chain_radius(chain, discount: float) -> float:
    """Spectral radius of ``discount * P_G``: projected value iteration diverges above 1.

    Parameters
    ----------
    chain : (S, S) ndarray or sparse matrix
        The next-state map ``P_G`` (``ProjectedSystem.chain``).
    discount : float

    Returns
    -------
    float

    Notes
    -----
    A nonnegative ``P_G`` with equal row sums ``c`` has radius exactly ``c``
    (Perron-Frobenius), with no eigensolver. Otherwise dense eigenvalues up to
    :data:`~fourier_sac._limits.RADIUS_DENSE_MAX` states. Above, a signed chain whose rows
    sum to ``c`` (every target's chain in a basis holding the constant) has the
    eigenvalue ``c``; when a power check of the chain with that eigenvalue deflated reads
    the rest of the spectrum below ``0.8 |c|``, the radius is ``|c|``
    (:func:`_deflated_radius`). Otherwise ARPACK (six eigenvalues
    of largest modulus from a seeded random start), accepted only when the power-method
    :func:`growth_rate` agrees with it to 1e-3, else the growth rate (an estimate, seen
    within 1e-3 of the dense value on non-normal chains).

    Examples
    --------
    >>> P = np.array([[0.5, 0.5], [0.2, 0.8]])             # stochastic: radius 1
    >>> chain_radius(P, 0.9)
    0.9
    >>> bool(np.isclose(chain_radius(np.array([[0.0, 2.0], [-1.0, 0.0]]), 0.5),
    ...                 0.5 * np.sqrt(2)))
    True
    """
    values = chain.data if sp.issparse(chain) else np.asarray(chain, dtype=float)
    if not np.isfinite(values).all():
        raise ValidationError("chain has a NaN or infinite entry: its spectral radius is "
                              "undefined")
    perron = _perron_radius(chain)
    if perron is not None:
        return float(discount * perron)
    S = chain.shape[0]
    if S <= _limits.RADIUS_DENSE_MAX or not sp.issparse(chain):
        dense = chain.toarray() if sp.issparse(chain) else chain
        return float(discount * np.abs(np.linalg.eigvals(dense)).max())
    deflated = _deflated_radius(chain)
    if deflated is not None:
        return float(discount * deflated)
    csr = sp.csr_matrix(chain)
    growth = growth_rate(csr)
    v0 = np.random.default_rng(0).standard_normal(S)
    try:
        vals = spla.eigs(csr, k=6, which="LM", tol=1e-10, ncv=40, maxiter=300,
                         return_eigenvectors=False, v0=v0)
        arpack = float(np.abs(vals).max())
    except spla.ArpackNoConvergence as exc:
        arpack = float(np.abs(exc.eigenvalues).max()) if len(exc.eigenvalues) else np.nan
    if np.isfinite(arpack) and abs(arpack - growth) <= 1e-3 * max(growth, 1e-12):
        return float(discount * arpack)
    return float(discount * growth)


def mll_condition(system) -> float:
    """Condition number of ``M_LL`` of a projected system.

    Exact in the 2-norm for ``S * n_low`` up to
    :data:`~fourier_sac._limits.DENSE_SPECTRAL_MAX`. Above, in the 1-norm:
    ``|M_LL|_1`` exactly from the structure (:meth:`ProjectedSystem.mll_norm_1
    <fourier_sac.fixed_point.ProjectedSystem.mll_norm_1>`), and ``|M_LL^{-1}|_1`` exactly
    from the low-rank form up to :data:`~fourier_sac._limits.COUPLING_LOWRANK_MAX` states
    (:meth:`~fourier_sac.fixed_point.ProjectedSystem.mll_inv_norm_1`), else by a
    reproducible Higham-Tisseur ``onenormest`` (a lower bound). A system without those
    methods (the dense twin) gets ``onenormest`` of both.
    """
    S, L = system.n_states, system.n_low
    n = S * L
    if n <= _limits.DENSE_SPECTRAL_MAX:
        M = system.apply_mll(np.eye(n).reshape(S, L, n)).reshape(n, n)
        return float(np.linalg.cond(M))
    structured = hasattr(system, "mll_norm_1")
    if structured and S <= _limits.COUPLING_LOWRANK_MAX:
        return float(system.mll_norm_1() * system.mll_inv_norm_1())

    def op(fwd, adj):
        return spla.LinearOperator(
            (n, n), dtype=float,
            matvec=lambda x: fwd(np.asarray(x).reshape(S, L)).ravel(),
            rmatvec=lambda x: adj(np.asarray(x).reshape(S, L)).ravel())

    # onenormest draws its start vectors from numpy's global generator: seed it and
    # restore the caller's state, so the estimate is reproducible
    state = np.random.get_state()  # noqa: NPY002
    try:
        np.random.seed(0)  # noqa: NPY002
        a = (system.mll_norm_1() if structured
             else spla.onenormest(op(system.apply_mll, system.apply_mll_t), t=4))
        if structured:
            b = spla.onenormest(op(lambda y: system.apply_mll_inv(y, CONDITION_SOLVE_RTOL),
                                   lambda y: system.apply_mll_inv_t(y, CONDITION_SOLVE_RTOL)),
                                t=4)
        else:
            b = spla.onenormest(op(system.apply_mll_inv, system.apply_mll_inv_t), t=4)
    finally:
        np.random.set_state(state)  # noqa: NPY002
    return float(a * b)


def coupling_norm(system, dense=None) -> float:
    """Spectral norm of ``Gamma^LH = M_LL^{-1} M_LH``.

    A dense SVD when ``S * n_high`` is at most
    :data:`~fourier_sac._limits.DENSE_SPECTRAL_MAX` (of ``dense()`` if given, e.g. a
    cached coupling, else of ``system.coupling()``). Above: exactly, from per-state
    blocks, when the coupling is local (block diagonal, as for the classic target
    on-policy; :meth:`ProjectedSystem.local_coupling_norm
    <fourier_sac.fixed_point.ProjectedSystem.local_coupling_norm>` decides it from the
    numbers), else by :func:`top_singular_value` (seeded) on
    ``system.coupling_operator()``.
    """
    return coupling_norm_pair(system, dense)[0]


def coupling_norm_pair(system, dense=None, *, start: np.ndarray | None = None
                       ) -> tuple[float, np.ndarray | None]:
    """:func:`coupling_norm` and, where Lanczos ran, its top singular vector.

    Parameters
    ----------
    system : ProjectedSystem or DenseProjectedSystem
    dense : callable, optional
        As for :func:`coupling_norm`.
    start : ndarray, optional
        The vector this returned for a neighbouring problem (the previous point of a
        sweep): it warm-starts Lanczos (:func:`top_singular_pair`), and the norm is the
        same to the stopping rule. A vector of another length (another basis) is not
        used. Without one, a structured system starts from
        :meth:`ProjectedSystem.coupling_start
        <fourier_sac.fixed_point.ProjectedSystem.coupling_start>`.

    Returns
    -------
    norm : float
    vector : ndarray or None
        The top Ritz vector on the shorter side of ``Gamma^LH`` (``S * min(n_low,
        n_high)`` entries) where Lanczos ran; None for the dense, local or empty routes.
    """
    S, n_high = system.n_states, system.basis.n_high
    if n_high == 0:
        return 0.0, None
    if S * n_high <= _limits.DENSE_SPECTRAL_MAX:
        gamma = system.coupling() if dense is None else dense()
        return float(np.linalg.norm(gamma, 2)), None
    local_route = hasattr(system, "local_coupling_norm")
    local = system.local_coupling_norm() if local_route else None
    if local is not None:
        return local, None
    # (the structured system's solves to COUPLING_SOLVE_RTOL)
    op = (system.coupling_operator(rtol=COUPLING_SOLVE_RTOL) if local_route
          else system.coupling_operator())
    if start is not None and np.size(start) != min(op.shape):
        start = None
    if start is None and local_route:       # no neighbour's vector: a structured start
        start = system.coupling_start()
    return top_singular_pair(op, tol=COUPLING_NORM_TOL, start=start)


#: :func:`coupling_norm` stops Lanczos at this relative residual ...
COUPLING_NORM_TOL = 1e-7
#: ... with the solves of the low system inside each product to this residual, a
#: thousandth of the stopping rule: the norm's error from them is about the low system's
#: condition times this (1e-13 against strict solves at S = 800, discount 0.999).
COUPLING_SOLVE_RTOL = 1e-10
#: :func:`mll_condition`'s ``onenormest`` of ``M_LL^{-1}`` (an estimate of a few
#: significant digits at best) solves to this residual.
CONDITION_SOLVE_RTOL = 1e-9

#: A second Gram-Schmidt pass is made when the first leaves less than this fraction of the
#: vector's norm (Daniel, Gragg, Kaufman and Stewart 1976: ``1 / sqrt(2)``).
DGKS_RATIO = 2 ** -0.5


class _Basis:
    """Orthonormal vectors of length ``n``, kept as the rows of blocks of ``block`` rows:
    the memory is what the steps taken need (a doubling array would copy itself and hold
    up to twice that), and a product with the basis is one BLAS call per block."""

    def __init__(self, n: int, block: int = 8):
        self.n, self.block = n, block
        self.blocks: list[np.ndarray] = []
        self.size = 0

    def append(self, x: np.ndarray) -> None:
        row = self.size % self.block
        if row == 0:
            self.blocks.append(np.empty((self.block, self.n)))
        self.blocks[-1][row] = x
        self.size += 1

    @property
    def last(self) -> np.ndarray:
        return self.blocks[-1][(self.size - 1) % self.block]

    def _views(self):
        full, rest = divmod(self.size, self.block)
        return self.blocks[:full] + ([self.blocks[full][:rest]] if rest else [])

    def orthogonalise(self, x: np.ndarray) -> np.ndarray:
        """Remove from ``x`` (in place) its components along the basis, block after
        block: once, and once more when that removed most of ``x`` (the
        Daniel-Gragg-Kaufman-Stewart test: ``x`` is then nearly in the span and one pass
        leaves rounding errors along it). Returns the components removed, (size,)."""
        coef = np.zeros(self.size)
        if self.size:
            views = self._views()
            before = float(np.linalg.norm(x))
            for again in (False, True):
                if again and np.linalg.norm(x) >= DGKS_RATIO * before:
                    break
                start = 0
                for Q in views:
                    c = Q @ x
                    x -= Q.T @ c
                    coef[start:start + len(c)] += c
                    start += len(c)
        return coef

    def combine(self, weights: np.ndarray) -> np.ndarray:
        """The ``k = weights.shape[1]`` vectors ``sum_i weights[i, j] b_i``, (k, n)."""
        combined = np.zeros((weights.shape[1], self.n))
        start = 0
        for Q in self._views():
            combined += weights[start:start + len(Q)].T @ Q
            start += len(Q)
        return combined

    def restart(self, weights: np.ndarray) -> None:
        """Replace the basis, in place, by the ``k = weights.shape[1]`` vectors
        ``sum_i weights[i, j] b_i`` (only those ``k`` vectors more are held meanwhile)."""
        combined = self.combine(weights)
        self.size, self.blocks = 0, []      # (the old vectors are freed here)
        for row in combined:
            self.append(row)


def _lanczos_basis_size(length: int) -> int:
    """Vectors of ``length`` entries that :func:`top_singular_value` keeps before it
    restarts: :data:`~fourier_sac._limits.LANCZOS_BASIS_MAX_BYTES` over ``8 length``, at
    least 5."""
    return max(5, int(_limits.LANCZOS_BASIS_MAX_BYTES // (8 * length)))


#: A warm start of :func:`top_singular_value` is mixed with the seeded random start at
#: this weight (both unit vectors): a start that misses the top direction then does about
#: as well as a random one, and one near it still saves most of the steps.
WARM_START_NOISE = 0.3


def top_singular_value(op, *, tol: float = 1e-8, max_steps: int = 300, seed: int = 0,
                       max_basis: int | None = None, start: np.ndarray | None = None
                       ) -> float:
    """The largest singular value of a linear operator, by Lanczos on the smaller of
    ``op op^T`` and ``op^T op`` with full reorthogonalisation and thick restarts.

    Each step applies ``op`` and its adjoint once; the Krylov spaces are those of
    Golub-Kahan-Lanczos bidiagonalisation, and only the basis of the shorter side is
    held (``min(m, n)`` entries a vector). After ``k`` steps the projected
    ``T_k = Q_k^T C Q_k`` (``C`` the smaller Gram operator; tridiagonal, with a restart's
    arrow) has the Ritz values of ``C``; the top one, ``lambda``, gives
    ``sigma = sqrt(lambda)`` once its residual ``||C y - lambda y|| = beta_k |e_k^T s|``
    (``s`` its eigenvector of ``T_k``) is at most ``tol * lambda``, which is Golub-Kahan's
    ``||op^T u - sigma v|| <= tol * sigma``. The estimate never exceeds the top singular
    value (to rounding) and lies within about ``tol * sigma / 2`` of a singular value: of
    the top one when it is separated from the rest by more than that (then the error is
    about ``(tol sigma)^2 / delta`` for a gap ``delta``, the quadratic bound of Lanczos
    Ritz values); inside a tighter cluster at the top it may stop below the top by up to
    the cluster's width. For ``Gamma^LH`` this takes a few tens of operator
    applications, about half of what ARPACK's ``svds`` needs for the same accuracy, since
    each one is a Krylov solve of the low system.

    The basis holds at most ``max_basis`` vectors (default: what
    :data:`~fourier_sac._limits.LANCZOS_BASIS_MAX_BYTES` holds, so only very long vectors
    restart: 6 at ``2 x 10^5`` states and 5 low columns); when full, it restarts from the
    top half of its Ritz vectors (at least 3) and the next Lanczos vector (the thick
    restart of Wu and Simon, 2000), which keeps the Krylov information of the top
    pairs. A cluster of more near-equal top values than it keeps converges slowly (then
    ``max_steps`` ends it with a warning); raise ``max_basis`` for those.

    Parameters
    ----------
    op : scipy.sparse.linalg.LinearOperator or array, (m, n)
    tol : float
        Relative residual at which to stop.
    max_steps : int
        At most this many Lanczos steps (then the current estimate, whose residual is
        above ``tol``, with a warning).
    seed : int
        Seed of the random start (the result is reproducible).
    max_basis : int, optional
        Vectors before a restart (at least 5).
    start : (min(m, n),) ndarray, optional
        A warm start on the shorter side, e.g. the top vector of a neighbouring problem
        (:func:`top_singular_pair`); mixed with the random start at weight
        :data:`WARM_START_NOISE`. Nonzero and finite.

    Returns
    -------
    float

    Examples
    --------
    >>> A = np.random.default_rng(1).standard_normal((300, 200))
    >>> bool(abs(top_singular_value(A) - np.linalg.norm(A, 2)) < 1e-10 * np.linalg.norm(A, 2))
    True
    >>> bool(abs(top_singular_value(A, max_basis=6) - np.linalg.norm(A, 2))
    ...      < 1e-10 * np.linalg.norm(A, 2))
    True
    """
    return _top_singular(op, tol, max_steps, seed, max_basis, start, stacklevel=3)[0]


def top_singular_pair(op, *, tol: float = 1e-8, max_steps: int = 300, seed: int = 0,
                      max_basis: int | None = None, start: np.ndarray | None = None
                      ) -> tuple[float, np.ndarray | None]:
    """:func:`top_singular_value` and its top singular vector, to warm-start a
    neighbouring problem.

    Parameters
    ----------
    op, tol, max_steps, seed, max_basis, start
        As for :func:`top_singular_value`.

    Returns
    -------
    sigma : float
    vector : (min(m, n),) ndarray or None
        The top Ritz vector of the shorter side's Gram operator (unit norm; the right
        singular vector when ``n <= m``, the left one otherwise), None for an empty
        operator. Without convergence (a warning), the last step's Ritz vector.

    Examples
    --------
    >>> A = np.random.default_rng(1).standard_normal((300, 200))
    >>> sigma, v = top_singular_pair(A)           # v on the 200-side: A^T A v = sigma^2 v
    >>> bool(np.linalg.norm(A.T @ (A @ v) - sigma**2 * v) < 1e-6 * sigma**2)
    True
    >>> warm = top_singular_value(A + 1e-3, start=v)      # a neighbouring problem
    >>> bool(abs(warm - np.linalg.norm(A + 1e-3, 2)) < 1e-10 * warm)
    True
    """
    return _top_singular(op, tol, max_steps, seed, max_basis, start, stacklevel=3)


def _top_singular(op, tol, max_steps, seed, max_basis, start, stacklevel):
    import warnings

    max_steps = check_int(max_steps, "max_steps", minimum=1)
    op = spla.aslinearoperator(op)
    m, n = op.shape
    if min(m, n) == 0:
        return 0.0, None
    length = min(m, n)
    if m <= n:
        def gram(x):            # op op^T on the m-side
            return np.asarray(op.matvec(np.asarray(op.rmatvec(x)).ravel()), dtype=float).ravel()
    else:
        def gram(x):            # op^T op on the n-side
            return np.asarray(op.rmatvec(np.asarray(op.matvec(x)).ravel()), dtype=float).ravel()
    size = _lanczos_basis_size(length) if max_basis is None else int(max_basis)
    if size < 5:
        raise ValidationError(f"max_basis must be at least 5, got {max_basis!r}")
    # (the Krylov space is exhausted after `length` steps: no larger basis is needed)
    size = max(5, min(size, max_steps + 1, length + 1))
    keep = max(3, size // 2)    # Ritz vectors kept at a restart (half the basis)
    q = np.random.default_rng(seed).standard_normal(length)
    if start is not None:
        warm = as_float_array(start, "start", ndim=1)
        if warm.shape != (length,) or not np.linalg.norm(warm) > 0:
            raise ValidationError(
                f"start must be a nonzero vector of min(m, n) = {length} entries (the "
                f"shorter side of the {m} x {n} operator), got shape {warm.shape}"
                + ("" if warm.shape != (length,) else " and norm 0"))
        q = warm / np.linalg.norm(warm) + WARM_START_NOISE * q / np.linalg.norm(q)
    Q = _Basis(length, block=min(8, size))
    Q.append(q / np.linalg.norm(q))
    # T = Q^T C Q, its upper triangle recorded from the Gram-Schmidt coefficients
    T = np.zeros((size, size))
    lam, scale = 0.0, 0.0
    breakdown = 1e-13           # a new direction this small (relative): the space is exhausted
    vector = None
    for step in range(max_steps):
        j = Q.size - 1
        w = gram(Q.last)
        T[:Q.size, j] = Q.orthogonalise(w)
        beta = float(np.linalg.norm(w))
        k = Q.size
        upper = np.triu(T[:k, :k])
        evals, evecs = np.linalg.eigh(upper + np.triu(upper, 1).T)
        lam = max(float(evals[-1]), 0.0)
        scale = max(scale, lam, beta)
        residual = beta * abs(evecs[-1, -1])
        if beta <= breakdown * scale or residual <= tol * lam:
            return float(np.sqrt(lam)), Q.combine(evecs[:, -1:])[0]
        if step == max_steps - 1:   # (the Ritz vector of this basis, before it changes)
            vector = Q.combine(evecs[:, -1:])[0]
            break
        if k == size:           # thick restart: the top Ritz vectors and the next vector
            Q.restart(evecs[:, -keep:][:, ::-1])
            T[:] = 0.0
            T[np.arange(keep), np.arange(keep)] = evals[-keep:][::-1]
            # (the couplings of the next vector, beta s_k, are recorded by the next step)
        Q.append(w / beta)
    warnings.warn(f"top_singular_value: no convergence in {max_steps} steps (relative "
                  f"residual above {tol:g}); returning the estimate", RuntimeWarning,
                  stacklevel=stacklevel)
    return float(np.sqrt(lam)), vector
