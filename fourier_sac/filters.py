"""Action-axis filters for the target critic, and their frequency responses.

A filter is a linear map ``H`` along the action axis, an ``(A, A)`` array (or
``(S, A, A)``, one per state) acting on a critic ``q`` of shape ``(A,)`` as
``(H q)[a] = sum_b H[a, b] q[b]``. It is applied to the *target* critic: the filtered
target map of paper_appendix.md (section 3) is ``G = (I_S kron H) Phi``.

The paper's filter (section "A filter that adapts to temperature values", eqs.
finitefilter and deltas) samples the critic at ``2 taps + 1`` shifted actions,

    (h * Q)(a) = sum_{k=-taps..taps} w_k Q(a + delta_k),
    w_k = sinc(x_k) = sin(pi x_k) / (pi x_k),   delta_k = x_k pi / w_cutoff,   x_k = k / taps,

with ``w_cutoff = pi / (2 sigma)`` (eq. main_cutoff), so ``delta_k = 2 sigma x_k`` and the
taps span ``|delta| <= 2 sigma``. The half-length, the paper's ``K``, is called ``taps`` here
(``K`` is kept for the number of basis columns). The raw weights sum to
``1 + 4/pi = 2.27`` at ``taps = 2`` (about ``1.18 taps`` for many taps): applied to the
target they multiply the bootstrapped value, i.e. inflate the effective discount from
``gamma`` to ``gamma * sum_k w_k``, which exceeds 1 already at ``taps = 2`` for
``gamma > 0.44``. The filters here therefore normalise to unit DC gain by default.

For comparison the module also builds the Gaussian policy kernel of Appendix B (the
expectation over a Gaussian policy is a convolution with the policy density) and the
ideal low-pass projector ``phi^L phi^L.T``.

On a product action grid ``A = A_1 x ... x A_d`` (actions flattened row-major, as in
:func:`~fourier_sac.mdp.action_grid`) the filters act on the flattened axis:
:func:`separable_sinc_filter` is the paper's filter as the deep runner applies it
(:mod:`fourier_sac.deep.filter`; a sum over axes of a 1-D sinc filter along each, with the
taps of :func:`filter_taps`), :func:`tensor_sinc_filter` the tensor product of the 1-D
filters, and :func:`gaussian_kernel_filter` the product Gaussian kernel; their gains on
the tensor Fourier modes are :func:`separable_sinc_response`,
:func:`tensor_sinc_response` and :func:`product_gaussian_response`. Every filter is dense:
one per state, ``(S, A, A)``, holds ``8 S A^2`` bytes (1.05 GB at ``S = 2000`` and
``A = 256``, a 16 x 16 grid).
"""

from __future__ import annotations

import numpy as np

from ._validation import (
    as_float_array,
    check_action_shape,
    check_basis,
    check_filter,
    check_grid,
    check_int,
    check_std,
)
from .basis import FourierBasis
from .errors import ValidationError
from .mdp import action_grid
from .policies import gaussian_policy

__all__ = [
    "sinc_weights",
    "sinc_shifts",
    "filter_taps",
    "sinc_filter",
    "separable_sinc_filter",
    "tensor_sinc_filter",
    "gaussian_kernel_filter",
    "ideal_lowpass",
    "frequency_response",
    "response_matrix",
    "sinc_response",
    "gaussian_response",
    "separable_sinc_response",
    "tensor_sinc_response",
    "product_gaussian_response",
    "mode_angular_frequency",
]


# ------------------------------------------------------------------- sinc filter
def sinc_weights(taps: int, normalize: bool = True) -> np.ndarray:
    """The paper's weights ``w_k = sinc(k / taps)``, ``k = -taps..taps`` (eq. finitefilter).

    Parameters
    ----------
    taps : int
        The half-length, ``>= 1``; the filter has ``2 taps + 1`` taps.
    normalize : bool
        Divide by the sum so that the weights sum to 1 (unit DC gain). The raw weights
        sum to ``1 + 4/pi = 2.2732`` at ``taps = 2`` and to about ``1.18 taps`` for many taps.

    Returns
    -------
    w : (2K + 1,) ndarray
        Symmetric, nonnegative. The outermost weights ``sin(pi) / pi`` are exactly 0, so
        only ``2K - 1`` taps carry weight.

    Examples
    --------
    >>> sinc_weights(2, normalize=False)
    array([0.        , 0.63661977, 1.        , 0.63661977, 0.        ])
    >>> round(float(sinc_weights(2, normalize=False).sum()), 4)
    2.2732
    >>> float(sinc_weights(3).sum())
    1.0
    """
    taps = check_int(taps, "taps", minimum=1)
    w = np.sinc(np.arange(-taps, taps + 1) / taps)
    # sin(pi) is exactly 0; np.sinc leaves ~4e-17, which would only add noise (and a
    # spurious sign) to the end taps.
    w[[0, -1]] = 0.0
    return w / w.sum() if normalize else w


