"""Stochastic policies on the action grid, as ``(S, A)`` row-stochastic arrays."""

from __future__ import annotations

import numpy as np
from scipy.special import entr, logsumexp

from ._blocks import row_blocks
from ._validation import (
    as_float_array,
    check_action_shape,
    check_distributions,
    check_grid,
    check_int,
    check_policy,
    check_temperature,
)
from .errors import ValidationError
from .mdp import action_grid

__all__ = [
    "uniform_policy",
    "boltzmann_policy",
    "gaussian_policy",
    "mix_policy",
    "entropy",
    "normalized_entropy",
    "policy_std",
]


def uniform_policy(n_states: int, n_actions: int) -> np.ndarray:
    """The uniform policy, ``(S, A)``.

    Examples
    --------
    >>> uniform_policy(1, 4)
    array([[0.25, 0.25, 0.25, 0.25]])
    """
    n_states = check_int(n_states, "n_states", minimum=1)
    n_actions = check_int(n_actions, "n_actions", minimum=1)
    return np.full((n_states, n_actions), 1.0 / n_actions)


def boltzmann_policy(q: np.ndarray, temperature: float) -> np.ndarray:
    """``pi(a|s) ∝ exp(q(s, a) / temperature)``, stable at any temperature.

    ``temperature = 0`` gives the greedy policy (uniform over exact ties). Large
    temperatures approach the uniform policy without overflow.

    Parameters
    ----------
    q : (S, A) ndarray
    temperature : float, >= 0

    Returns
    -------
    (S, A) ndarray

    Examples
    --------
    >>> q = np.array([[0.0, 1.0, 1.0]])
    >>> boltzmann_policy(q, 0.0)
    array([[0. , 0.5, 0.5]])
    >>> bool(np.allclose(boltzmann_policy(q, 1e12), 1 / 3))
    True
    >>> boltzmann_policy(q, 1e-300)
    array([[0. , 0.5, 0.5]])
    """
    q = as_float_array(q, "q", ndim=2)
    if 0 in q.shape:
        raise ValidationError(f"q must have at least one state and one action, got shape "
                              f"{q.shape}")
    temperature = check_temperature(temperature)
    qmax = q.max(axis=1, keepdims=True)
    if temperature == 0.0:
        greedy = (q == qmax).astype(float)
        return greedy / greedy.sum(axis=1, keepdims=True)
    with np.errstate(over="ignore"):
        z = q - qmax              # (a range beyond the float range: -inf, harmless)
        z /= temperature          # <= 0; -inf at tiny temperatures is harmless
    z[q == qmax] = 0.0            # (each row's largest term exp(0) = 1: no under- or
    np.exp(z, out=z)              # overflow in the sum, which lies in [1, A])
    z /= z.sum(axis=1, keepdims=True)
    return z


