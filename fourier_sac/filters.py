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
"""

from __future__ import annotations

import numpy as np

from ._validation import as_float_array, check_basis, check_filter, check_grid, check_int, check_std
from .basis import FourierBasis
from .mdp import action_grid
from .policies import gaussian_policy

__all__ = [
    "sinc_weights",
    "sinc_shifts",
    "filter_taps",
    "sinc_filter",
    "gaussian_kernel_filter",
    "ideal_lowpass",
    "frequency_response",
    "response_matrix",
    "sinc_response",
    "gaussian_response",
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


# ---------------------------------------------------------- other reference filters
def gaussian_kernel_filter(n_actions: int, std, *, grid: str = "periodic") -> np.ndarray:
    """The Gaussian policy kernel of Appendix B as an action-axis matrix.

    Row ``a`` is the discretised Gaussian :func:`~fourier_sac.policies.gaussian_policy`
    centred at ``x_a``, so ``(H q)[a] = E_{a' ~ N(x_a, std)}[q(a')]``: the expected
    critic under a Gaussian policy with mean ``x_a`` (eq. becomesconv, ignoring tanh).

    Parameters
    ----------
    n_actions : int
        Grid size ``A >= 1``.
    std : float or (S,) array_like
        Finite and > 0.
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
    """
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
    """
    return check_basis(basis).lowpass()


# ------------------------------------------------------------- frequency responses
def response_matrix(H, basis: FourierBasis) -> np.ndarray:
    """``phi.T H phi``: the filter in basis coordinates.

    The diagonal is the gain on each mode; off-diagonal entries are leakage from one
    mode into another (zero for a symmetric circulant ``H`` on a DFT basis).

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
    otherwise see :func:`response_matrix` for the leakage it leaves out.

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


def mode_angular_frequency(basis: FourierBasis) -> np.ndarray:
    """Angular frequency of each basis column: ``pi k`` (DFT) or ``pi k / 2`` (DCT).

    DFT mode ``k`` is ``cos/sin(pi k (x + 1))``, DCT mode ``k`` is ``cos(pi k (x + 1) / 2)``,
    so these are the ``omega`` at which to compare a grid response with
    :func:`sinc_response` or :func:`gaussian_response`.

    Parameters
    ----------
    basis : FourierBasis

    Returns
    -------
    (K,) ndarray

    Examples
    --------
    >>> mode_angular_frequency(FourierBasis(8, 1, 2, "dft")) / np.pi
    array([0., 1., 1., 2., 2.])
    >>> mode_angular_frequency(FourierBasis(8, 1, 2, "dct")) / np.pi
    array([0. , 0.5, 1. ])
    """
    basis = check_basis(basis)
    unit = np.pi if basis.kind == "dft" else np.pi / 2.0
    return unit * basis.frequencies.astype(float)
