"""Tests for fourier_sac.filters: the paper's sinc filter and its reference filters."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import ndtr, sici

from fourier_sac.basis import FourierBasis, angular_cutoff
from fourier_sac.errors import ValidationError
from fourier_sac.filters import (
    filter_taps,
    frequency_response,
    gaussian_kernel_filter,
    gaussian_response,
    ideal_lowpass,
    mode_angular_frequency,
    product_gaussian_response,
    response_matrix,
    separable_sinc_filter,
    separable_sinc_response,
    sinc_filter,
    sinc_response,
    sinc_shifts,
    sinc_weights,
    tensor_sinc_filter,
    tensor_sinc_response,
)
from fourier_sac.mdp import action_grid
from fourier_sac.policies import gaussian_policy

# Filters are built from O(K) additions of terms of size <= 1, so a few hundred ulps
# bounds the rounding of every entry and of every product with an orthonormal basis.
EPS = 1e-12

fast = settings(max_examples=40, deadline=None)
sizes = st.integers(min_value=2, max_value=40)
taps = st.integers(min_value=1, max_value=6)
stds = st.floats(min_value=1e-3, max_value=2.0)
grids = st.sampled_from(["periodic", "interval"])


def complete_dft(A: int) -> FourierBasis:
    return FourierBasis(A, cutoff=0, max_frequency=A // 2, kind="dft")


# ------------------------------------------------------------------------ weights
def test_raw_weights_sum_to_2_27_at_two_taps():
    # sinc(1/2) = 2/pi and sinc(1) = 0, so the sum is exactly 1 + 4/pi.
    w = sinc_weights(2, normalize=False)
    assert w.sum() == pytest.approx(1.0 + 4.0 / np.pi, abs=1e-15)
    assert round(w.sum(), 4) == 2.2732


def test_raw_weight_sum_grows_like_1_18_taps():
    # sum_k sinc(k/K) / K is the trapezoid rule for int_{-1}^{1} sinc = 2 Si(pi) / pi
    # (the end values vanish), with error <= 2 max|sinc''| / (12 K^2) = pi^2 / (18 K^2).
    K = 200
    ratio = sinc_weights(K, normalize=False).sum() / K
    limit = 2.0 * sici(np.pi)[0] / np.pi
    assert limit == pytest.approx(1.1790, abs=1e-4)
    assert abs(ratio - limit) <= np.pi**2 / (18 * K**2)


@fast
@given(K=st.integers(min_value=1, max_value=50))
def test_weights_are_symmetric_nonnegative_with_zero_end_taps(K):
    raw = sinc_weights(K, normalize=False)
    w = sinc_weights(K)
    assert raw.shape == w.shape == (2 * K + 1,)
    np.testing.assert_array_equal(raw, raw[::-1])
    assert raw[0] == raw[-1] == 0.0  # sin(pi) / pi, exactly
    assert (raw >= 0).all() and raw[K] == 1.0 == raw.max()
    assert w.sum() == pytest.approx(1.0, abs=EPS)
    np.testing.assert_allclose(w, raw / raw.sum(), rtol=0, atol=EPS)


@fast
@given(K=taps, std=stds)
def test_shifts_span_two_std_in_equal_steps(K, std):
    d = sinc_shifts(K, std)
    assert d.shape == (2 * K + 1,)
    assert d[0] == pytest.approx(-2 * std) and d[-1] == pytest.approx(2 * std)
    np.testing.assert_allclose(np.diff(d), 2 * std / K, rtol=1e-12)
    # delta_k = x_k pi / w_cutoff (eq. deltas) with the package's w_cutoff.
    x = np.arange(-K, K + 1) / K
    np.testing.assert_allclose(d, x * np.pi / angular_cutoff(std), rtol=1e-14, atol=0)


def test_shifts_stack_per_state():
    s = np.array([0.1, 0.4, 1.3])
    d = sinc_shifts(3, s)
    assert d.shape == (3, 7)
    for i in range(3):
        np.testing.assert_array_equal(d[i], sinc_shifts(3, s[i]))


# ------------------------------------------------------------------ sinc filter
@fast
@given(A=sizes, K=taps, std=stds, grid=grids)
def test_normalized_filter_has_unit_dc_gain(A, K, std, grid):
    H = sinc_filter(A, std, K, grid=grid)
    np.testing.assert_allclose(H @ np.ones(A), 1.0, rtol=0, atol=EPS)
    # Unnormalised rows sum to the raw weight sum: every tap's interpolation weights
    # sum to 1, on either grid.
    raw = sinc_filter(A, std, K, grid=grid, normalize=False)
    np.testing.assert_allclose(raw.sum(1), sinc_weights(K, False).sum(), rtol=0, atol=EPS)


def test_single_tap_filter_is_the_identity():
    # K = 1: the only nonzero weight is the centre tap (sinc(+-1) = 0).
    for grid in ("periodic", "interval"):
        np.testing.assert_allclose(sinc_filter(9, 0.37, 1, grid=grid), np.eye(9), atol=EPS)


@fast
@given(A=st.integers(min_value=2, max_value=48), K=taps, m=st.integers(1, 4))
def test_periodic_grid_shifts_give_exact_per_mode_taper(A, K, m):
    # std = m K / A makes delta_k = m k (2 / A), a whole number of grid steps, so H is
    # exactly sum_k w_k (shift by m k) and acts on mode exp(i w x) as sum_k w_k cos(w delta_k).
    std = m * K / A
    H = sinc_filter(A, std, K)
    w = sinc_weights(K)
    shifts = range(-K, K + 1)
    shifted = sum(wk * np.roll(np.eye(A), m * k, axis=1) for k, wk in zip(shifts, w, strict=True))
    np.testing.assert_allclose(H, shifted, rtol=0, atol=EPS)
    b = complete_dft(A)
    phi = b.matrix
    h = frequency_response(H, b)
    np.testing.assert_allclose(H @ phi, phi * h, rtol=0, atol=EPS)
    np.testing.assert_allclose(h, sinc_response(mode_angular_frequency(b), K, std), atol=EPS)


@fast
@given(A=sizes, K=taps, std=stds)
def test_periodic_filter_is_symmetric_circulant(A, K, std):
    H = sinc_filter(A, std, K)
    a = np.arange(A)
    np.testing.assert_array_equal(H, H[0][(a[None, :] - a[:, None]) % A])
    # Shifts +-delta_k split into mirrored interpolation weights, up to rounding.
    np.testing.assert_allclose(H, H.T, rtol=0, atol=EPS)
    # Hence a per-mode taper on the real DFT basis even off the grid (paper_appendix.md,
    # section 8, "The filter").
    b = complete_dft(A)
    R = response_matrix(H, b)
    np.testing.assert_allclose(R, np.diag(np.diag(R)), rtol=0, atol=EPS)
    np.testing.assert_allclose(H @ b.matrix, b.matrix * frequency_response(H, b), atol=EPS)


@fast
@given(A=st.integers(min_value=64, max_value=512), K=taps, std=st.floats(0.01, 1.0))
def test_periodic_grid_response_converges_to_closed_form(A, K, std):
    # Linear interpolation of cos(w x + p) errs by <= (w h)^2 / 8 per sample (h = 2 / A);
    # with unit weights and DFT columns of entries <= sqrt(2 / A) the gain errs by
    # <= A (2 / A) (w h)^2 / 8 = (w h)^2 / 4.
    b = FourierBasis(A, cutoff=0, max_frequency=4)
    omega = mode_angular_frequency(b)
    err = np.abs(frequency_response(sinc_filter(A, std, K), b) - sinc_response(omega, K, std))
    assert (err <= (omega * 2.0 / A) ** 2 / 4 + EPS).all()


@fast
@given(A=sizes, K=taps, std=stds, normalize=st.booleans())
def test_interval_rows_are_nonnegative_combinations(A, K, std, normalize):
    H = sinc_filter(A, std, K, grid="interval", normalize=normalize)
    # Weights are >= 0 (the end taps exactly 0) and interpolation coefficients lie in
    # [0, 1], so every entry is >= 0 and, normalised, every row is a convex combination.
    assert (H >= 0).all()
    np.testing.assert_allclose(H.sum(1), sinc_weights(K, normalize).sum(), atol=EPS)
    c = 3.7
    np.testing.assert_allclose(H @ np.full(A, c), c * H.sum(1), rtol=1e-14)


def test_interval_filter_keeps_the_constant_mode_unmixed():
    # H 1 = 1 means column 0 of phi^T H phi is e_0 on the DCT basis: no DC leaks into
    # other modes; the tanh warp does mix the other modes (leakage off the diagonal).
    A = 32
    b = FourierBasis(A, cutoff=2, max_frequency=A - 1, kind="dct")
    R = response_matrix(sinc_filter(A, 0.2, 3, grid="interval"), b)
    np.testing.assert_allclose(R[:, 0], np.eye(A)[0], atol=EPS)
    assert np.abs(R - np.diag(np.diag(R))).max() > 1e-3


def test_interval_filter_tends_to_identity_as_std_vanishes():
    # |d tanh(atanh x + delta) / d delta| <= 1, so every sample moves by <= 2 std, i.e.
    # <= std A grid steps, and each row differs from the identity by <= 2 std A in l1.
    A, std = 40, 1e-9
    H = sinc_filter(A, std, 4, grid="interval")
    assert np.abs(H - np.eye(A)).sum(1).max() <= 2 * std * A


def test_interval_samples_clamp_beyond_outer_centres():
    # With a huge std the outer taps land at tanh(+-inf) = +-1, beyond the outermost
    # cell centres, where the critic is held at its end values.
    A, K = 6, 2
    H = sinc_filter(A, 1e3, K, grid="interval", normalize=False)
    w = sinc_weights(K, normalize=False)
    assert H[0, 0] == pytest.approx(w[:K].sum() + w[K], abs=EPS)
    assert H[0, -1] == pytest.approx(w[K + 1 :].sum(), abs=EPS)


@pytest.mark.parametrize("grid", ["periodic", "interval"])
def test_per_state_std_stacks_scalar_filters(grid):
    s = np.array([0.05, 0.3, 0.3, 1.7])
    H = sinc_filter(12, s, 3, grid=grid)
    G = gaussian_kernel_filter(12, s, grid=grid)
    assert H.shape == G.shape == (4, 12, 12)
    for i in range(4):
        np.testing.assert_allclose(H[i], sinc_filter(12, s[i], 3, grid=grid), atol=1e-15)
        np.testing.assert_allclose(G[i], gaussian_kernel_filter(12, s[i], grid=grid), atol=1e-15)
    b = FourierBasis(12, 1, 6 if grid == "periodic" else 11, "dft" if grid == "periodic" else "dct")
    h = frequency_response(H, b)
    assert h.shape == (4, b.n_columns)
    np.testing.assert_allclose(h[2], frequency_response(H[2], b), atol=1e-15)
    np.testing.assert_allclose(response_matrix(H, b)[1], response_matrix(H[1], b), atol=1e-15)


# ------------------------------------------------------------- gaussian kernel
@fast
@given(A=sizes, std=stds, grid=grids)
def test_gaussian_kernel_rows_are_probability_vectors(A, std, grid):
    H = gaussian_kernel_filter(A, std, grid=grid)
    assert (H >= 0).all()
    np.testing.assert_allclose(H.sum(1), 1.0, rtol=0, atol=EPS)


def test_gaussian_kernel_rows_are_policies_centred_on_grid_points():
    A, std = 10, 0.2
    x = action_grid(A, "interval")
    H = gaussian_kernel_filter(A, std, grid="interval")
    w = np.exp(-((x - x[3]) ** 2) / (2 * std**2))
    np.testing.assert_allclose(H[3], w / w.sum(), rtol=1e-13)


@fast
@given(A=st.integers(min_value=32, max_value=512), std=st.floats(0.02, 0.3))
def test_periodic_gaussian_response_matches_fourier_transform(A, std):
    # The kernel is a Gaussian cut to |d| <= 1 and renormalised on the grid. Cutting off
    # tail mass t = 2 Phi(-1/std) (plus a boundary sample h g(1)) moves each gain by at most
    # twice that; the grid sum aliases the mode by ~ exp(-(pi A std)^2 / 8) (Poisson).
    h = 2.0 / A
    g1 = np.exp(-0.5 / std**2) / (std * np.sqrt(2 * np.pi))
    bound = 2 * (2 * ndtr(-1.0 / std) + h * g1) + 4 * np.exp(-((np.pi * A * std) ** 2) / 8)
    b = complete_dft(A)
    H = gaussian_kernel_filter(A, std)
    a = np.arange(A)
    # Circulant up to rounding: each row is normalised on its own by gaussian_policy.
    np.testing.assert_allclose(H, H[0][(a[None, :] - a[:, None]) % A], rtol=0, atol=EPS)
    err = np.abs(frequency_response(H, b) - gaussian_response(mode_angular_frequency(b), std))
    assert err.max() <= bound + EPS


def test_gaussian_response_on_coarse_grid_improves_when_refined():
    # std A = 0.8 grid steps: the sampled kernel aliases badly; at A = 256 it is exact to
    # rounding (tail mass 2 Phi(-20) underflows, alias exp(-(pi 12.8)^2 / 8) ~ 1e-88).
    std = 0.05
    errs = []
    for A in (16, 256):
        b = FourierBasis(A, cutoff=0, max_frequency=4)
        H = gaussian_kernel_filter(A, std)
        exact = gaussian_response(mode_angular_frequency(b), std)
        errs.append(np.abs(frequency_response(H, b) - exact).max())
    assert errs[0] > 1e-3 and errs[1] < EPS


def test_gaussian_response_at_paper_cutoff():
    # exp(-(pi / (2 std))^2 std^2 / 2) = exp(-pi^2 / 8) for every std.
    s = np.array([0.01, 0.1, 1.0])
    np.testing.assert_allclose(
        gaussian_response(angular_cutoff(s), s)[np.arange(3), np.arange(3)],
        np.exp(-np.pi**2 / 8),
        rtol=1e-14,
    )


# --------------------------------------------------------------- ideal low-pass
@pytest.mark.parametrize("kind", ["dft", "dct"])
def test_ideal_lowpass_is_the_low_band_projector(kind):
    A = 24
    b = FourierBasis.complete(A, cutoff=3, kind=kind)
    P = ideal_lowpass(b)
    np.testing.assert_allclose(P @ P, P, atol=EPS)
    np.testing.assert_allclose(P, P.T, atol=EPS)
    np.testing.assert_allclose(P @ b.high, 0.0, atol=EPS)
    np.testing.assert_allclose(P @ b.low, b.low, atol=EPS)
    R = response_matrix(P, b)
    np.testing.assert_allclose(R, np.diag((b.frequencies <= 3).astype(float)), atol=EPS)


# ---------------------------------------------------------- closed-form responses
def test_sinc_response_at_cutoff_tends_to_sine_integral_ratio():
    # At w_cutoff, cos(w delta_k) = cos(pi x_k) and sinc(x) cos(pi x) = sinc(2 x), so the
    # normalised gain is a ratio of trapezoid sums -> Si(2 pi) / (2 Si(pi)) = 0.383, each
    # sum off by <= (b - a) max|f''| / (12 K^2) <= 4 pi^2 / (18 K^2).
    K, std = 200, 0.1
    limit = sici(2 * np.pi)[0] / (2 * sici(np.pi)[0])
    got = sinc_response(angular_cutoff(std), K, std)
    assert abs(got - limit) <= 3 * 4 * np.pi**2 / (18 * K**2)
    assert round(limit, 3) == 0.383


@fast
@given(K=taps, std=stds)
def test_sinc_response_dc_and_symmetry(K, std):
    omega = np.linspace(-30, 30, 13)
    r = sinc_response(omega, K, std)
    np.testing.assert_allclose(r, r[::-1], atol=EPS)
    assert sinc_response(0.0, K, std) == pytest.approx(1.0, abs=EPS)
    raw = sinc_response(0.0, K, std, normalize=False)
    assert raw == pytest.approx(sinc_weights(K, False).sum(), abs=EPS)
    # A convex combination of cosines has gain at most 1 in magnitude.
    assert (np.abs(r) <= 1 + EPS).all()


def test_responses_broadcast_state_axis_first():
    s = np.array([0.1, 0.5])
    omega = np.arange(6.0).reshape(2, 3)
    assert sinc_response(omega, 2, s).shape == (2, 2, 3)
    assert gaussian_response(omega, s).shape == (2, 2, 3)
    np.testing.assert_array_equal(sinc_response(omega, 2, s)[1], sinc_response(omega, 2, 0.5))
    np.testing.assert_array_equal(gaussian_response(omega, s)[0], gaussian_response(omega, 0.1))


@pytest.mark.parametrize("kind", ["dft", "dct"])
def test_mode_frequencies_match_the_basis_columns(kind):
    # Each cosine column is proportional to cos(omega_k (x + 1)) on its natural grid.
    A = 16
    b = FourierBasis(A, cutoff=2, max_frequency=8 if kind == "dft" else 15, kind=kind)
    x = action_grid(A, b.grid)
    omega = mode_angular_frequency(b)
    if kind == "dft":
        cos_cols = np.r_[0, np.flatnonzero(np.diff(b.frequencies)) + 1]
    else:
        cos_cols = np.arange(b.n_columns)
    for j in cos_cols:
        c = np.cos(omega[j] * (x + 1))
        col = b.matrix[:, j]
        np.testing.assert_allclose(col, c * (col @ c) / (c @ c), atol=EPS)


# ------------------------------------------------------------------ validation
@pytest.mark.parametrize("bad", [0, -3])
def test_taps_below_one_rejected(bad):
    for call in (
        lambda: sinc_weights(bad),
        lambda: sinc_shifts(bad, 0.1),
        lambda: sinc_filter(8, 0.1, bad),
        lambda: sinc_response(1.0, bad, 0.1),
    ):
        with pytest.raises(ValueError, match=rf"taps must be >= 1, got {bad}"):
            call()


def test_non_integer_taps_rejected():
    with pytest.raises(TypeError, match=r"taps must be an integer, got 2\.5"):
        sinc_weights(2.5)


@pytest.mark.parametrize(
    "std, pattern",
    [
        (0.0, r"std must be finite and > 0, got 0\.0"),
        (-0.2, r"std must be finite and > 0, got -0\.2"),
        (np.nan, r"std must be finite and > 0, got nan"),
        (np.inf, r"std must be finite and > 0, got inf"),
        ([0.1, -0.5], r"std\[1\] is -0\.5, expected > 0"),
        ([0.1, 0.0, 0.2], r"std\[1\] is 0, expected > 0"),
        ([0.1, np.nan], r"std\[1\] is nan, expected a finite number"),
        ([[0.1]], r"std must have 1 dimensions, got shape \(1, 1\)"),
        ([], r"std must hold at least one state, got shape \(0,\)"),
    ],
)
def test_bad_std_rejected(std, pattern):
    for call in (
        lambda: sinc_shifts(2, std),
        lambda: sinc_filter(8, std, 2),
        lambda: gaussian_kernel_filter(8, std),
        lambda: sinc_response(1.0, 2, std),
        lambda: gaussian_response(1.0, std),
    ):
        with pytest.raises(ValueError, match=pattern):
            call()


def test_non_numeric_std_rejected():
    with pytest.raises(TypeError, match=r"std must be a real number, got str"):
        sinc_filter(8, "wide", 2)


def test_unknown_grid_rejected():
    for call in (
        lambda: sinc_filter(8, 0.1, 2, grid="circle"),
        lambda: gaussian_kernel_filter(8, 0.1, grid="circle"),
    ):
        with pytest.raises(ValueError, match=r"grid must be one of .*, got 'circle'"):
            call()


def test_bad_n_actions_rejected():
    with pytest.raises(ValueError, match=r"n_actions must be >= 1, got 0"):
        sinc_filter(0, 0.1, 2)
    with pytest.raises(TypeError, match=r"n_actions must be an integer, got 8\.0"):
        gaussian_kernel_filter(8.0, 0.1)


def test_filter_basis_size_mismatch_rejected():
    b = FourierBasis(16, 2, 4)
    H = sinc_filter(8, 0.2, 2)
    pattern = r"H must have shape \(16, 16\) or \(S, 16, 16\) .*basis\.n_actions=16, got \(8, 8\)"
    for f in (frequency_response, response_matrix):
        with pytest.raises(ValueError, match=pattern):
            f(H, b)
    with pytest.raises(ValueError, match=r"H must have 2 or 3 dimensions, got shape \(16,\)"):
        frequency_response(np.ones(16), b)
    with pytest.raises(ValueError, match=r"H\[0, 1\] is nan, expected a finite number"):
        frequency_response(np.where(np.eye(16) == 0, np.nan, 1.0), b)


def test_non_basis_rejected():
    for f in (ideal_lowpass, mode_angular_frequency):
        with pytest.raises(TypeError, match=r"basis must be a FourierBasis, got ndarray"):
            f(np.eye(4))
    with pytest.raises(TypeError, match=r"basis must be a FourierBasis, got ndarray"):
        frequency_response(np.eye(4), np.eye(4))


def test_non_finite_omega_rejected():
    with pytest.raises(ValueError, match=r"omega\[1\] is inf, expected a finite number"):
        sinc_response([0.0, np.inf], 2, 0.1)


# ------------------------------------------------------------ product action grids
# Shapes for d = 1, 2, 3 (axes of 2..8 points, both parities), kept small: the product
# filters are dense (A, A) and the Kronecker references are built entry by entry.
nd_shapes = st.sampled_from([(8,), (5,), (6, 4), (3, 5), (4, 4, 2), (3, 2, 4)])


def _axis_stds(data, d, low=1e-3, high=2.0):
    return np.array(data.draw(st.lists(st.floats(low, high), min_size=d, max_size=d)))


def _one_state(std):
    """A single state's per-axis std as the product filters read it: on one axis an
    array is per state (as in sinc_filter), so one state's std is the scalar."""
    return std[0] if len(std) == 1 else std