def gaussian_policy(mean, std, n_actions, grid: str = "periodic") -> np.ndarray:
    """A Gaussian with per-state mean and std, discretised on the action grid.

    The weight of grid point ``x_a`` is ``exp(-d(x_a, mean)^2 / (2 std^2))`` with ``d``
    the distance on the grid's geometry (wrapped on a periodic grid), normalised per
    state. ``std = 0`` puts all mass on the nearest grid point. On a product grid the
    Gaussian is the product of one such factor per axis (independent axes), flattened
    in row-major order.

    Parameters
    ----------
    mean : (S,) array_like or float; (S, d) or (d,) on a product grid
    std : (S,) array_like or float; on a product grid a scalar, (d,), (S, 1) or (S, d)
    n_actions : int or tuple of int
        Grid size ``A``, or the action shape ``(A_1, ..., A_d)``.
    grid : {"periodic", "interval"}

    Returns
    -------
    (S, A) ndarray

    Examples
    --------
    >>> p = gaussian_policy([0.0], [0.0], 5, grid="interval")
    >>> p
    array([[0., 0., 1., 0., 0.]])
    >>> gaussian_policy([[0.0, 0.5]], 0.0, (3, 4), grid="periodic").reshape(3, 4)
    array([[0., 0., 0., 0.],
           [0., 0., 0., 1.],
           [0., 0., 0., 0.]])
    """
    if isinstance(n_actions, (tuple, list)):
        shape = check_action_shape(n_actions, "n_actions")
        if len(shape) > 1:
            return _product_gaussian(mean, std, shape, grid)
        n_actions = shape[0]
        if np.ndim(mean) == 2 and np.shape(mean)[1] == 1:   # (S, 1): one axis
            mean = np.asarray(mean)[:, 0]
        if np.ndim(std) == 2 and np.shape(std)[1] == 1:
            std = np.asarray(std)[:, 0]
    for name, value in (("mean", mean), ("std", std)):
        if np.ndim(value) > 1:
            raise ValidationError(f"{name} must be a number or (S,) on a one-axis grid of "
                                  f"{n_actions} actions (a product grid takes action_shape), "
                                  f"got shape {np.shape(value)}")
    return _gaussian_1d(mean, std, n_actions, grid)


def _product_gaussian(mean, std, shape: tuple[int, ...], grid: str) -> np.ndarray:
    d = len(shape)
    given = np.shape(mean)
    mean = np.atleast_2d(as_float_array(mean, "mean", ndim=(1, 2)))
    if mean.shape[1] != d:
        raise ValidationError(f"mean must have one column per action axis, (S, {d}) or "
                              f"({d},), got shape {given}")
    std = as_float_array(std, "std", ndim=(0, 1, 2))
    try:
        std = np.broadcast_to(std, mean.shape)
    except ValueError:
        raise ValidationError(f"std must be a scalar, ({d},), (S, 1) or (S, {d}) to match "
                              f"mean {mean.shape}, got shape {std.shape}") from None
    out = np.ones((mean.shape[0], 1))
    for i, size in enumerate(shape):
        axis = _gaussian_1d(mean[:, i], std[:, i], size, grid)
        out = (out[:, :, None] * axis[:, None, :]).reshape(mean.shape[0], -1)
    return out


def _gaussian_1d(mean, std, n_actions: int, grid: str) -> np.ndarray:
    check_grid(grid)
    mean = np.atleast_1d(as_float_array(mean, "mean"))
    std = np.atleast_1d(as_float_array(std, "std"))
    if std.size != 1 and mean.size != 1 and std.shape != mean.shape:
        raise ValidationError(f"std must be a number or one per state like mean "
                              f"{mean.shape}, got shape {std.shape}")
    mean, std = np.broadcast_arrays(mean, std)
    if (std < 0).any():
        i = int(np.flatnonzero(std < 0)[0])
        raise ValidationError(f"std[{i}] is {std[i]:.6g}, expected >= 0")
    x = action_grid(n_actions, grid)
    d = x[None, :] - mean[:, None]
    if grid == "periodic":
        d = (d + 1.0) % 2.0 - 1.0
    d2 = d**2
    with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
        logw = -d2 / (2.0 * std[:, None] ** 2)
    # std = 0, or so small that its square underflows: the limit, the nearest grid point
    sharp = (std == 0) | ~np.isfinite(logw).any(axis=1)
    if sharp.any():
        nearest = np.argmin(d2[sharp], axis=1)
        logw[sharp] = -np.inf
        logw[np.flatnonzero(sharp), nearest] = 0.0
    p = np.exp(logw - logsumexp(logw, axis=1, keepdims=True))
    return p / p.sum(axis=1, keepdims=True)