def sinc_shifts(taps: int, std) -> np.ndarray:
    """The action shifts ``delta_k = (k / taps) pi / w_cutoff = 2 std k / taps`` (eq. deltas).

    Parameters
    ----------
    taps : int
        The half-length, ``>= 1``.
    std : float or (S,) array_like
        Policy standard deviation(s), finite and > 0.

    Returns
    -------
    delta : (2K + 1,) ndarray, or (S, 2K + 1) when ``std`` is an array
        Spanning ``[-2 std, 2 std]`` in steps of ``2 std / taps``.

    Examples
    --------
    >>> sinc_shifts(2, 0.25)
    array([-0.5 , -0.25,  0.  ,  0.25,  0.5 ])
    >>> sinc_shifts(1, [0.1, 0.2])
    array([[-0.2,  0. ,  0.2],
           [-0.4,  0. ,  0.4]])
    """
    taps = check_int(taps, "taps", minimum=1)
    std = check_std(std)
    x = np.arange(-taps, taps + 1) / taps
    # pi / w_cutoff with w_cutoff = pi / (2 std) is 2 std; writing it out keeps shifts that
    # should land on grid points exactly there.
    return 2.0 * std[..., None] * x


def filter_taps(taps: int, n_dims: int, *, normalize: bool = True
                ) -> tuple[np.ndarray, np.ndarray]:
    """Unit shifts and weights of the separable sinc filter, zero-weight taps removed.

    The paper's filter on ``N_A`` action axes samples the critic at ``2 taps + 1`` shifts
    along each axis in turn (module docstring of :mod:`fourier_sac.deep.filter`). Its
    taps in units of the policy std, as the deep runner
    (:func:`fourier_sac.deep.filter.filtered_value`) applies them: the ``N_A`` centre
    taps all sample the unshifted action and are merged into one, and the end taps
    ``|k| = taps`` (weight ``sinc(1) = 0``) are dropped.

    Parameters
    ----------
    taps : int
        The half-length, ``>= 0``; ``0`` is the identity (plain SAC).
    n_dims : int
        Action dimension ``N_A >= 1``.
    normalize : bool
        Weights ``sinc(k / taps) / (N_A sum_j sinc(j / taps))``, summing to 1 (the
        default, and what the deep runner uses). ``False``: the paper's raw weights
        ``sinc(k / taps)`` on every axis (the merged centre tap has weight ``N_A``), summing
        to ``N_A (1 + 4/pi)`` at ``taps = 2``.

    Returns
    -------
    unit : (T, N_A) ndarray
        Row ``t`` is the shift of tap ``t`` in units of the policy std: ``2 k / taps`` on
        the axis ``i`` of the tap, 0 elsewhere. Row 0 is the merged centre tap, then the
        taps of axis 0 (``k = -taps + 1 .. taps - 1``, ``k != 0``), axis 1, ...
        ``T = 1 + 2 N_A (taps - 1)`` for ``taps >= 1``.
    weights : (T,) ndarray
        Nonnegative; summing to 1 when ``normalize``.

    Examples
    --------
    >>> unit, w = filter_taps(2, 1)
    >>> unit.ravel()
    array([ 0., -1.,  1.])
    >>> w.round(4)
    array([0.4399, 0.28  , 0.28  ])
    >>> unit, w = filter_taps(3, 2)
    >>> unit.shape, float(w.sum())
    ((9, 2), 1.0)
    >>> filter_taps(2, 2, normalize=False)[1].round(4)
    array([2.    , 0.6366, 0.6366, 0.6366, 0.6366])
    """
    taps = check_int(taps, "taps", minimum=0)
    n_dims = check_int(n_dims, "n_dims", minimum=1)
    if taps == 0:
        return np.zeros((1, n_dims)), np.ones(1)
    k = np.arange(-taps, taps + 1)
    # the paper's weights w_k = sinc(k / taps), normalised to sum 1 unless raw
    w = sinc_weights(taps, normalize=normalize)
    inner = k[(k != 0) & (np.abs(k) < taps)]
    w_inner = w[taps + inner]
    unit = [np.zeros(n_dims)]
    # N_A centre taps of weight w_0 / N_A each (normalised) or w_0 = 1 each (raw), merged
    weights = [w[taps] if normalize else float(n_dims)]
    for i in range(n_dims):
        for kk, wk in zip(inner, w_inner, strict=True):
            row = np.zeros(n_dims)
            row[i] = 2.0 * kk / taps
            unit.append(row)
            weights.append(wk / n_dims if normalize else wk)
    return np.array(unit), np.array(weights)


