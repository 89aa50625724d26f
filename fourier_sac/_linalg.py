"""Linear solves on ``S x S`` systems with conditioning checks.

Small systems are factorised densely (LAPACK LU with a ``gecon`` condition estimate);
large sparse ones use GMRES, since a sparse LU of a random transition graph fills in
badly, with a true-residual check and a sparse-LU fallback.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ._limits import DENSE_SOLVE_MAX
from ._repr import one_line
from .errors import SingularSystemError, ValidationError

__all__ = [
    "SingularSystemError",
    "IllConditionedWarning",
    "SolveInfo",
    "solve_linear",
]

#: Reciprocal condition below which a system is treated as singular.
RCOND_SINGULAR = 1e-13
#: Reciprocal condition below which a warning is issued.
RCOND_WARN = 1e-9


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


def _dense_solve(A: np.ndarray, b: np.ndarray, name: str):
    anorm = np.linalg.norm(A, 1)
    lu, piv, info = sla.lapack.dgetrf(A)
    if info > 0:
        raise SingularSystemError(
            f"{name} is singular: zero pivot in row {info}, condition estimate inf"
        )
    rcond, _ = sla.lapack.dgecon(lu, anorm, norm="1")
    if not rcond > RCOND_SINGULAR:
        raise SingularSystemError(
            f"{name} is singular to working precision: condition estimate "
            f"{1 / max(rcond, 1e-300):.3g}"
        )
    if rcond < RCOND_WARN:
        warnings.warn(
            f"{name} is ill-conditioned: condition estimate {1 / rcond:.3g}",
            IllConditionedWarning,
            stacklevel=3,
        )
    x, info = sla.lapack.dgetrs(lu, piv, b)
    return x, rcond


def solve_linear(A, b: np.ndarray, name: str = "system", *, method: str = "auto",
                 tol: float = 1e-12):
    """Solve ``A x = b`` for an ``(n, n)`` dense or sparse ``A``.

    Parameters
    ----------
    A : (n, n) ndarray, sparse matrix or LinearOperator
    b : (n,) or (n, m) ndarray
    name : str
        Used in error messages, e.g. ``"I - discount * P_G"``.
    method : {"auto", "dense", "krylov", "gmres", "splu"}
        ``"krylov"``: BiCGSTAB, then GMRES, then a sparse LU, each checked by its true
        residual.
    tol : float
        Relative residual target for GMRES.

    Returns
    -------
    x : ndarray, like ``b``
    info : SolveInfo

    Raises
    ------
    SingularSystemError
        If the system is singular, or GMRES and the sparse LU both fail to reach a
        relative residual of ``1e-8``.
    """
    n = A.shape[0]
    b = np.asarray(b, dtype=float)
    if method == "auto":
        method = "dense" if n <= DENSE_SOLVE_MAX or not (sp.issparse(A) or isinstance(
            A, spla.LinearOperator)) else "krylov"
    bnorm = np.linalg.norm(b) or 1.0
    if method == "dense":
        Ad = A.toarray() if sp.issparse(A) else np.asarray(A, dtype=float)
        x, rcond = _dense_solve(Ad, b, name)
        res = float(np.linalg.norm(Ad @ x - b) / bnorm)
        return x, SolveInfo("dense", res, float(rcond))
    if b.ndim == 2:
        cols = [solve_linear(A, b[:, j], name, method=method, tol=tol) for j in range(b.shape[1])]
        info = max((c[1] for c in cols), key=lambda i: i.residual)
        return np.column_stack([c[0] for c in cols]), info
    if method in ("krylov", "gmres"):
        # BiCGSTAB first (short recurrences, little overhead per iteration), then
        # restarted GMRES, which cannot break down, then a sparse LU.
        for name_k, solver, kw in (("bicgstab", spla.bicgstab, dict(maxiter=2000)),
                                   ("gmres", spla.gmres, dict(restart=30, maxiter=100,
                                                               callback_type="pr_norm"))):
            if method == "gmres" and name_k == "bicgstab":
                continue
            count = [0]

            def cb(_, count=count):
                count[0] += 1

            x, _ = solver(A, b, rtol=tol, atol=0.0, callback=cb, **kw)
            # judged by the true residual, not by whether the strict rtol was met
            res = float(np.linalg.norm(A @ x - b) / bnorm)
            if np.all(np.isfinite(x)) and res < 1e-8:
                return x, SolveInfo(name_k, res, None, count[0])
        if not sp.issparse(A):
            raise SingularSystemError(
                f"Krylov solvers on {name} did not converge: relative residual {res:.3g} "
                f"after {count[0]} GMRES iterations"
            )
        method = "splu"
    if method == "splu":
        try:
            x = spla.splu(sp.csc_matrix(A)).solve(b)
        except RuntimeError as exc:  # "Factor is exactly singular"
            raise SingularSystemError(f"{name} is singular: {exc}") from exc
        res = float(np.linalg.norm(A @ x - b) / bnorm)
        if not (np.all(np.isfinite(x)) and res < 1e-8):
            raise SingularSystemError(
                f"{name} is singular or badly conditioned: sparse LU residual {res:.3g}"
            )
        return x, SolveInfo("splu", res, None)
    raise ValidationError(
        f"method must be 'auto', 'dense', 'krylov', 'gmres' or 'splu', got {method!r}"
    )
