"""Linear solves on ``S x S`` systems with conditioning checks: one factorisation policy.

:class:`LinearSystem` holds one system and solves it, and its transpose, for any number
of right-hand sides: small or dense systems are factorised densely once (LAPACK LU with
a ``gecon`` condition estimate); large sparse ones are solved by Krylov methods (a sparse
LU of a random transition graph fills in badly), each judged by its true residual, and
factorised once when a call brings many right-hand sides or Krylov fails. Every ``S x S``
system of the toolkit goes through it.
"""

from __future__ import annotations

import numbers
import threading
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ._limits import (
    DENSE_FACTOR_MAX,
    DENSE_SOLVE_MAX,
    KRYLOV_BLOCK_COLUMNS,
    MANY_RHS,
    SPARSE_FACTOR_RHS_FRACTION,
)
from ._repr import one_line
from .errors import SingularSystemError, ValidationError

__all__ = [
    "SingularSystemError",
    "IllConditionedWarning",
    "SolveInfo",
    "LinearSystem",
    "solve_linear",
    "SOLVE_METHODS",
]

#: The ways :class:`LinearSystem` can solve (``"auto"``: its size-and-sparsity policy).
SOLVE_METHODS = ("auto", "dense", "krylov", "gmres", "splu")

#: Reciprocal condition below which a system is treated as singular.
RCOND_SINGULAR = 1e-13
#: Reciprocal condition below which a warning is issued.
RCOND_WARN = 1e-9
#: The largest residual target a call may ask for (:meth:`LinearSystem.solve`'s ``rtol``):
#: a tenth of the 1e-8 true residual at which a Krylov answer is accepted.
MAX_CALL_RTOL = 1e-9


class IllConditionedWarning(RuntimeWarning):
    """A linear system is ill-conditioned; its solution may have lost many digits."""


@dataclass(frozen=True)
class SolveInfo:
    """How a linear system was solved."""

    method: str
    residual: float
    rcond: float | None  # 1-norm reciprocal condition estimate (dense solves only)
    iterations: int | None = None

    def __repr__(self) -> str:
        return one_line(self, method=self.method, residual=self.residual, rcond=self.rcond,
                        iterations=self.iterations)