def _on_axis(M, shape, i):
    """``I kron ... kron M kron ... kron I`` with ``M`` on axis ``i``, by np.kron."""
    out = np.eye(1)
    for j, n in enumerate(shape):
        out = np.kron(out, M if j == i else np.eye(n))
    return out


def _kron_all(factors):
    out = np.eye(1)
    for F in factors:
        out = np.kron(out, F)
    return out


def _omega(basis):
    w = mode_angular_frequency(basis)
    return w.reshape(len(w), -1)  # (K,) on one axis -> (K, 1)


@fast
@given(data=st.data(), shape=nd_shapes, K=taps, grid=grids, normalize=st.booleans())
def test_separable_filter_is_the_mean_over_axes_of_one_axis_filters(data, shape, K, grid,
                                                                     normalize):
    d = len(shape)
    std = _axis_stds(data, d)
    H = separable_sinc_filter(shape, _one_state(std), K, grid=grid, normalize=normalize)
    A = int(np.prod(shape))
    assert H.shape == (A, A)
    # (1/d) sum_i I x .. x H_i x .. x I (the plain sum of the raw filters), by np.kron
    parts = [_on_axis(sinc_filter(n, std[i], K, grid=grid, normalize=normalize), shape, i)
             for i, n in enumerate(shape)]
    ref = sum(parts) / d if normalize else sum(parts)
    np.testing.assert_allclose(H, ref, rtol=0, atol=EPS)
    assert (H >= 0).all()
    dc = 1.0 if normalize else d * sinc_weights(K, False).sum()
    np.testing.assert_allclose(H.sum(1), dc, rtol=0, atol=EPS)
    # the taps of filter_taps: every row samples only the axis lines through its action
    assert (np.count_nonzero(H, axis=1) <= 1 + 2 * d * (2 * K - 1)).all()