def mix_policy(policy: np.ndarray, floor: float) -> np.ndarray:
    """Mix with the uniform policy: ``(1 - floor) pi + floor / A`` (an exploration floor).

    Examples
    --------
    >>> mix_policy(np.array([[1.0, 0.0]]), 0.5)
    array([[0.75, 0.25]])
    """
    pi = as_float_array(policy, "policy", ndim=2)
    check_policy(pi, *pi.shape)
    floor = float(floor)
    if not 0.0 <= floor <= 1.0:
        raise ValidationError(f"floor must lie in [0, 1], got {floor}")
    return (1.0 - floor) * pi + floor / pi.shape[1]


def entropy(policy: np.ndarray) -> np.ndarray:
    """Shannon entropy per state, ``H(s) = -sum_a pi log pi`` with ``0 log 0 = 0``.

    Examples
    --------
    >>> entropy(np.array([[0.5, 0.5, 0.0], [1.0, 0.0, 0.0]]))
    array([0.69314718, 0.        ])
    """
    return _entropy(check_distributions(policy))


def _entropy(p: np.ndarray) -> np.ndarray:
    """:func:`entropy` of distributions already checked (a projected system's policy)."""
    if p.ndim != 2:
        return entr(p).sum(axis=-1) + 0.0  # -0.0 -> 0.0
    # rows in blocks: no second (S, A) array (205 MB at S = 2e5, A = 128); p log max(p,
    # tiny), so 0 log 0 = 0 (a subnormal p adds under 2e-305), and one contraction: a
    # quarter of the time of scipy's entr and a sum (half that of a masked log, on a
    # policy in cache)
    out = np.empty(p.shape[0])
    blocks = row_blocks(*p.shape)
    logs = np.empty((blocks[0][1] - blocks[0][0] if blocks else 0, p.shape[1]))
    for s0, s1 in blocks:
        block, log = p[s0:s1], logs[:s1 - s0]
        np.log(np.maximum(block, np.finfo(float).tiny, out=log), out=log)
        out[s0:s1] = -np.einsum("sa,sa->s", block, log)
    return out + 0.0


def normalized_entropy(policy: np.ndarray) -> np.ndarray:
    """Entropy per state divided by ``log A`` (1 for uniform, 0 for deterministic)."""
    pi = check_distributions(policy)
    A = pi.shape[-1]
    return entropy(pi) / np.log(A) if A > 1 else np.zeros(pi.shape[:-1])


def policy_std(policy: np.ndarray, grid: str = "periodic",
               action_shape: tuple | None = None) -> np.ndarray:
    """Standard deviation of the action coordinate under ``policy``, per state.

    On a periodic grid the circular standard deviation ``sqrt(-2 log R) / pi`` (in
    action units, the circle having length 2) is used. On a product grid
    (``action_shape`` with ``d >= 2`` axes) the std of each axis' marginal, ``(S, d)``.

    Examples
    --------
    >>> pi = gaussian_policy([[0.0, 0.0]], [[0.1, 0.3]], (32, 32), grid="interval")
    >>> policy_std(pi, "interval", (32, 32)).round(2)
    array([[0.1, 0.3]])
    """
    pi = check_distributions(policy)
    if action_shape is not None:
        shape = check_action_shape(action_shape)
        if int(np.prod(shape)) != pi.shape[-1]:
            raise ValidationError(f"action_shape {shape} holds {int(np.prod(shape))} actions "
                                  f"but the policy has {pi.shape[-1]}")
        if len(shape) > 1:
            grid_pi = pi.reshape(pi.shape[:-1] + shape)
            lead = pi.ndim - 1
            marginals = [grid_pi.sum(axis=tuple(lead + j for j in range(len(shape)) if j != i))
                         for i in range(len(shape))]
            return np.stack([policy_std(m, grid) for m in marginals], axis=-1)
    x = action_grid(pi.shape[-1], grid)
    if grid == "periodic":
        z = pi @ np.exp(1j * np.pi * x)
        R = np.clip(np.abs(z), 1e-300, 1.0)
        return np.sqrt(-2.0 * np.log(R)) / np.pi
    m = pi @ x
    return np.sqrt(np.maximum(pi @ x**2 - m**2, 0.0))