class LinearSystem:
    """An ``n x n`` system ``A x = b`` and its transpose, solved under one policy.

    This is the toolkit's single factorisation policy for its ``S x S`` systems (the
    projected system ``I - discount P_G`` and its low-band twin, policy evaluation
    ``I - discount P_pi``, the stationary systems). Chosen once, from the size and form
    of ``A``:

    - dense input, or at most :data:`~fourier_sac._limits.DENSE_SOLVE_MAX` unknowns: one
      LAPACK LU with a ``gecon`` condition estimate, factorised on the first solve and
      reused for every later one, either side;
    - larger sparse input: Krylov (BiCGSTAB, then restarted GMRES, each judged by its
      true residual), since a sparse LU of a random transition graph fills in badly; a
      call with more than :data:`~fourier_sac._limits.MANY_RHS` right-hand sides
      factorises instead, once: a dense LU up to
      :data:`~fourier_sac._limits.DENSE_FACTOR_MAX` unknowns; above, a sparse LU only when
      the columns number at least ``n / SPARSE_FACTOR_RHS_FRACTION`` (else block BiCGSTAB
      on slices of :data:`~fourier_sac._limits.KRYLOV_BLOCK_COLUMNS` columns, then the
      one-column route for any that did not converge). A Krylov failure falls back to a
      sparse LU. Threads may share a system (it is factorised once, and LAPACK is entered
      by one thread at a time); :attr:`info` then describes the last solve to finish.

    Parameters
    ----------
    A : (n, n) ndarray, sparse matrix or LinearOperator
    name : str
        Named in error messages, e.g. ``"I - discount * P_G"``.
    method : {"auto", "dense", "krylov", "gmres", "splu"}
        Override the policy (``"krylov"``: BiCGSTAB then GMRES then a sparse LU;
        ``"gmres"``: without BiCGSTAB).
    tol : float
        Relative residual target of the Krylov solvers.

    Attributes
    ----------
    info : SolveInfo or None
        How the last solve went (method, true relative residual, condition estimate).

    Examples
    --------
    >>> import scipy.sparse as sp
    >>> A = sp.identity(600, format="csr") - 0.9 * sp.eye(600, k=1, format="csr")
    >>> system = LinearSystem(A, "I - 0.9 J")
    >>> b = np.ones(600)
    >>> x = system.solve(b)
    >>> y = system.solve(b, transpose=True)
    >>> bool(np.abs(A @ x - b).max() < 1e-10 and np.abs(A.T @ y - b).max() < 1e-10)
    True
    >>> system.info.method in ("bicgstab", "gmres")      # 600 > DENSE_SOLVE_MAX: Krylov
    True
    >>> X = system.solve(np.eye(600)[:, :20])              # many columns: factorised once
    >>> system.info.method, bool(np.abs(A @ X - np.eye(600)[:, :20]).max() < 1e-12)
    ('dense', True)
    """

    def __init__(self, A, name: str = "system", *, method: str = "auto", tol: float = 1e-12):
        if method not in SOLVE_METHODS:
            raise ValidationError(f"method must be one of {', '.join(SOLVE_METHODS)}, got "
                                  f"{method!r}")
        if sp.issparse(A) and method != "splu":     # (splu takes it as CSC)
            A = A.tocsr()
            if not A.has_sorted_indices:    # (8 % faster products; a copy: the caller's
                A = A.copy()                # matrix keeps its own order)
                A.sort_indices()
        self.A, self.name, self.tol = A, name, tol
        self.n = A.shape[0]
        operator = sp.issparse(A) or isinstance(A, spla.LinearOperator)
        if method == "auto":
            method = "dense" if self.n <= DENSE_SOLVE_MAX or not operator else "krylov"
        self.method = method
        self._factor = None      # ("dense", lu, piv) or ("splu", SuperLU), built once
        self._rcond: float | None = None
        self._At = None
        self.info: SolveInfo | None = None

    def __repr__(self) -> str:
        return one_line(self, name=self.name, n=self.n, method=self.method,
                        factorised=self._factor is not None)

    # ------------------------------------------------------------ factorisations
    def _dense(self) -> np.ndarray:
        A = self.A
        if isinstance(A, spla.LinearOperator) and not sp.issparse(A):
            return A @ np.eye(self.n)
        return A.toarray() if sp.issparse(A) else np.asarray(A, dtype=float)

    def factorise(self, kind: str | None = None) -> None:
        """Factorise ``A`` now (``"dense"`` LU or ``"splu"``; default by size), once
        (also when several threads solve with one system at the same time)."""
        if self._factor is not None:
            return
        with _LAPACK_LOCK:
            if self._factor is None:
                self._factorise(kind)

    def _factorise(self, kind: str | None) -> None:
        if kind is None:
            kind = "dense" if (self.n <= DENSE_FACTOR_MAX or not sp.issparse(self.A)) \
                else "splu"
        if kind == "dense":
            Ad = self._dense()
            lu, piv, info = sla.lapack.dgetrf(Ad)
            if info > 0:
                raise SingularSystemError(
                    f"{self.name} is singular: zero pivot in row {info}, condition estimate inf")
            rcond, _ = sla.lapack.dgecon(lu, np.linalg.norm(Ad, 1), norm="1")
            if not rcond > RCOND_SINGULAR:
                raise SingularSystemError(
                    f"{self.name} is singular to working precision: condition estimate "
                    f"{1 / max(rcond, 1e-300):.3g}")
            if rcond < RCOND_WARN:
                warnings.warn(f"{self.name} is ill-conditioned: condition estimate "
                              f"{1 / rcond:.3g}", IllConditionedWarning, stacklevel=4)
            self._factor, self._rcond = ("dense", lu, piv), float(rcond)
        else:
            try:
                self._factor = ("splu", spla.splu(sp.csc_matrix(self.A)))
            except RuntimeError as exc:  # "Factor is exactly singular"
                raise SingularSystemError(f"{self.name} is singular: {exc}") from exc

    @property
    def rcond(self) -> float | None:
        """1-norm reciprocal condition estimate (after a dense factorisation), else None."""
        return self._rcond

    # ------------------------------------------------------------------- solves
    def solve(self, b: np.ndarray, *, transpose: bool = False, x0=None,
              rtol: float | None = None) -> np.ndarray:
        """``A^{-1} b`` (or ``A^{-T} b``) for ``b`` (n,) or (n, m); ``x0`` warm-starts Krylov.

        ``rtol`` overrides the Krylov residual target for this call (an estimator whose
        own accuracy is far coarser needs no 1e-12 solves), at most
        :data:`MAX_CALL_RTOL`: a Krylov answer is accepted only below a true relative
        residual of 1e-8 whatever the target. A factorised solve ignores it.

        Raises
        ------
        SingularSystemError
            If ``A`` is singular to working precision or no route reaches a relative
            residual of ``1e-8``.
        ValidationError
            If ``rtol`` is not a number in ``(0, MAX_CALL_RTOL]``.
        """
        check_rtol(rtol)
        b = np.asarray(b, dtype=float)
        # many columns pay for a factorisation: a dense LU while it is cheap; above
        # DENSE_FACTOR_MAX a sparse LU (which fills in) only for a column count that is a
        # sizeable fraction of n, else one Krylov solve per column
        m = b.shape[1] if b.ndim == 2 else 1
        many = m > MANY_RHS and (self.n <= DENSE_FACTOR_MAX
                                 or m * SPARSE_FACTOR_RHS_FRACTION >= self.n)
        if self._factor is None and (self.method == "dense"
                                     or (many and self.method in ("krylov", "gmres"))):
            self.factorise("dense" if self.method == "dense" else None)
        if self.method == "splu":
            self.factorise("splu")
        if self._factor is not None:
            return self._solve_factored(b, transpose)
        if b.ndim == 2:
            if b.shape[1] == 0:
                return np.zeros_like(b)
            return self._krylov_columns(b, transpose, x0, rtol)
        return self._krylov(b, transpose, x0, rtol)

    def _krylov_columns(self, B, transpose, X0, rtol=None):
        """Many right-hand sides by Krylov: BiCGSTAB on a slice of up to
        ``KRYLOV_BLOCK_COLUMNS`` columns at once (each column with its own scalars, one
        sparse product per step for the slice; the columns are independent and a slice's
        work vectors stay in cache), then the one-column route (BiCGSTAB, GMRES, sparse LU)
        for any column whose true residual is not below ``1e-8``."""
        A = self._matrix(transpose)
        X = np.empty_like(B)
        iters, worst = 0, 0.0
        for lo in range(0, B.shape[1], KRYLOV_BLOCK_COLUMNS):
            cols = slice(lo, min(B.shape[1], lo + KRYLOV_BLOCK_COLUMNS))
            if self._factor is not None:   # a column's fallback factorised: use it
                X[:, cols] = self._solve_factored(np.ascontiguousarray(B[:, cols]), transpose)
                worst = np.inf
                continue
            Bs = np.ascontiguousarray(B[:, cols])
            X0s = None if X0 is None else np.ascontiguousarray(np.asarray(X0, float)[:, cols])
            Xs, it = _block_bicgstab(A, Bs, X0s, self.tol if rtol is None else rtol, 2000)
            iters = max(iters, it)
            norms = np.sqrt(_column_dots(Bs, Bs))
            norms[norms == 0] = 1.0
            Rs = A @ Xs - Bs
            res = np.sqrt(_column_dots(Rs, Rs)) / norms
            bad = ~(np.isfinite(res) & (res < 1e-8))
            for j in np.flatnonzero(bad):
                Xs[:, j] = self._krylov(Bs[:, j], transpose,
                                        None if X0s is None else X0s[:, j], rtol)
            worst = max(worst, float(res[~bad].max(initial=0.0)))
            if bad.any():
                worst = np.inf      # some columns took the one-column route; info is theirs
            X[:, cols] = Xs
        if np.isfinite(worst):
            self.info = SolveInfo("bicgstab", worst, None, iters)
        return X

    def _matrix(self, transpose: bool):
        if not transpose:
            return self.A
        if self._At is None:
            # a sparse A's transpose as the CSC view of its rows, not a CSR copy: transposed
            # BiCGSTAB solves at S = 10^4 with 6 entries a row took 3.3 instead of 5.3 ms
            # (best of 7), and no copy is made
            self._At = self.A.T
        return self._At

    def _residual(self, x, b, transpose) -> float:
        A = self._matrix(transpose)
        # BLAS nrm2 (scaled): no overflow for values near the float range
        return float(sla.norm(A @ x - b, check_finite=False)
                     / (sla.norm(b, check_finite=False) or 1.0))

    def _solve_factored(self, b, transpose):
        kind = self._factor[0]
        with _LAPACK_LOCK:
            if kind == "dense":
                _, lu, piv = self._factor
                x, _ = sla.lapack.dgetrs(lu, piv, b, trans=1 if transpose else 0)
            else:
                x = self._factor[1].solve(b, trans="T" if transpose else "N")
        # the true residual costs a product with A per column: checked for a few columns
        few = b.ndim == 1 or b.shape[1] <= MANY_RHS
        res = self._residual(x, b, transpose) if few else float("nan")
        if kind == "splu" and not (np.all(np.isfinite(x)) and (res < 1e-8 or not few)):
            raise SingularSystemError(f"{self.name} is singular or badly conditioned: sparse LU "
                                      f"residual {res:.3g}")
        self.info = SolveInfo("dense" if kind == "dense" else "splu", res, self._rcond)
        return x

    def _krylov(self, b, transpose, x0, rtol=None):
        A = self._matrix(transpose)
        res, count = float("nan"), [0]
        for name_k, solver, kw in (("bicgstab", spla.bicgstab, dict(maxiter=2000)),
                                   ("gmres", spla.gmres, dict(restart=30, maxiter=100,
                                                               callback_type="pr_norm"))):
            if self.method == "gmres" and name_k == "bicgstab":
                continue
            count = [0]

            def cb(_, count=count):
                count[0] += 1

            x, _ = solver(A, b, x0=x0, rtol=self.tol if rtol is None else rtol, atol=0.0,
                          callback=cb, **kw)
            # judged by the true residual, not by whether the strict rtol was met
            res = self._residual(x, b, transpose)
            if np.all(np.isfinite(x)) and res < 1e-8:
                self.info = SolveInfo(name_k, res, None, count[0])
                return x
        if not sp.issparse(self.A):
            raise SingularSystemError(
                f"Krylov solvers on {self.name} did not converge: relative residual "
                f"{res:.3g} after {count[0]} GMRES iterations")
        # the fallback factorises once; later solves reuse it
        self.factorise("splu")
        return self._solve_factored(b, transpose)


