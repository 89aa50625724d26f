"""Linear solves on ``S x S`` systems with conditioning checks: one factorisation policy.

:class:`LinearSystem` holds one system and solves it, and its transpose, for any number
of right-hand sides: small or dense systems are factorised densely once (LAPACK LU with
a ``gecon`` condition estimate); large sparse ones are solved by Krylov methods (a sparse
LU of a random transition graph fills in badly), each judged by its true residual, and
factorised once when a call brings many right-hand sides or Krylov fails. Every ``S x S``
system of the toolkit goes through it.
"""

from __future__ import annotations

import functools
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
    MANY_RHS,
    SPARSE_FACTOR_RHS_FRACTION,
)
from ._repr import one_line
from .errors import SingularSystemError, ValidationError

__all__ = [
    "SingularSystemError",
    "IllConditionedWarning",
    "SolveInfo",
    "Deflation",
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


@dataclass(frozen=True, eq=False)
class Deflation:
    """A known eigenvalue of a system ``A`` with its right and left vectors: ``A right =
    value right`` and ``left^T A = value left^T``, ``left^T right = 1``, to rounding.

    A one-column BiCGSTAB solve of ``A x = b`` then solves ``A y = b - c A right`` with
    ``c = left^T b / value`` and returns ``x = c right + y`` (the transpose swaps the
    vectors; the GMRES fallback and factorised solves do not deflate). The answer is
    exact to the solve's residual whatever the vectors; the saving needs them accurate to
    about the solve's tolerance (poor ones can cost iterations): the right-hand side then
    has no part along the eigenvector, and an eigenvalue near 0 (``1 - discount`` for
    ``I - discount P_pi``, whose vectors are ``1`` and the stationary law) is what slows a
    Krylov method most. At ``S = 10^4`` BiCGSTAB took 15 instead of 17.5 iterations at
    discount 0.9, 17.4 instead of 21.3 at 0.99. The vectors are kept as read-only copies.
    """

    right: np.ndarray
    left: np.ndarray
    value: float

    def __post_init__(self):
        value = self.value
        if isinstance(value, bool) or not isinstance(value, numbers.Real) \
                or not np.isfinite(value) or value == 0.0:
            raise ValidationError(f"value must be a finite nonzero number (the eigenvalue "
                                  f"divides), got {value!r}")
        vectors = {}
        for name in ("right", "left"):
            v = np.array(getattr(self, name), dtype=float)
            if v.ndim != 1 or not np.all(np.isfinite(v)):
                raise ValidationError(f"{name} must be a 1-D array of finite numbers, got "
                                      f"shape {v.shape}")
            v.flags.writeable = False
            vectors[name] = v
        if vectors["right"].shape != vectors["left"].shape:
            raise ValidationError(f"right and left must have the same length, got "
                                  f"{vectors['right'].size} and {vectors['left'].size}")
        object.__setattr__(self, "right", vectors["right"])
        object.__setattr__(self, "left", vectors["left"])
        object.__setattr__(self, "value", float(value))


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
      the columns number at least ``n / SPARSE_FACTOR_RHS_FRACTION`` (else the
      one-column Krylov route for each column). A Krylov failure falls back to a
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
    deflation : Deflation, optional
        A known eigen-triple of ``A`` that the one-column BiCGSTAB solves deflate.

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

    def __init__(self, A, name: str = "system", *, method: str = "auto", tol: float = 1e-12,
                 deflation: Deflation | None = None):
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
        self.deflation = deflation
        self._deflated_images: dict[bool, np.ndarray] = {}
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
        if x0 is not None:
            x0 = np.asarray(x0, dtype=float)
            if x0.size != b.size:
                raise ValidationError(f"x0 must have the right-hand side's shape {b.shape}, "
                                      f"got shape {x0.shape}")
            x0 = x0.reshape(b.shape)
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
        """Many right-hand sides by Krylov, one column at a time: :func:`_bicgstab`, then
        the rest of the one-column route (GMRES, sparse LU) for a column whose true
        residual is not below ``1e-8``; once such a fallback has factorised the system,
        the remaining columns by that factorisation.

        A block recurrence over (n, m) work arrays (one sparse product per step for the
        block) is slower here: its dozen work arrays leave the cache, while one column's
        stay in it. Columns of ``(I - 0.9 P_G)^{-1}`` at 10^4 states: 2.8 ms a column one
        at a time, 3.7-5.4 ms in blocks of 8-64 columns.
        """
        A = self._matrix(transpose)
        tol = self.tol if rtol is None else rtol
        X = np.empty_like(B)
        iters, worst = 0, 0.0
        for j in range(B.shape[1]):
            if self._factor is not None:   # a column's fallback factorised: use it
                X[:, j:] = self._solve_factored(np.ascontiguousarray(B[:, j:]), transpose)
                return X
            b = np.ascontiguousarray(B[:, j])
            x0 = None if X0 is None else X0[:, j]
            if self.method == "gmres":      # (without BiCGSTAB, as for one column)
                X[:, j] = self._krylov(b, transpose, x0, rtol)
                worst = np.inf
                continue
            x, it = self._bicgstab_column(A, b, x0, tol, transpose)
            # BLAS nrm2 (scaled): no overflow for values near the float range
            res = float(sla.norm(A @ x - b, check_finite=False)
                        / (sla.norm(b, check_finite=False) or 1.0))
            if np.all(np.isfinite(x)) and res < 1e-8:
                iters, worst = max(iters, it), max(worst, res)
            else:           # the rest of the route (BiCGSTAB would fail the same way)
                x = self._krylov(b, transpose, x0, rtol, tried_bicgstab=True)
                worst = np.inf      # a column took the rest of the route; info is its own
            X[:, j] = x
        if np.isfinite(worst):
            self.info = SolveInfo("bicgstab", worst, None, iters)
        return X

    def _bicgstab_column(self, A, b: np.ndarray, x0, tol: float, transpose: bool):
        """:func:`_bicgstab` on one column, through :attr:`deflation` when there is one:
        ``x = c u + y`` with ``A y = b - c A u`` solved to ``tol |b|``."""
        if self.deflation is None:
            return _bicgstab(A, b, x0, tol, 2000)
        u, v = ((self.deflation.left, self.deflation.right) if transpose
                else (self.deflation.right, self.deflation.left))
        if transpose not in self._deflated_images:
            if u.shape != b.shape:
                raise ValidationError(f"deflation: vectors of {u.size} entries for a system "
                                      f"of {b.size} unknowns")
            self._deflated_images[transpose] = np.asarray(self._matrix(transpose) @ u,
                                                          dtype=float)
        c = float(v @ b) / self.deflation.value
        rhs = b - c * self._deflated_images[transpose]
        scale = float(sla.norm(rhs, check_finite=False))
        if not np.isfinite(c) or not np.isfinite(scale):    # (judged by the true residual)
            return _bicgstab(A, b, x0, tol, 2000)
        if scale == 0.0:
            return c * u, 0
        y0 = None if x0 is None else np.reshape(x0, b.shape) - c * u
        y, it = _bicgstab(A, rhs, y0, tol * float(sla.norm(b, check_finite=False)) / scale,
                          2000)
        y += c * u
        return y, it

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

    def _krylov(self, b, transpose, x0, rtol=None, tried_bicgstab: bool = False):
        A = self._matrix(transpose)
        res, count = float("nan"), [0]
        tol = self.tol if rtol is None else rtol
        for name_k in ("bicgstab", "gmres"):
            if name_k == "bicgstab" and (self.method == "gmres" or tried_bicgstab):
                continue
            if name_k == "bicgstab":
                x, iterations = self._bicgstab_column(A, b, x0, tol, transpose)
                count = [iterations]
            else:
                count = [0]

                def cb(_, count=count):
                    count[0] += 1

                x, _ = spla.gmres(A, b, x0=x0, rtol=tol, atol=0.0, restart=30, maxiter=100,
                                  callback_type="pr_norm", callback=cb)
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


@functools.lru_cache(maxsize=4)
def _shadow(n: int) -> np.ndarray:
    """The seeded random shadow residual of :func:`_bicgstab` for ``n`` unknowns (read-only,
    drawn once per size)."""
    out = np.random.default_rng(0).standard_normal(n)
    out.flags.writeable = False
    return out


def _bicgstab(A, b: np.ndarray, x0, tol: float, maxiter: int) -> tuple[np.ndarray, int]:
    """Unpreconditioned BiCGSTAB on one right-hand side ``b`` (n,), to the recursive
    residual ``tol |b|``.

    The recurrence of van der Vorst (1992) with a random shadow residual (the usual
    ``r_hat = r_0`` breaks down on a sparse right-hand side, such as the unit vectors
    ``onenormest`` applies: scipy's ``bicgstab`` then fell back to GMRES, 13 instead of
    2.6 ms a solve at 10^4 states), on 1-D arrays updated in place with scalar
    coefficients (about 140 instead of 180 us an iteration there, 5 entries a row). It
    solves for ``b / |b|`` (scale-invariant, no overflow in the inner products; a zero
    ``b`` gives ``x = 0`` exactly) and stops at a breakdown or a stagnation: ``r_hat``
    (nearly) orthogonal to ``r`` or to ``A p``, or ``A s`` (nearly) orthogonal to ``s``
    (the minimal-residual step then moves nothing), each to working precision relative
    to the vectors' norms. The caller judges the answer by its true residual. Returns
    ``(x, iterations)``.
    """
    scale = float(sla.norm(b, check_finite=False))      # BLAS nrm2, scaled
    if scale == 0.0:
        return np.zeros_like(b), 0
    if not np.isfinite(scale):                          # (refused by the true residual)
        return np.full_like(b, np.nan), 0
    eps = np.finfo(float).eps
    x = np.zeros_like(b) if x0 is None else np.array(x0, dtype=float).reshape(b.shape)
    x /= scale
    r = b / scale
    if x0 is not None:
        r -= A @ x
    limit = tol * tol                   # squared residual norm to reach (|b| = 1 now)
    rr = float(r @ r)
    if rr <= limit:
        return x * scale, 0
    rhat = _shadow(b.shape[0])
    rhat_norm = float(np.sqrt(rhat @ rhat))
    p, v, s = np.zeros_like(b), np.zeros_like(b), np.empty_like(b)
    rho_old = alpha = omega = 1.0
    it = 0
    while it < maxiter:
        it += 1
        rho = float(rhat @ r)
        if abs(rho) <= eps * rhat_norm * np.sqrt(rr):
            break
        beta = (rho / rho_old) * (alpha / omega)
        v *= omega                       # p = r + beta (p - omega v), in place
        p -= v
        p *= beta
        p += r
        v = A @ p
        denom = float(rhat @ v)
        if abs(denom) <= eps * rhat_norm * np.sqrt(float(v @ v)):
            break
        alpha = rho / denom
        np.multiply(v, alpha, out=s)     # s = r - alpha v
        np.subtract(r, s, out=s)
        ss = float(s @ s)
        if ss <= limit:
            x += alpha * p
            break
        t = A @ s
        tt, ts = float(t @ t), float(t @ s)
        x += alpha * p
        if abs(ts) <= eps * np.sqrt(tt * ss):
            break
        omega = ts / tt
        x += omega * s
        t *= omega                       # r = s - omega t
        np.subtract(s, t, out=r)
        rr = float(r @ r)
        if rr <= limit:
            break
        rho_old = rho
    return x * scale, it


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
