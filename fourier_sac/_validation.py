"""Validation helpers shared by every public entry point.

Each helper raises a ``ValueError`` (or ``TypeError``) whose message names the
argument, the violated rule and the offending value, in the style
``transitions[3, 7] sums to 0.93, expected 1``.
"""

from __future__ import annotations

import numbers

import numpy as np
import scipy.sparse as sp

from ._linalg import SingularSystemError
from .errors import ValidationError, ValidationTypeError

#: Tolerance on row sums of stochastic arrays (transitions, policies).
STOCHASTIC_TOL = 1e-8
#: Row sums of a policy summarised (entropy, std) rather than solved with: a float32
#: softmax over a few hundred actions sums to 1 within about 1e-7.
SINGLE_PRECISION_STOCHASTIC_TOL = 1e-6

#: The two action-grid geometries: a circle (wrap-around) or a closed interval.
GRIDS = ("periodic", "interval")
#: The two basis kinds: ``"dft"``, real DFT modes on a periodic grid; ``"dct"``, DCT-II
#: modes on an interval.
KINDS = ("dft", "dct")


def as_float_array(x, name: str, ndim: int | tuple[int, ...] | None = None) -> np.ndarray:
    """Convert ``x`` to a float64 array, checking its dimension and finiteness.

    Real numbers only: complex values (whose imaginary part a conversion would drop) and
    text (which numpy would parse) are refused, as is anything that is no array.
    """
    raw = x if isinstance(x, np.ndarray) else None
    if raw is None and not sp.issparse(x):
        try:
            raw = np.asarray(x)
        except (TypeError, ValueError):
            raw = None        # ragged: the conversion below names it
    if raw is not None:
        kind = raw.dtype.kind
        if kind == "c":
            raise ValidationTypeError(f"{name} must be real, got complex values")
        if kind in "USa":
            raise ValidationTypeError(f"{name} must be a numeric array, got text")
        if kind == "O":
            for v in raw.flat:
                if isinstance(v, (str, bytes)):
                    raise ValidationTypeError(f"{name} must be a numeric array, got text")
                if isinstance(v, numbers.Complex) and not isinstance(v, numbers.Real):
                    raise ValidationTypeError(f"{name} must be real, got complex values")
        x = raw               # converted once
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValidationTypeError(
            f"{name} must be a numeric array, got {type(x).__name__}") from exc
    if ndim is not None:
        allowed = (ndim,) if isinstance(ndim, int) else ndim
        if arr.ndim not in allowed:
            raise ValidationError(
                f"{name} must have {' or '.join(map(str, allowed))} dimensions, "
                f"got shape {arr.shape}"
            )
    check_finite(arr, name)
    return arr


def _index_str(idx) -> str:
    return ", ".join(str(int(i)) for i in idx)


def check_finite(arr: np.ndarray, name: str) -> None:
    """Raise if ``arr`` holds a NaN or an infinity, naming the first such entry."""
    bad = ~np.isfinite(arr)
    if bad.any():
        if arr.ndim == 0:
            raise ValidationError(f"{name} is {arr}, expected a finite number")
        idx = np.argwhere(bad)[0]
        raise ValidationError(
            f"{name}[{_index_str(idx)}] is {arr[tuple(idx)]}, expected a finite number"
        )


def check_nonnegative(arr: np.ndarray, name: str) -> None:
    """Raise if ``arr`` has a negative entry, naming the first one."""
    neg = arr < 0
    if neg.any():
        idx = np.argwhere(neg)[0]
        raise ValidationError(f"{name}[{_index_str(idx)}] is {arr[tuple(idx)]:.6g}, expected >= 0")


def check_shape(arr: np.ndarray, shape: tuple[int, ...], name: str) -> None:
    if arr.shape != tuple(shape):
        raise ValidationError(f"{name} must have shape {tuple(shape)}, got {arr.shape}")


def check_row_stochastic(sums: np.ndarray, name: str, tol: float = STOCHASTIC_TOL) -> None:
    """Raise if any entry of ``sums`` (row sums, any shape) differs from 1."""
    bad = np.abs(sums - 1.0) > tol
    if bad.any():
        idx = np.argwhere(bad)[0]
        raise ValidationError(
            f"{name}[{_index_str(idx)}] sums to {sums[tuple(idx)]:.15g}, expected 1 "
            f"(within {tol:g})"
        )


def check_discount(discount) -> float:
    if not isinstance(discount, numbers.Real) or isinstance(discount, bool):
        raise ValidationTypeError(f"discount must be a real number, got {type(discount).__name__}")
    discount = float(discount)
    if not (0.0 <= discount < 1.0) or not np.isfinite(discount):
        raise ValidationError(f"discount must lie in [0, 1), got {discount}")
    return discount


def check_temperature(temperature) -> float:
    if not isinstance(temperature, numbers.Real) or isinstance(temperature, bool):
        raise ValidationTypeError(
            f"temperature must be a real number, got {type(temperature).__name__}")
    temperature = float(temperature)
    if not np.isfinite(temperature) or temperature < 0:
        raise ValidationError(f"temperature must be finite and >= 0, got {temperature}")
    return temperature