#: Held while LAPACK or SuperLU factorise or solve: threads solving with one system at
#: once factorise it once, and enter those routines one at a time (two threads in scipy's
#: ``dgetrs`` at once were seen to corrupt the heap). Krylov solves, whose sparse products
#: and vector operations are thread safe, run in parallel.
_LAPACK_LOCK = threading.RLock()


def check_rtol(rtol) -> None:
    """Refuse a per-call Krylov target that is not a number in ``(0, MAX_CALL_RTOL]``
    (``None``, the system's own target, passes)."""
    if rtol is None:
        return
    if not isinstance(rtol, numbers.Real) or isinstance(rtol, bool) \
            or not 0.0 < rtol <= MAX_CALL_RTOL:
        raise ValidationError(f"rtol must be a number in (0, {MAX_CALL_RTOL:g}] (Krylov "
                              f"answers are accepted below a true residual of 1e-8), got "
                              f"{rtol!r}")


def _column_dots(U: np.ndarray, W: np.ndarray) -> np.ndarray:
    """Column-wise inner products of two (n, m) arrays, (m,)."""
    return np.einsum("ij,ij->j", U, W)


def _block_bicgstab(A, B: np.ndarray, X0, tol: float, maxiter: int):
    """Unpreconditioned BiCGSTAB on every column of ``B`` (n, m) at once.

    The same recurrence as for one column, with the scalars ``rho, alpha, omega`` per
    column and one sparse product per half-step for the whole block; a column is frozen
    once its recursive residual is below ``tol`` times its right-hand side's norm or its
    recurrence breaks down, so the caller must judge the result by the true residual.
    Returns ``(X, iterations)``.
    """
    m = B.shape[1]
    X = np.zeros_like(B) if X0 is None else X0.copy()
    R = B - A @ X if X0 is not None else B.copy()

    bnorm2 = _column_dots(B, B)
    bnorm2[bnorm2 == 0] = 1.0
    limit = tol**2 * bnorm2                      # squared residual norms to reach
    active = _column_dots(R, R) > limit
    # a random shadow residual: with the usual r_hat = r_0 a sparse right-hand side (a
    # unit vector, e.g. a column of the inverse) makes rho = r_hat . r vanish and the
    # recurrence break down
    Rhat = np.random.default_rng(0).standard_normal(B.shape)
    P = np.zeros_like(B)
    V = np.zeros_like(B)
    S_ = np.empty_like(B)
    rho_old, alpha, omega = np.ones(m), np.ones(m), np.ones(m)
    tiny = np.finfo(float).tiny

    def safe(x, ok):
        return np.where(ok, x, 1.0)

    it = 0
    while active.any() and it < maxiter:
        it += 1
        rho = _column_dots(Rhat, R)
        ok = active & (np.abs(rho) > tiny)
        beta = rho / safe(rho_old, ok) * alpha / safe(omega, np.abs(omega) > tiny)
        V *= omega                               # P = R + beta (P - omega V), in place
        P -= V
        P *= beta
        P += R
        V = A @ P
        denom = _column_dots(Rhat, V)
        ok &= np.abs(denom) > tiny
        a = np.where(ok, rho / safe(denom, ok), 0.0)
        np.multiply(V, a, out=S_)                # S = R - a V
        np.subtract(R, S_, out=S_)
        T = A @ S_
        tt = _column_dots(T, T)
        ok &= tt > tiny
        w = _column_dots(T, S_) / safe(tt, ok)
        a, w = np.where(ok, a, 0.0), np.where(ok, w, 0.0)   # frozen columns do not move
        X += a * P
        X += w * S_
        T *= w                                   # R = S - w T where the column moved
        S_ -= T
        np.copyto(R, S_, where=ok)
        rho_old = np.where(ok, rho, rho_old)
        alpha, omega = np.where(ok, a, alpha), np.where(ok, w, omega)
        active &= ok & (_column_dots(R, R) > limit)
    return X, it


def solve_linear(A, b: np.ndarray, name: str = "system", *, method: str = "auto",
                 tol: float = 1e-12):
    """Solve ``A x = b`` once under the :class:`LinearSystem` policy.

    Returns
    -------
    x : ndarray, like ``b``
    info : SolveInfo
    """
    system = LinearSystem(A, name, method=method, tol=tol)
    x = system.solve(b)
    return x, system.info