@fast
@given(data=st.data(), shape=nd_shapes, K=taps, grid=grids, normalize=st.booleans())
def test_tensor_filter_and_gaussian_kernel_are_kronecker_products(data, shape, K, grid,
                                                                  normalize):
    d = len(shape)
    std = _axis_stds(data, d)
    T = tensor_sinc_filter(shape, _one_state(std), K, grid=grid, normalize=normalize)
    ref = _kron_all([sinc_filter(n, std[i], K, grid=grid, normalize=normalize)
                     for i, n in enumerate(shape)])
    np.testing.assert_allclose(T, ref, rtol=0, atol=EPS)
    assert (T >= 0).all()
    dc = 1.0 if normalize else sinc_weights(K, False).sum() ** d
    np.testing.assert_allclose(T.sum(1), dc, rtol=0, atol=EPS * dc)
    # The product Gaussian kernel: row a is the product gaussian_policy with mean x_a.
    G = gaussian_kernel_filter(shape, _one_state(std), grid=grid)
    np.testing.assert_allclose(G, _kron_all([gaussian_kernel_filter(n, std[i], grid=grid)
                                             for i, n in enumerate(shape)]), rtol=0, atol=EPS)
    x = action_grid(shape, grid)  # (A,) on one axis, (A, d) on a product grid
    np.testing.assert_allclose(G, gaussian_policy(x, _one_state(std), shape, grid), rtol=0,
                               atol=EPS)
    assert (G >= 0).all()
    np.testing.assert_allclose(G.sum(1), 1.0, rtol=0, atol=EPS)