def check_real(value, name: str, *, low: float | None = None, high: float | None = None,
               low_open: bool = False, high_open: bool = False, finite: bool = True) -> float:
    """A real number in ``[low, high]`` (open at an end with ``low_open`` / ``high_open``),
    finite unless ``finite=False`` (which admits infinities; NaN is always rejected).

    Examples
    --------
    >>> check_real(0.5, "slip", low=0.0, high=1.0)
    0.5
    >>> check_real(0.0, "dt", low=0.0, low_open=True)
    Traceback (most recent call last):
    ...
    fourier_sac.errors.ValidationError: dt must be > 0.0, got 0.0
    """
    if not isinstance(value, numbers.Real) or isinstance(value, bool):
        raise ValidationTypeError(f"{name} must be a real number, got {value!r}")
    v = float(value)
    if np.isnan(v) or (finite and not np.isfinite(v)):
        raise ValidationError(f"{name} must be {'finite' if finite else 'a number'}, got {v}")
    if low is not None and (v < low or (low_open and v == low)):
        raise ValidationError(f"{name} must be {'>' if low_open else '>='} {low}, got {v}")
    if high is not None and (v > high or (high_open and v == high)):
        raise ValidationError(f"{name} must be {'<' if high_open else '<='} {high}, got {v}")
    return v


def check_grid(grid, name: str = "grid") -> str:
    """One of :data:`GRIDS`."""
    if grid not in GRIDS:
        raise ValidationError(f"{name} must be one of {GRIDS}, got {grid!r}")
    return grid


def check_kind(kind, name: str = "kind") -> str:
    """One of :data:`KINDS`."""
    if kind not in KINDS:
        raise ValidationError(f"{name} must be one of {KINDS}, got {kind!r}")
    return kind


def check_std(std, name: str = "std") -> np.ndarray:
    """``std`` as a 0-d or 1-d float array of finite, positive values."""
    if np.ndim(std) == 0:
        # as_float_array would report a 0-d NaN as "std[]", so scalars are checked here.
        try:
            if isinstance(std, (str, bytes)):
                raise TypeError
            value = float(std)
        except (TypeError, ValueError) as exc:
            raise ValidationTypeError(
                f"{name} must be a real number, got {type(std).__name__}") from exc
        if not np.isfinite(value) or value <= 0:
            raise ValidationError(f"{name} must be finite and > 0, got {value}")
        return np.asarray(value)
    arr = as_float_array(std, name, ndim=1)
    if arr.size == 0:
        raise ValidationError(f"{name} must hold at least one state, got shape (0,)")
    bad = np.flatnonzero(arr <= 0)
    if bad.size:
        i = int(bad[0])
        raise ValidationError(f"{name}[{i}] is {arr[i]:.6g}, expected > 0")
    return arr


def check_distribution(x, size: int, name: str = "initial") -> np.ndarray:
    """A probability vector of length ``size`` (e.g. an initial state distribution)."""
    mu = as_float_array(x, name, ndim=1)
    check_shape(mu, (size,), name)
    check_nonnegative(mu, name)
    total = mu.sum()
    if abs(total - 1.0) > STOCHASTIC_TOL:
        raise ValidationError(f"{name} sums to {total:.6g}, expected 1")
    return mu


def check_mdp(mdp, name: str = "mdp") -> None:
    """Raise unless ``mdp`` is a :class:`~fourier_sac.mdp.TabularMDP` or an opened store
    (:class:`~fourier_sac.store.ChunkedMDP`, which streams the same passes)."""
    from .mdp import TabularMDP  # mdp.py imports this module
    from .store import ChunkedMDP

    if not isinstance(mdp, (TabularMDP, ChunkedMDP)):
        raise ValidationTypeError(f"{name} must be a TabularMDP (or an opened .zarr store), "
                                  f"got {type(mdp).__name__}")


def check_action_shape(shape, name: str = "action_shape") -> tuple[int, ...]:
    """A non-empty tuple of axis sizes, each an integer >= 1."""
    if isinstance(shape, numbers.Integral) and not isinstance(shape, bool):
        shape = (shape,)
    if not isinstance(shape, (tuple, list, np.ndarray)) or len(shape) == 0:
        raise ValidationTypeError(f"{name} must be a non-empty tuple of axis sizes, got "
                                  f"{shape!r}")
    return tuple(check_int(int(a) if isinstance(a, np.integer) else a, f"{name}[{i}]",
                           minimum=1) for i, a in enumerate(shape))


def check_basis(basis, n_actions: int | None = None, name: str = "basis",
                action_shape: tuple | None = None):
    """Raise unless ``basis`` is a FourierBasis on ``n_actions`` actions (and, when given,
    on the product grid ``action_shape``)."""
    from .basis import FourierBasis  # basis.py imports this module

    if not isinstance(basis, FourierBasis):
        raise ValidationTypeError(f"{name} must be a FourierBasis, got {type(basis).__name__}")
    if n_actions is not None and basis.n_actions != n_actions:
        raise ValidationError(f"{name} has {basis.n_actions} actions but the MDP has {n_actions}; "
                         "they must match")
    if action_shape is not None and tuple(basis.action_shape) != tuple(action_shape):
        raise ValidationError(f"{name} is on the action grid {tuple(basis.action_shape)} but "
                              f"the MDP's is {tuple(action_shape)}; they must match")
    return basis


