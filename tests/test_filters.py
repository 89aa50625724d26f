"""Tests for fourier_sac.filters: the paper's sinc filter and its reference filters."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import ndtr, sici

from fourier_sac.basis import FourierBasis, angular_cutoff
from fourier_sac.filters import (
    frequency_response,
    gaussian_kernel_filter,
    gaussian_response,
    ideal_lowpass,
    mode_angular_frequency,
    response_matrix,
    sinc_filter,
    sinc_response,
    sinc_shifts,
    sinc_weights,
)
from fourier_sac.mdp import action_grid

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