@fast
@given(data=st.data(), shape=st.sampled_from([(6, 4), (4, 4, 2)]), K=taps, grid=grids)
def test_per_state_product_filters_stack_single_state_filters(data, shape, K, grid):
    d, S = len(shape), 3
    std = np.stack([_axis_stds(data, d) for _ in range(S)])
    for build in (lambda s: separable_sinc_filter(shape, s, K, grid=grid),
                  lambda s: tensor_sinc_filter(shape, s, K, grid=grid),
                  lambda s: gaussian_kernel_filter(shape, s, grid=grid)):
        H = build(std)
        assert H.shape == (S, np.prod(shape), np.prod(shape))
        for s in range(S):
            np.testing.assert_allclose(H[s], build(std[s]), rtol=0, atol=1e-15)
    # a scalar std is that std on every axis
    np.testing.assert_array_equal(separable_sinc_filter(shape, 0.3, K, grid=grid),
                                  separable_sinc_filter(shape, np.full(d, 0.3), K, grid=grid))


@fast
@given(A=sizes, K=taps, std=stds, grid=grids, normalize=st.booleans())
def test_one_axis_product_filters_are_the_1d_filters_bit_for_bit(A, K, std, grid, normalize):
    s = np.array([std, std / 2 + 1e-3])
    H = sinc_filter(A, std, K, grid=grid, normalize=normalize)
    Hs = sinc_filter(A, s, K, grid=grid, normalize=normalize)
    for f in (separable_sinc_filter, tensor_sinc_filter):
        for shape in (A, (A,)):
            np.testing.assert_array_equal(f(shape, std, K, grid=grid, normalize=normalize), H)
            np.testing.assert_array_equal(f(shape, s, K, grid=grid, normalize=normalize), Hs)
        np.testing.assert_array_equal(f((A,), s[:, None], K, grid=grid, normalize=normalize),
                                      Hs)
    np.testing.assert_array_equal(gaussian_kernel_filter((A,), std, grid=grid),
                                  gaussian_kernel_filter(A, std, grid=grid))
    np.testing.assert_array_equal(gaussian_kernel_filter((A,), s[:, None], grid=grid),
                                  gaussian_kernel_filter(A, s, grid=grid))
    omega = np.linspace(0.0, 20.0, 7)
    for nd, one in ((separable_sinc_response, sinc_response),
                    (tensor_sinc_response, sinc_response)):
        np.testing.assert_array_equal(nd(omega[:, None], K, [std], normalize),
                                      one(omega, K, std, normalize))
        np.testing.assert_array_equal(nd(omega[:, None], K, s[:, None], normalize),
                                      one(omega, K, s, normalize))
    np.testing.assert_array_equal(product_gaussian_response(omega[:, None], [std]),
                                  gaussian_response(omega, std))