def sinc_filter(
    n_actions: int, std, taps: int, *, grid: str = "periodic", normalize: bool = True
) -> np.ndarray:
    """The paper's sinc filter as an action-axis matrix, by linear interpolation.

    Row ``a`` samples the critic at ``x_a + delta_k`` (:func:`sinc_shifts`) with weights
    ``w_k`` (:func:`sinc_weights`), each sample linearly interpolated between the two
    neighbouring grid points.

    Parameters
    ----------
    n_actions : int
        Grid size ``A >= 1``.
    std : float or (S,) array_like
        Policy standard deviation(s), finite and > 0; sets ``w_cutoff = pi / (2 std)``.
    taps : int
        The half-length, ``>= 1``.
    grid : {"periodic", "interval"}
        ``"periodic"``: shifts wrap around the circle ``[-1, 1)``, and each filter is a
        symmetric circulant matrix (diagonal in the real DFT basis). ``"interval"``: as
        in the paper, actions stay inside ``(-1, 1)`` by shifting the inverse-squashed
        action, ``x' = tanh(atanh(x_a) + delta_k)``; values beyond the outermost cell
        centres are clamped to the end points.
    normalize : bool
        Use weights summing to 1, so that ``H @ ones = ones`` (unit DC gain).

    Returns
    -------
    H : (A, A) ndarray, or (S, A, A) when ``std`` is an array
        Rows are nonnegative and sum to ``sum_k w_k``.

    Examples
    --------
    ``taps = 1`` is the identity: its only nonzero weight is the centre tap.

    >>> sinc_filter(3, 0.25, 1)
    array([[1., 0., 0.],
           [0., 1., 0.],
           [0., 0., 1.]])

    With ``2 std / taps = 2 / A`` every shift is a whole number of grid steps:

    >>> H = sinc_filter(8, 0.25, 2)
    >>> H[0].round(4)
    array([0.4399, 0.28  , 0.    , 0.    , 0.    , 0.    , 0.    , 0.28  ])
    >>> bool(np.allclose(sinc_filter(6, [0.1, 0.3], 2, grid="interval").sum(-1), 1.0))
    True
    """
    A = check_int(n_actions, "n_actions", minimum=1)
    check_grid(grid)
    w = sinc_weights(taps, normalize=normalize)
    delta = sinc_shifts(taps, std)
    per_state = delta.ndim == 2
    delta = np.atleast_2d(delta)  # (S, 2K + 1)
    if grid == "periodic":
        H = _periodic_interpolation(delta, w, A)
    else:
        H = _interval_interpolation(delta, w, A)
    return H if per_state else H[0]


def _periodic_interpolation(delta: np.ndarray, w: np.ndarray, A: int) -> np.ndarray:
    S, n_taps = delta.shape
    # Offsets in grid steps (spacing 2/A). Splitting them once, rather than per row,
    # makes every row the same kernel shifted, i.e. exactly circulant.
    c = delta * (A / 2.0)
    lo = np.floor(c)
    frac = c - lo
    lo = lo.astype(np.int64) % A
    hi = (lo + 1) % A
    rows = np.repeat(np.arange(S) * A, n_taps).reshape(S, n_taps)
    kernel = np.bincount(
        np.concatenate([(rows + lo).ravel(), (rows + hi).ravel()]),
        weights=np.concatenate([(w * (1.0 - frac)).ravel(), (w * frac).ravel()]),
        minlength=S * A,
    ).reshape(S, A)
    a = np.arange(A)
    # H[s, a, b] = kernel[s, (b - a) mod A]: the tap at offset j of row a lands on a + j.
    return kernel[:, (a[None, :] - a[:, None]) % A]


def _interval_interpolation(delta: np.ndarray, w: np.ndarray, A: int) -> np.ndarray:
    S, n_taps = delta.shape
    x = action_grid(A, "interval")
    # The paper's squashing: shift atanh(x), map back with tanh, so x' stays in (-1, 1).
    y = np.tanh(np.arctanh(x)[None, :, None] + delta[:, None, :])  # (S, A, 2K + 1)
    # Fractional index on the cell-centre grid x_a = -1 + (2a + 1) / A; clipping t holds
    # the end values constant beyond the outermost centres.
    t = np.clip((y + 1.0) * (A / 2.0) - 0.5, 0.0, A - 1.0)
    lo = np.clip(np.floor(t), 0, max(A - 2, 0)).astype(np.int64)
    frac = t - lo
    hi = np.minimum(lo + 1, A - 1)
    base = (np.arange(S)[:, None, None] * A + np.arange(A)[None, :, None]) * A
    wt = np.broadcast_to(w, t.shape)
    H = np.bincount(
        np.concatenate([(base + lo).ravel(), (base + hi).ravel()]),
        weights=np.concatenate([(wt * (1.0 - frac)).ravel(), (wt * frac).ravel()]),
        minlength=S * A * A,
    )
    return H.reshape(S, A, A)


# ------------------------------------------------------------ product action grids
def _one_axis_std(std):
    """A one-axis grid's std as :func:`sinc_filter` takes it: a scalar or ``(S,)``, with
    ``(S, 1)`` (one state per row, one axis) read as ``(S,)``."""
    if np.ndim(std) == 2 and np.shape(std)[1] == 1:
        return as_float_array(std, "std")[:, 0]
    return std


