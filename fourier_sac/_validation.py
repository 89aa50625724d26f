"""Validation helpers shared by every public entry point.

Each helper raises a ``ValueError`` (or ``TypeError``) whose message names the
argument, the violated rule and the offending value, in the style
``transitions[3, 7] sums to 0.93, expected 1``.
"""

from __future__ import annotations

import numbers

import numpy as np

from ._linalg import SingularSystemError

#: Tolerance on row sums of stochastic arrays (transitions, policies).
STOCHASTIC_TOL = 1e-8


def as_float_array(x, name: str, ndim: int | tuple[int, ...] | None = None) -> np.ndarray:
    """Convert ``x`` to a float64 array, checking its dimension and finiteness."""
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a numeric array, got {type(x).__name__}") from exc
    if ndim is not None:
        allowed = (ndim,) if isinstance(ndim, int) else ndim
        if arr.ndim not in allowed:
            raise ValueError(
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
            raise ValueError(f"{name} is {arr}, expected a finite number")
        idx = np.argwhere(bad)[0]
        raise ValueError(
            f"{name}[{_index_str(idx)}] is {arr[tuple(idx)]}, expected a finite number"
        )


def check_nonnegative(arr: np.ndarray, name: str) -> None:
    """Raise if ``arr`` has a negative entry, naming the first one."""
    neg = arr < 0
    if neg.any():
        idx = np.argwhere(neg)[0]
        raise ValueError(f"{name}[{_index_str(idx)}] is {arr[tuple(idx)]:.6g}, expected >= 0")


def check_shape(arr: np.ndarray, shape: tuple[int, ...], name: str) -> None:
    if arr.shape != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got {arr.shape}")


def check_row_stochastic(sums: np.ndarray, name: str, tol: float = STOCHASTIC_TOL) -> None:
    """Raise if any entry of ``sums`` (row sums, any shape) differs from 1."""
    bad = np.abs(sums - 1.0) > tol
    if bad.any():
        idx = np.argwhere(bad)[0]
        raise ValueError(
            f"{name}[{_index_str(idx)}] sums to {sums[tuple(idx)]:.6g}, expected 1"
        )


def check_discount(discount) -> float:
    if not isinstance(discount, numbers.Real) or isinstance(discount, bool):
        raise TypeError(f"discount must be a real number, got {type(discount).__name__}")
    discount = float(discount)
    if not (0.0 <= discount < 1.0) or not np.isfinite(discount):
        raise ValueError(f"discount must lie in [0, 1), got {discount}")
    return discount


def check_temperature(temperature) -> float:
    if not isinstance(temperature, numbers.Real) or isinstance(temperature, bool):
        raise TypeError(f"temperature must be a real number, got {type(temperature).__name__}")
    temperature = float(temperature)
    if not np.isfinite(temperature) or temperature < 0:
        raise ValueError(f"temperature must be finite and >= 0, got {temperature}")
    return temperature


def check_int(value, name: str, minimum: int | None = None, maximum: int | None = None) -> int:
    if not isinstance(value, numbers.Integral) or isinstance(value, bool):
        raise TypeError(f"{name} must be an integer, got {value!r}")
    value = int(value)
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise ValueError(f"{name} must be <= {maximum}, got {value}")
    return value


def check_policy(policy, n_states: int, n_actions: int, name: str = "policy") -> np.ndarray:
    """Validate an ``(S, A)`` row-stochastic policy and return it as float64."""
    pi = as_float_array(policy, name, ndim=2)
    check_shape(pi, (n_states, n_actions), name)
    check_nonnegative(pi, name)
    check_row_stochastic(pi.sum(axis=1), name)
    return pi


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
    if rng is None or isinstance(rng, numbers.Integral):
        return np.random.default_rng(rng)
    raise TypeError(f"rng must be an int, a numpy Generator or None, got {type(rng).__name__}")