@fast
@given(shape=st.sampled_from([(8,), (6, 4), (4, 4, 2), (5, 6)]), K=taps,
       m=st.lists(st.integers(1, 3), min_size=3, max_size=3))
def test_product_grid_responses_equal_closed_forms_for_shifts_on_grid_points(shape, K, m):
    # std_i = m_i K / A_i puts every shift 2 std_i k / K = m_i k (2 / A_i) on a grid point,
    # so each 1-D factor is exactly a sum of circular shifts: diagonal in the DFT basis
    # with the closed-form gain at the mode's frequency, and so are their sums and
    # Kronecker products, with mean and product gains. Exact up to rounding (EPS).
    d = len(shape)
    std = np.array([m[i] * K / n for i, n in enumerate(shape)])
    b = FourierBasis.complete(shape, cutoff=0, kind="dft")
    omega = _omega(b)
    one = _one_state(std)
    for H, closed in ((separable_sinc_filter(shape, one, K),
                       separable_sinc_response(omega, K, std)),
                      (tensor_sinc_filter(shape, one, K), tensor_sinc_response(omega, K, std))):
        h = frequency_response(H, b)
        np.testing.assert_allclose(h, closed, rtol=0, atol=EPS)
        np.testing.assert_allclose(H @ b.matrix, b.matrix * h, rtol=0, atol=EPS)
        R = response_matrix(H, b)
        np.testing.assert_allclose(R, np.diag(h), rtol=0, atol=EPS)
    # the separable gain is the mean of the per-axis gains, the tensor gain their product
    per_axis = np.stack([sinc_response(omega[:, i], K, std[i]) for i in range(d)])
    np.testing.assert_allclose(separable_sinc_response(omega, K, std), per_axis.mean(0),
                               rtol=0, atol=EPS)
    np.testing.assert_allclose(tensor_sinc_response(omega, K, std), per_axis.prod(0),
                               rtol=0, atol=EPS)