def _axis_std(std, d: int, name: str = "std") -> tuple[np.ndarray, bool]:
    """``std`` on ``d`` action axes as an ``(S, d)`` array, and whether it is per state.

    A scalar applies to every axis (``S = 1``), ``(d,)`` is one std per axis (``S = 1``),
    ``(S, d)`` one per state and axis. Every entry finite and > 0.
    """
    if np.ndim(std) == 0:
        return np.full((1, d), float(check_std(std, name))), False
    arr = as_float_array(std, name)
    if arr.ndim == 1 and arr.shape[0] == d:
        out, per_state = arr[None, :], False
    elif arr.ndim == 2 and arr.shape[1] == d and arr.shape[0] >= 1:
        out, per_state = arr, True
    else:
        raise ValidationError(
            f"{name} must be a scalar, ({d},) (one per action axis) or (S, {d}) (one per "
            f"state and axis), got shape {arr.shape}")
    bad = np.argwhere(arr <= 0)
    if bad.size:
        idx = tuple(int(i) for i in bad[0])
        raise ValidationError(
            f"{name}[{', '.join(map(str, idx))}] is {arr[idx]:.6g}, expected > 0")
    return out, per_state


def _batched_kron(factors: list[np.ndarray]) -> np.ndarray:
    """``F_1 kron ... kron F_d`` per state, for factors ``(S, A_i, A_i)``; row-major, so the
    first axis varies slowest, as in :func:`~fourier_sac.mdp.action_grid`."""
    H = factors[0]
    for F in factors[1:]:
        S, n = H.shape[0], H.shape[1] * F.shape[1]
        # (H kron F)[i n_F + k, j n_F + l] = H[i, j] F[k, l]
        H = (H[:, :, None, :, None] * F[:, None, :, None, :]).reshape(S, n, n)
    return H


def _add_on_axis(H: np.ndarray, M: np.ndarray, shape: tuple[int, ...], axis: int) -> None:
    """``H[s] += I kron ... kron M[s] kron ... kron I`` (``M`` on ``axis``), in place: the
    sum is written into the block diagonal of ``H`` through a view, with no ``(S, A, A)``
    temporary."""
    S = H.shape[0]
    p, n, q = int(np.prod(shape[:axis])), shape[axis], int(np.prod(shape[axis + 1 :]))
    # H[s, (i, a, k), (j, b, l)] with i = j and k = l: the entries I_p kron M kron I_q fills
    block = np.einsum("siakibk->siakb", H.reshape(S, p, n, q, p, n, q))
    block += M[:, None, :, None, :]


def separable_sinc_filter(action_shape, std, taps: int, *, grid: str = "periodic",
                          normalize: bool = True) -> np.ndarray:
    """The paper's sinc filter on a product action grid, as the deep runner applies it.

    The separable filter of :mod:`fourier_sac.deep.filter`: the critic is sampled along
    each action axis in turn, with the taps and weights of :func:`filter_taps`
    (``taps`` shifts ``2 std_i k / taps`` on axis ``i``, the ``d`` centre taps merged).
    As a matrix on the flattened (row-major) grid it is

        H = (1/d) sum_i I kron ... kron H_i kron ... kron I,
        H_i = sinc_filter(A_i, std_i, taps, grid=grid),

    a mean of one 1-D :func:`sinc_filter` per axis (``normalize=False``: the plain sum of
    the raw 1-D filters, the paper's formula with its raw weights). On a periodic grid it
    is diagonal in the tensor-product DFT basis with gain
    :func:`separable_sinc_response`; each row samples only the ``1 + 2 d (taps - 1)``
    neighbours on the axis lines through its action.

    Parameters
    ----------
    action_shape : int or tuple of int
        The axis sizes ``(A_1, ..., A_d)``, ``A = A_1 ... A_d``.
    std : float, (d,) or (S, d) array_like
        The policy std, finite and > 0: one for every axis, one per axis, or one per
        state and axis. On a one-axis grid it is read as by :func:`sinc_filter` (a
        scalar or ``(S,)`` per state; ``(S, 1)`` too).
    taps : int
        The half-length, ``>= 1``.
    grid : {"periodic", "interval"}
        Every axis' geometry, as in :func:`sinc_filter` (wrap-around shifts, or shifts of
        ``atanh(x_i)`` mapped back with ``tanh``).
    normalize : bool
        Unit DC gain (``H @ ones = ones``), the default.

    Returns
    -------
    H : (A, A) ndarray, or (S, A, A) for a per-state std
        Nonnegative. For ``d = 1`` exactly :func:`sinc_filter`.

    Notes
    -----
    A per-state filter holds ``8 S A^2`` bytes: 1.05 GB at ``S = 2000`` states on a
    ``16 x 16`` grid (``A = 256``). It is built with whole-array operations (a loop over
    the ``d`` axes only) in one output array, adding each axis' ``(S, A_i, A_i)``
    filter into its block diagonal in place.

    Examples
    --------
    >>> H = separable_sinc_filter((8, 4), [0.25, 0.5], 2)
    >>> H.shape, bool(np.allclose(H.sum(axis=1), 1.0))
    ((32, 32), True)
    >>> H1, H2 = sinc_filter(8, 0.25, 2), sinc_filter(4, 0.5, 2)
    >>> bool(np.allclose(H, (np.kron(H1, np.eye(4)) + np.kron(np.eye(8), H2)) / 2))
    True
    >>> separable_sinc_filter((6, 6, 6), np.full((5, 3), 0.2), 3).shape
    (5, 216, 216)
    >>> bool((separable_sinc_filter(8, 0.25, 2) == H1).all())
    True
    """
    shape = check_action_shape(action_shape)
    d = len(shape)
    if d == 1:
        return sinc_filter(shape[0], _one_axis_std(std), taps, grid=grid, normalize=normalize)
    check_grid(grid)
    taps = check_int(taps, "taps", minimum=1)
    std, per_state = _axis_std(std, d)
    unit, weights = filter_taps(taps, d, normalize=normalize)
    S, A = std.shape[0], int(np.prod(shape))
    H = np.zeros((S, A, A))
    np.einsum("saa->sa", H)[...] = weights[0]  # the merged centre taps
    interpolate = _periodic_interpolation if grid == "periodic" else _interval_interpolation
    for i, n in enumerate(shape):
        on_axis = unit[:, i] != 0
        if on_axis.any():
            # the taps of axis i, at shifts std_i * 2k / taps (filter_taps' units)
            M = interpolate(std[:, i, None] * unit[on_axis, i], weights[on_axis], n)
            _add_on_axis(H, M, shape, i)
    return H if per_state else H[0]