def check_filter(H, n_actions: int, name: str = "H") -> np.ndarray:
    """An ``(A, A)`` or ``(S, A, A)`` action-axis filter on ``n_actions`` actions."""
    H = as_float_array(H, name, ndim=(2, 3))
    A = n_actions
    if H.shape[-2:] != (A, A):
        raise ValidationError(
            f"{name} must have shape ({A}, {A}) or (S, {A}, {A}) to match basis.n_actions={A}, "
            f"got {H.shape}"
        )
    return H


def check_covariance(cov, n_states: int, n_actions: int,
                     name: str = "covariance") -> np.ndarray:
    """An (A, A) or (S, A, A) symmetric positive semi-definite covariance."""
    C = as_float_array(cov, name, ndim=(2, 3))
    A = n_actions
    if C.shape not in ((A, A), (n_states, A, A)):
        raise ValidationError(f"{name} must have shape ({A}, {A}) or ({n_states}, {A}, {A}), "
                         f"got {C.shape}")
    asym = float(np.abs(C - np.swapaxes(C, -1, -2)).max())
    scale = float(np.abs(C).max()) or 1.0
    if asym > 1e-10 * scale:
        raise ValidationError(f"{name} must be symmetric, got an asymmetry of {asym:.3g}")
    low = float(np.linalg.eigvalsh(C).min())
    if low < -1e-10 * scale:
        raise ValidationError(f"{name} must be positive semi-definite, got an eigenvalue "
                         f"{low:.3g}")
    return C


def check_int(value, name: str, minimum: int | None = None, maximum: int | None = None) -> int:
    if not isinstance(value, numbers.Integral) or isinstance(value, bool):
        raise ValidationTypeError(f"{name} must be an integer, got {value!r}")
    value = int(value)
    if minimum is not None and value < minimum:
        raise ValidationError(f"{name} must be >= {minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise ValidationError(f"{name} must be <= {maximum}, got {value}")
    return value


def check_policy(policy, n_states: int, n_actions: int, name: str = "policy") -> np.ndarray:
    """Validate an ``(S, A)`` row-stochastic policy and return it as float64."""
    pi = as_float_array(policy, name, ndim=2)
    check_shape(pi, (n_states, n_actions), name)
    check_nonnegative(pi, name)
    check_row_stochastic(pi.sum(axis=1), name)
    return pi


def check_distributions(policy, name: str = "policy") -> np.ndarray:
    """Finite, nonnegative rows ``(..., A)`` that sum to 1 within
    :data:`SINGLE_PRECISION_STOCHASTIC_TOL` (a policy summarised, not solved with: a
    float32 softmax from a network is one too), as float64."""
    pi = as_float_array(policy, name)
    if pi.ndim == 0 or pi.shape[-1] == 0:
        raise ValidationError(f"{name} must have a last axis of actions, got shape {pi.shape}")
    check_nonnegative(pi, name)
    check_row_stochastic(pi.sum(axis=-1), name, tol=SINGLE_PRECISION_STOCHASTIC_TOL)
    return pi


def check_critic(q, n_states: int, n_actions: int, name: str = "q") -> np.ndarray:
    """A finite ``(S, A)`` critic, as float64."""
    q = as_float_array(q, name, ndim=2)
    check_shape(q, (n_states, n_actions), name)
    return q


def check_density(density, n_states: int, n_actions: int, name: str = "density") -> np.ndarray:
    """Validate an ``(S, A)`` state-action density: finite, >= 0, positive on every state.

    A state with zero total density makes the Gram block ``V_s`` singular, so it is
    rejected up front with the offending states named.
    """
    n = as_float_array(density, name, ndim=2)
    check_shape(n, (n_states, n_actions), name)
    check_nonnegative(n, name)
    per_state = n.sum(axis=1)
    zero = np.flatnonzero(per_state <= 0)
    if zero.size:
        shown = ", ".join(map(str, zero[:10])) + (", ..." if zero.size > 10 else "")
        # a SingularSystemError (a ValueError): the system it would build is singular
        raise SingularSystemError(
            f"{name} is zero on {zero.size} state(s) [{shown}]; every state needs positive "
            "density (a zero state makes the Gram block V_s singular)"
        )
    return n


def as_rng(rng) -> np.random.Generator:
    """Normalise ``rng: int | np.random.Generator | None`` to a Generator."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or (isinstance(rng, numbers.Integral) and not isinstance(rng, bool)):
        if rng is not None and rng < 0:
            raise ValidationError(f"rng must be a seed >= 0, a numpy Generator or None, "
                                  f"got {rng}")
        return np.random.default_rng(rng)
    raise ValidationTypeError(
        f"rng must be an int, a numpy Generator or None, got {type(rng).__name__}")