def test_product_grid_responses_broadcast_state_axis_first():
    b = FourierBasis((6, 4), cutoff=1, max_frequency=2)
    omega = mode_angular_frequency(b)
    assert omega.shape == (b.n_columns, 2)
    np.testing.assert_array_equal(omega, np.pi * b.frequencies)
    std = np.array([[0.1, 0.2], [0.3, 0.4], [0.5, 0.25]])
    for f in (lambda s: separable_sinc_response(omega, 3, s),
              lambda s: tensor_sinc_response(omega, 3, s),
              lambda s: product_gaussian_response(omega, s)):
        r = f(std)
        assert r.shape == (3, b.n_columns)
        for s in range(3):
            np.testing.assert_array_equal(r[s], f(std[s]))
    H = separable_sinc_filter((6, 4), std, 3)
    h = frequency_response(H, b)
    assert h.shape == (3, b.n_columns)
    np.testing.assert_allclose(h[1], frequency_response(H[1], b), atol=1e-15)
    np.testing.assert_allclose(response_matrix(H, b)[2], response_matrix(H[2], b), atol=1e-15)


@pytest.mark.parametrize("shape, std", [((64, 48), (0.1, 0.12)), ((48, 64), (0.12, 0.08))])
def test_product_gaussian_grid_response_matches_the_fourier_transform(shape, std):
    # The gain of G_1 kron G_2 on a tensor DFT mode is the product of the 1-D gains, and
    # |a_1 a_2 - b_1 b_2| <= |a_1 - b_1| + |a_2 - b_2| for gains of modulus <= 1, so the
    # error is at most the sum of the 1-D bounds of
    # test_periodic_gaussian_response_matches_fourier_transform: the tail cut beyond
    # distance 1 (2 Phi(-1 / std) plus a boundary sample h g(1)) and the grid aliasing
    # (~ exp(-(pi A std)^2 / 8)). On these fine grids that sum is below 1e-13.
    bound = 0.0
    for n, s in zip(shape, std, strict=True):
        h = 2.0 / n
        g1 = np.exp(-0.5 / s**2) / (s * np.sqrt(2 * np.pi))
        bound += 2 * (2 * ndtr(-1.0 / s) + h * g1) + 4 * np.exp(-((np.pi * n * s) ** 2) / 8)
    assert bound < 1e-13
    b = FourierBasis(shape, cutoff=0, max_frequency=4)
    G = gaussian_kernel_filter(shape, std)
    err = np.abs(frequency_response(G, b) - product_gaussian_response(_omega(b), std))
    assert err.max() <= bound + EPS