def tensor_sinc_filter(action_shape, std, taps: int, *, grid: str = "periodic",
                       normalize: bool = True) -> np.ndarray:
    """The tensor-product sinc filter on a product action grid: the Kronecker product of the
    per-axis 1-D sinc filters.

    ``H_i = sinc_filter(A_i, std_i, taps, grid=grid, normalize=normalize)``: the 1-D sinc
    filter along every axis at once, sampling the critic on the full
    ``(2 taps - 1)^d`` tap lattice around each action (the deep runner's filter is
    :func:`separable_sinc_filter` instead). On a periodic grid its gain on a tensor
    DFT mode is the product of the 1-D gains, :func:`tensor_sinc_response`.

    Parameters
    ----------
    action_shape : int or tuple of int
        ``(A_1, ..., A_d)``.
    std : float, (d,) or (S, d) array_like
        As in :func:`separable_sinc_filter`.
    taps : int
        The half-length, ``>= 1``.
    grid : {"periodic", "interval"}
    normalize : bool
        Unit DC gain (the default); the raw filter's rows sum to ``(sum_k w_k)^d``.

    Returns
    -------
    H : (A, A) ndarray, or (S, A, A) for a per-state std
        Nonnegative. For ``d = 1`` exactly :func:`sinc_filter`. Memory as in
        :func:`separable_sinc_filter` (the last Kronecker step allocates the output).

    Examples
    --------
    >>> H = tensor_sinc_filter((8, 4), [0.25, 0.5], 2)
    >>> bool(np.allclose(H, np.kron(sinc_filter(8, 0.25, 2), sinc_filter(4, 0.5, 2))))
    True
    """
    shape = check_action_shape(action_shape)
    if len(shape) == 1:
        return sinc_filter(shape[0], _one_axis_std(std), taps, grid=grid, normalize=normalize)
    check_grid(grid)
    taps = check_int(taps, "taps", minimum=1)
    std, per_state = _axis_std(std, len(shape))
    H = _batched_kron([sinc_filter(n, std[:, i], taps, grid=grid, normalize=normalize)
                       for i, n in enumerate(shape)])
    return H if per_state else H[0]


# ---------------------------------------------------------- other reference filters
def gaussian_kernel_filter(n_actions, std, *, grid: str = "periodic") -> np.ndarray:
    """The Gaussian policy kernel of Appendix B as an action-axis matrix.

    Row ``a`` is the discretised Gaussian :func:`~fourier_sac.policies.gaussian_policy`
    centred at ``x_a``, so ``(H q)[a] = E_{a' ~ N(x_a, std)}[q(a')]``: the expected
    critic under a Gaussian policy with mean ``x_a`` (eq. becomesconv, ignoring tanh).
    On a product grid the Gaussian has independent axes, so ``H`` is the Kronecker
    product ``G_1 kron ... kron G_d`` of the 1-D kernels ``G_i`` of width ``std_i``, its
    row ``a`` the product :func:`~fourier_sac.policies.gaussian_policy` with mean
    ``x_a``, and its gain on a tensor mode :func:`product_gaussian_response`.

    Parameters
    ----------
    n_actions : int or tuple of int
        Grid size ``A >= 1``, or the axis sizes ``(A_1, ..., A_d)``.
    std : float or (S,) array_like; on a product grid float, (d,) or (S, d)
        Finite and > 0 (on a product grid: one for every axis, one per axis, or one per
        state and axis, as in :func:`separable_sinc_filter`).
    grid : {"periodic", "interval"}
        ``"periodic"``: wrapped distance, so ``H`` is a symmetric circulant. Its response
        on DFT mode ``k`` approaches ``exp(-(pi k std)^2 / 2)`` on fine grids as long as
        the Gaussian's mass beyond distance 1 is negligible (std up to about 0.3).
        ``"interval"``: the Gaussian truncated to the grid and renormalised.

    Returns
    -------
    H : (A, A) ndarray, or (S, A, A) when ``std`` is an array
        Row-stochastic.

    Examples
    --------
    >>> H = gaussian_kernel_filter(64, 0.1)
    >>> bool(np.allclose(H.sum(axis=1), 1.0)), bool(np.allclose(H, H.T))
    (True, True)
    >>> b = FourierBasis(64, cutoff=2, max_frequency=2)
    >>> frequency_response(H, b).round(4)
    array([1.    , 0.9519, 0.9519, 0.8209, 0.8209])
    >>> gaussian_response(mode_angular_frequency(b), 0.1).round(4)
    array([1.    , 0.9519, 0.9519, 0.8209, 0.8209])

    On a ``16 x 8`` grid, one std per axis:

    >>> G = gaussian_kernel_filter((16, 8), [0.1, 0.2])
    >>> G.shape, bool(np.allclose(G, np.kron(gaussian_kernel_filter(16, 0.1),
    ...                                      gaussian_kernel_filter(8, 0.2))))
    ((128, 128), True)
    """
    if isinstance(n_actions, (tuple, list)):
        shape = check_action_shape(n_actions, "n_actions")
        if len(shape) > 1:
            check_grid(grid)
            std, per_state = _axis_std(std, len(shape))
            H = _batched_kron([gaussian_kernel_filter(n, std[:, i], grid=grid)
                               for i, n in enumerate(shape)])
            return H if per_state else H[0]
        n_actions, std = shape[0], _one_axis_std(std)
    A = check_int(n_actions, "n_actions", minimum=1)
    check_grid(grid)
    std = check_std(std)
    per_state = std.ndim == 1
    std = np.atleast_1d(std)
    x = action_grid(A, grid)
    # One Gaussian per (state, centre): flatten them into the (S*A,) batch that
    # gaussian_policy already handles in one vectorised call.
    rows = gaussian_policy(np.tile(x, std.size), np.repeat(std, A), A, grid)
    H = rows.reshape(std.size, A, A)
    return H if per_state else H[0]


def ideal_lowpass(basis: FourierBasis) -> np.ndarray:
    """The ideal low-pass filter ``phi^L phi^L.T``, the orthogonal projector on the low band.

    Any basis: one axis, or a product grid with any band norm (``"max"``, ``"l1"``,
    ``"l2"``); the projector keeps exactly the low columns, i.e. the tensor modes whose
    frequency vector lies in the low band of that norm.

    Parameters
    ----------
    basis : FourierBasis

    Returns
    -------
    (A, A) ndarray
        Symmetric and idempotent; keeps low columns, kills high columns.

    Examples
    --------
    >>> b = FourierBasis(8, cutoff=1, max_frequency=4)
    >>> P = ideal_lowpass(b)
    >>> bool(np.allclose(P @ P, P)), bool(np.allclose(P @ b.high, 0.0))
    (True, True)
    >>> round(float(np.trace(P)), 12)
    3.0
    >>> b2 = FourierBasis((8, 8), cutoff=1, max_frequency=2, band="l1")
    >>> round(float(np.trace(ideal_lowpass(b2))), 12)  # (0,0), (0,1) x 2, (1,0) x 2
    5.0
    """
    return check_basis(basis).lowpass()


# ------------------------------------------------------------- frequency responses
def response_matrix(H, basis: FourierBasis) -> np.ndarray:
    """``phi.T H phi``: the filter in basis coordinates.

    The diagonal is the gain on each mode; off-diagonal entries are leakage from one
    mode into another (zero for a symmetric circulant ``H`` on a DFT basis).

    Any basis, a product-grid one included (``A = A_1 ... A_d``, the filter on the
    flattened grid).

    Parameters
    ----------
    H : (A, A) or (S, A, A) array_like
    basis : FourierBasis
        With ``basis.n_actions == A``.

    Returns
    -------
    (K, K) ndarray, or (S, K, K) for per-state filters

    Examples
    --------
    >>> b = FourierBasis(16, cutoff=1, max_frequency=3)
    >>> R = response_matrix(sinc_filter(16, 0.25, 2), b)
    >>> bool(np.allclose(R, np.diag(np.diag(R))))
    True
    """
    basis = check_basis(basis)
    H = check_filter(H, basis.n_actions)
    phi = basis.matrix
    return phi.T @ (H @ phi)