@pytest.mark.parametrize("shape, kind", [((6, 4), "dft"), ((4, 4, 2), "dft"),
                                         ((6, 4), "dct"), ((4, 3, 2), "dct")])
@pytest.mark.parametrize("band", ["max", "l1", "l2"])
def test_ideal_lowpass_projects_on_the_low_band_of_each_norm(shape, kind, band):
    b = FourierBasis.complete(shape, cutoff=1, kind=kind, band=band)
    P = ideal_lowpass(b)
    np.testing.assert_allclose(P @ P, P, atol=EPS)
    np.testing.assert_allclose(P, P.T, atol=EPS)
    np.testing.assert_allclose(P @ b.low, b.low, atol=EPS)
    np.testing.assert_allclose(P @ b.high, 0.0, atol=EPS)
    # the low columns are exactly the modes within the band's unit ball (cutoff 1)
    f = b.frequencies
    norm = {"max": f.max(1), "l1": f.sum(1), "l2": (f**2).sum(1)}[band]
    low = norm <= 1
    np.testing.assert_allclose(np.diag(response_matrix(P, b)), low.astype(float), atol=EPS)
    assert round(np.trace(P)) == low.sum() == b.n_low


@pytest.mark.parametrize("shape", [(8,), (6, 4), (4, 4, 2)])
@pytest.mark.parametrize("grid", ["periodic", "interval"])
@pytest.mark.parametrize("K", [2, 3])
def test_separable_filter_is_the_deep_runners_filter_on_grid_actions(shape, grid, K):
    """THE link between the theory and the deep runner: on a critic that interpolates a
    grid table, the runner's filtered_value at the grid actions is H @ q.

    The critic is the multilinear (per-axis linear) interpolation of a random table q(s, .)
    on the grid. On an interval grid it reads the action as the runner gives it, and the
    runner shifts the pre-squash u = atanh(x) on one axis at a time and squashes with tanh:
    exactly sinc_filter(grid="interval")'s samples on that axis, with the other
    coordinates on their grid points. On a periodic grid the critic reads the action
    through atanh (undoing the runner's squash, so the pre-squash shifts are plain shifts
    of x) and wraps around the circle. filter_taps' merged centre tap is the d centre
    taps of the per-axis filters, so the runner computes sum_i (1/d) H_i along axis i.
    Both sides are the same sums of the same products; they differ by rounding only (a
    tanh/atanh round trip of coordinates |u| <= 2 moves a sample by a few 1e-16 times
    cosh(2)^2 = 14, i.e. <= 1e-14 of a grid step of A_i / 2 <= 4 per unit, on values
    |q| <= 5): hence 1e-12.
    """
    torch = pytest.importorskip("torch")
    from fourier_sac.deep.filter import filtered_value

    rng = np.random.default_rng(len(shape) + 10 * K + (grid == "interval"))
    d, A, S = len(shape), int(np.prod(shape)), 3
    table = rng.normal(size=(S, A))
    std = rng.uniform(0.05, 0.5, size=(S, d))
    x = action_grid(shape, grid).reshape(A, d)
    sizes_t = torch.tensor(shape)
    strides = torch.tensor([int(np.prod(shape[i + 1:])) for i in range(d)])
    q_tab = torch.as_tensor(table)

    def critic(obs, action):  # (M, 1) state index, (M, d) -> (1, M)
        s = obs[:, 0].long()
        if grid == "periodic":
            t = (torch.atanh(action) + 1.0) * sizes_t / 2.0
            lo = torch.floor(t)
            frac = t - lo
            lo = lo.long() % sizes_t
            hi = (lo + 1) % sizes_t
        else:
            t = torch.clamp((action + 1.0) * sizes_t / 2.0 - 0.5, min=torch.zeros(d),
                            max=(sizes_t - 1).double())
            lo = torch.minimum(torch.floor(t), (sizes_t - 2).clamp(min=0).double())
            frac = t - lo
            lo = lo.long()
            hi = torch.minimum(lo + 1, sizes_t - 1)
        value = torch.zeros(len(s), dtype=torch.float64)
        for corner in np.ndindex(*(2,) * d):
            c = torch.tensor(corner, dtype=torch.bool)
            index = torch.where(c, hi, lo)
            weight = torch.where(c, frac, 1.0 - frac).prod(1)
            value = value + weight * q_tab[s, (index * strides).sum(1)]
        return value[None]

    u = x if grid == "periodic" else np.arctanh(x)
    obs = torch.as_tensor(np.repeat(np.arange(S, dtype=float), A)[:, None])
    pre = torch.as_tensor(np.tile(u, (S, 1)))
    std_b = torch.as_tensor(np.repeat(std, A, axis=0))
    unit, w = (torch.as_tensor(a) for a in filter_taps(K, d))
    got = filtered_value(critic, obs, pre, std_b, unit, w)[0].numpy().reshape(S, A)
    # the critic interpolates: at the grid actions, unfiltered, it is the table
    plain = critic(obs, torch.tanh(pre))[0].numpy().reshape(S, A)
    np.testing.assert_allclose(plain, table, rtol=0, atol=1e-12)
    H = separable_sinc_filter(shape, std, K, grid=grid)
    np.testing.assert_allclose(got, np.einsum("sab,sb->sa", H, table), rtol=0, atol=1e-12)
    # and the filter does something: far from the identity at these widths
    assert np.abs(got - table).max() > 1e-2