def frequency_response(H, basis: FourierBasis) -> np.ndarray:
    """Gain of ``H`` on each basis mode, ``diag(phi.T H phi)``.

    For a filter that is diagonal in the basis (``H phi = phi diag(h)``) this is ``h``;
    otherwise see :func:`response_matrix` for the leakage it leaves out. Any basis, a
    product-grid one included: there ``h`` is the gain on each tensor mode, to compare
    with :func:`separable_sinc_response` etc. at :func:`mode_angular_frequency`.

    Parameters
    ----------
    H : (A, A) or (S, A, A) array_like
    basis : FourierBasis
        With ``basis.n_actions == A``.

    Returns
    -------
    h : (K,) ndarray, or (S, K) for per-state filters

    Examples
    --------
    Shifts on grid points make the grid response equal the closed form:

    >>> b = FourierBasis(16, cutoff=1, max_frequency=3)
    >>> h = frequency_response(sinc_filter(16, 0.25, 2), b)
    >>> bool(np.allclose(h, sinc_response(mode_angular_frequency(b), 2, 0.25)))
    True
    >>> h.round(4)
    array([1.    , 0.836 , 0.836 , 0.4399, 0.4399, 0.0439, 0.0439])
    >>> b2 = FourierBasis((16, 8), cutoff=1, max_frequency=2)
    >>> h2 = frequency_response(separable_sinc_filter((16, 8), [0.25, 0.5], 2), b2)
    >>> bool(np.allclose(h2, separable_sinc_response(mode_angular_frequency(b2), 2,
    ...                                              [0.25, 0.5])))
    True
    """
    basis = check_basis(basis)
    H = check_filter(H, basis.n_actions)
    phi = basis.matrix
    # diag(phi.T (H phi)) without forming the K x K products.
    return np.einsum("ak,...ak->...k", phi, H @ phi)


def _freq_and_std(omega, std):
    omega = as_float_array(omega, "omega")
    std = check_std(std)
    # An (S,) std puts the state axis first, ahead of omega's own axes.
    std = std.reshape(std.shape + (1,) * omega.ndim)
    return omega, std


def sinc_response(omega, taps: int, std, normalize: bool = True) -> np.ndarray:
    """Continuous frequency response of the sinc filter, ``sum_k w_k cos(omega delta_k)``.

    The filter is symmetric (``w_{-k} = w_k``, ``delta_{-k} = -delta_k``), so its response
    to ``exp(i omega a)`` is real. Its cutoff sits near ``w_cutoff = pi / (2 std)``: for
    many taps the normalised response at ``w_cutoff`` tends to
    ``Si(2 pi) / (2 Si(pi)) = 0.383``.

    Parameters
    ----------
    omega : array_like
        Angular frequencies, rad per action unit.
    taps : int
        The half-length, ``>= 1``.
    std : float or (S,) array_like
        Finite and > 0.
    normalize : bool
        Unit DC gain, as in :func:`sinc_weights`.

    Returns
    -------
    ndarray
        ``omega.shape``, or ``(S,) + omega.shape`` when ``std`` is an array.

    Examples
    --------
    At ``w_cutoff = pi / (2 std)`` every raw tap but the centre one has ``cos = 0``:

    >>> sinc_response([0.0, np.pi / 0.5], 2, 0.25, normalize=False).round(4)
    array([2.2732, 1.    ])
    >>> sinc_response(0.0, 4, [0.1, 0.5]).round(12)
    array([1., 1.])
    """
    omega, std = _freq_and_std(omega, std)
    taps = check_int(taps, "taps", minimum=1)
    w = sinc_weights(taps, normalize=normalize)
    x = np.arange(-taps, taps + 1) / taps
    delta = 2.0 * std[..., None] * x  # as in sinc_shifts, broadcast against omega
    return np.cos(omega[..., None] * delta) @ w


def gaussian_response(omega, std) -> np.ndarray:
    """Fourier transform of the Gaussian policy density, ``exp(-omega^2 std^2 / 2)``.

    Parameters
    ----------
    omega : array_like
        Angular frequencies, rad per action unit.
    std : float or (S,) array_like
        Finite and > 0.

    Returns
    -------
    ndarray
        ``omega.shape``, or ``(S,) + omega.shape`` when ``std`` is an array.

    Examples
    --------
    At the paper's cutoff ``pi / (2 std)`` the Gaussian still passes ``exp(-pi^2 / 8)``:

    >>> round(float(gaussian_response(np.pi / 0.2, 0.1)), 4)
    0.2912
    """
    omega, std = _freq_and_std(omega, std)
    return np.exp(-0.5 * (omega * std) ** 2)


def _axis_freq(omega, std):
    """``omega`` ``(..., d)`` (last axis: the action axes) and ``std`` as ``(S, d)``."""
    omega = as_float_array(omega, "omega")
    if omega.ndim == 0:
        raise ValidationError("omega must be (..., d), one angular frequency per action axis "
                              "on its last axis, got a scalar")
    if omega.ndim == 1 and np.ndim(std) == 0:
        # a one-axis grid's (K,) frequencies (mode_angular_frequency of a 1-D basis) with
        # one std: K frequencies on one axis, as sinc_response reads them
        omega = omega[:, None]
    std, per_state = _axis_std(std, omega.shape[-1])
    return omega, std, per_state