# ------------------------------------------------------- product-grid validation
def test_product_filter_std_of_the_wrong_width_rejected():
    pattern = (r"std must be a scalar, \(2,\) \(one per action axis\) or \(S, 2\) \(one per "
               r"state and axis\), got shape \(3,\)")
    omega = np.zeros((4, 2))
    for call in (lambda s: separable_sinc_filter((6, 4), s, 2),
                 lambda s: tensor_sinc_filter((6, 4), s, 2),
                 lambda s: gaussian_kernel_filter((6, 4), s),
                 lambda s: separable_sinc_response(omega, 2, s),
                 lambda s: tensor_sinc_response(omega, 2, s),
                 lambda s: product_gaussian_response(omega, s)):
        with pytest.raises(ValidationError, match=pattern):
            call([0.1, 0.2, 0.3])
        with pytest.raises(ValidationError, match=r"or \(S, 2\) .*got shape \(5, 3\)"):
            call(np.full((5, 3), 0.1))
        with pytest.raises(ValidationError, match=r"got shape \(0, 2\)"):
            call(np.zeros((0, 2)))


@pytest.mark.parametrize("std, pattern", [
    (0.0, r"std must be finite and > 0, got 0\.0"),
    ([0.1, 0.0], r"std\[1\] is 0, expected > 0"),
    ([[0.1, 0.2], [0.3, -0.2]], r"std\[1, 1\] is -0\.2, expected > 0"),
    ([[0.1, np.nan]], r"std\[0, 1\] is nan, expected a finite number"),
])
def test_product_filter_non_positive_std_rejected(std, pattern):
    omega = np.zeros((4, 2))
    for call in (lambda: separable_sinc_filter((6, 4), std, 2),
                 lambda: tensor_sinc_filter((6, 4), std, 2, grid="interval"),
                 lambda: gaussian_kernel_filter((6, 4), std),
                 lambda: separable_sinc_response(omega, 2, std),
                 lambda: product_gaussian_response(omega, std)):
        with pytest.raises(ValidationError, match=pattern):
            call()


@pytest.mark.parametrize("bad", [0, -2])
def test_product_filter_taps_below_one_rejected(bad):
    omega = np.zeros((4, 2))
    for call in (lambda: separable_sinc_filter((6, 4), 0.1, bad),
                 lambda: separable_sinc_filter((8,), 0.1, bad),
                 lambda: tensor_sinc_filter((6, 4), 0.1, bad),
                 lambda: separable_sinc_response(omega, bad, 0.1),
                 lambda: tensor_sinc_response(omega, bad, 0.1)):
        with pytest.raises(ValidationError, match=rf"taps must be >= 1, got {bad}"):
            call()
    with pytest.raises(ValidationError, match=r"taps must be >= 0, got -2"):
        filter_taps(-2, 2)
    with pytest.raises(ValidationError, match=r"n_dims must be >= 1, got 0"):
        filter_taps(2, 0)


def test_product_filter_bad_shape_grid_and_omega_rejected():
    with pytest.raises(ValidationError, match=r"action_shape\[1\] must be >= 1, got 0"):
        separable_sinc_filter((6, 0), 0.1, 2)
    with pytest.raises(ValidationError, match=r"n_actions\[0\] must be >= 1, got 0"):
        gaussian_kernel_filter((0, 4), 0.1)
    with pytest.raises(ValidationError, match=r"grid must be one of .*, got 'circle'"):
        tensor_sinc_filter((6, 4), 0.1, 2, grid="circle")
    with pytest.raises(ValidationError, match=r"omega must be \(\.\.\., d\).*got a scalar"):
        separable_sinc_response(1.0, 2, 0.1)


def test_product_responses_on_one_axis_equal_the_1d_responses():
    """A one-axis basis' (K,) frequencies with one std: the N-D closed forms are the 1-D ones."""
    import fourier_sac as fs

    w = fs.mode_angular_frequency(fs.FourierBasis(16, 1, 8))
    np.testing.assert_array_equal(fs.separable_sinc_response(w, 3, 0.2),
                                  fs.sinc_response(w, 3, 0.2))
    np.testing.assert_array_equal(fs.tensor_sinc_response(w, 3, 0.2),
                                  fs.sinc_response(w, 3, 0.2))
    np.testing.assert_array_equal(fs.product_gaussian_response(w, 0.2),
                                  fs.gaussian_response(w, 0.2))