def separable_sinc_response(omega, taps: int, std, normalize: bool = True) -> np.ndarray:
    """Frequency response of :func:`separable_sinc_filter`: the mean over axes of the 1-D
    :func:`sinc_response`.

    ``(1/d) sum_i sinc_response(omega_i, taps, std_i)`` on the mode
    ``exp(i omega . x)``; ``normalize=False`` gives the plain sum of the raw 1-D responses.

    Parameters
    ----------
    omega : (..., d) array_like
        Angular frequency vectors, the action axes last (e.g.
        :func:`mode_angular_frequency` of a product-grid basis, ``(K, d)``).
    taps : int
        The half-length, ``>= 1``.
    std : float, (d,) or (S, d) array_like
        Finite and > 0; per axis, or per state and axis.
    normalize : bool
        Unit DC gain.

    Returns
    -------
    ndarray
        ``omega.shape[:-1]``, or ``(S,) + omega.shape[:-1]`` for an ``(S, d)`` std.

    Examples
    --------
    The cutoff ``pi / (2 std_0)`` on axis 0 alone, then on both axes:

    >>> w = np.pi / 0.5
    >>> separable_sinc_response([[0.0, 0.0], [w, 0.0], [w, w]], 2, 0.25).round(4)
    array([1.    , 0.72  , 0.4399])
    """
    omega, std, per_state = _axis_freq(omega, std)
    d = omega.shape[-1]
    r = sum(sinc_response(omega[..., i], taps, std[:, i], normalize) for i in range(d))
    if normalize:
        r = r / d
    return r if per_state else r[0]


def tensor_sinc_response(omega, taps: int, std, normalize: bool = True) -> np.ndarray:
    """Frequency response of :func:`tensor_sinc_filter`: the product over axes of the 1-D
    :func:`sinc_response`.

    Parameters and returns as in :func:`separable_sinc_response`.

    Examples
    --------
    >>> w = np.pi / 0.5
    >>> tensor_sinc_response([[0.0, 0.0], [w, 0.0], [w, w]], 2, 0.25).round(4)
    array([1.    , 0.4399, 0.1935])
    """
    omega, std, per_state = _axis_freq(omega, std)
    r = 1.0
    for i in range(omega.shape[-1]):
        r = r * sinc_response(omega[..., i], taps, std[:, i], normalize)
    return r if per_state else r[0]


def product_gaussian_response(omega, std) -> np.ndarray:
    """Fourier transform of the product Gaussian density,
    ``prod_i exp(-omega_i^2 std_i^2 / 2)``.

    The response of the product-grid :func:`gaussian_kernel_filter` (independent axes).
    It is a function of its own rather than a mode of :func:`gaussian_response`, whose
    ``(S,)`` std is per state: there a ``(K, d)`` omega with a ``(d,)`` std would be read
    as ``d`` states.

    Parameters
    ----------
    omega : (..., d) array_like
        Angular frequency vectors, the action axes last.
    std : float, (d,) or (S, d) array_like
        Finite and > 0; per axis, or per state and axis.

    Returns
    -------
    ndarray
        ``omega.shape[:-1]``, or ``(S,) + omega.shape[:-1]`` for an ``(S, d)`` std.

    Examples
    --------
    At the paper's cutoff ``pi / (2 std_i)`` on one axis, then on both, each axis passes
    ``exp(-pi^2 / 8)``:

    >>> product_gaussian_response([[np.pi / 0.2, 0.0], [np.pi / 0.2, np.pi]], [0.1, 0.5])
    array([0.29121293, 0.08480497])
    """
    omega, std, per_state = _axis_freq(omega, std)
    s = std.reshape((std.shape[0],) + (1,) * (omega.ndim - 1) + (omega.shape[-1],))
    r = np.exp(-0.5 * ((omega * s) ** 2).sum(axis=-1))
    return r if per_state else r[0]


def mode_angular_frequency(basis: FourierBasis) -> np.ndarray:
    """Angular frequency of each basis column: ``pi k`` (DFT) or ``pi k / 2`` (DCT).

    DFT mode ``k`` is ``cos/sin(pi k (x + 1))``, DCT mode ``k`` is ``cos(pi k (x + 1) / 2)``,
    so these are the ``omega`` at which to compare a grid response with
    :func:`sinc_response` or :func:`gaussian_response`. On a product grid each column is a
    product of such modes, one per axis, and its frequency vector ``(pi k_1, ..., pi k_d)``
    is what :func:`separable_sinc_response`, :func:`tensor_sinc_response` and
    :func:`product_gaussian_response` take.

    Parameters
    ----------
    basis : FourierBasis

    Returns
    -------
    (K,) ndarray, or (K, d) for a basis on a product grid

    Examples
    --------
    >>> mode_angular_frequency(FourierBasis(8, 1, 2, "dft")) / np.pi
    array([0., 1., 1., 2., 2.])
    >>> mode_angular_frequency(FourierBasis(8, 1, 2, "dct")) / np.pi
    array([0. , 0.5, 1. ])
    >>> (mode_angular_frequency(FourierBasis((8, 4), 1, 1, "dft")) / np.pi)[:3]
    array([[0., 0.],
           [0., 1.],
           [0., 1.]])
    """
    basis = check_basis(basis)
    unit = np.pi if basis.kind == "dft" else np.pi / 2.0
    return unit * basis.frequencies.astype(float)
