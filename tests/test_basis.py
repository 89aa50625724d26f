"""FourierBasis: orthonormality on the grid, ordering, frequencies and validation."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fourier_sac as fs


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 64), st.sampled_from(["dft", "dct"]), st.data())
def test_orthonormal_and_ordered(A, kind, data):
    top = fs.FourierBasis.top_frequency(A, kind)
    assert top == (A // 2 if kind == "dft" else A - 1)   # the bound, written out once
    kmax = data.draw(st.integers(0, top))
    cut = data.draw(st.integers(0, kmax))
    b = fs.FourierBasis(A, cut, kmax, kind)
    phi = b.matrix
    assert np.allclose(phi.T @ phi, np.eye(b.n_columns), atol=1e-12)
    f = b.frequencies
    assert np.all(np.diff(f) >= 0) and f[0] == 0
    assert np.all(f[: b.n_low] <= cut) and np.all(f[b.n_low :] > cut)
    # the constant column, and zero mean of every other column (what makes U_{:,H} = 0)
    assert np.allclose(phi[:, 0], 1 / np.sqrt(A))
    assert np.allclose(phi[:, 1:].sum(axis=0), 0, atol=1e-12)


def test_complete_bases_span_the_grid():
    for kind, A in (("dft", 8), ("dft", 9), ("dct", 7)):
        b = fs.FourierBasis.complete(A, 1, kind)
        assert b.is_complete and b.n_columns == A and b.cutoff == 1
        assert b.kind == fs.FourierBasis.kind_for(b.grid)
        q = np.random.default_rng(0).standard_normal((3, A))
        assert np.allclose(b.reconstruct(b.coefficients(q)), q)


def test_modes_match_their_formulas():
    A = 12
    x = fs.action_grid(A, "periodic")
    b = fs.FourierBasis(A, 1, 6, "dft")
    assert np.allclose(b.matrix[:, 3], np.cos(np.pi * 2 * (x + 1)) * np.sqrt(2 / A))
    assert np.allclose(b.matrix[:, 4], np.sin(np.pi * 2 * (x + 1)) * np.sqrt(2 / A))
    assert np.allclose(b.matrix[:, -1], np.cos(np.pi * 6 * (x + 1)) / np.sqrt(A))  # Nyquist
    xi = fs.action_grid(A, "interval")
    c = fs.FourierBasis(A, 1, 5, "dct")
    assert np.allclose(c.matrix[:, 3], np.cos(np.pi * 3 * (xi + 1) / 2) * np.sqrt(2 / A))


def test_cutoff_from_std_matches_the_paper():
    # w_cutoff = pi / (2 sigma); DFT mode k has angular frequency pi k, DCT pi k / 2.
    assert fs.angular_cutoff(0.5) == pytest.approx(np.pi)
    assert fs.cutoff_from_std(0.5, "dft") == 1 and fs.cutoff_from_std(0.5, "dct") == 2
    assert fs.cutoff_from_std(0.26, "dft") == 1 and fs.cutoff_from_std(0.24, "dft") == 2
    with pytest.raises(ValueError, match="std must be finite and > 0"):
        fs.angular_cutoff(0.0)


def test_band_energy_and_lowpass():
    b = fs.FourierBasis(16, 2, 8)
    q = np.random.default_rng(1).standard_normal((4, 16))
    lo, hi = b.band_energy(q)
    assert np.allclose(lo + hi, (q**2).sum(1))  # complete basis: Parseval
    P = b.lowpass()
    assert np.allclose(P @ P, P) and np.allclose(P @ b.high, 0)


def test_validation():
    with pytest.raises(ValueError, match=r"cutoff must be <= max_frequency=3, got 4"):
        fs.FourierBasis(16, 4, 3)
    with pytest.raises(ValueError, match=r"max_frequency must be <= 8 for a dft basis on 16"):
        fs.FourierBasis(16, 1, 9)
    with pytest.raises(ValueError, match=r"max_frequency must be <= 15 for a dct basis"):
        fs.FourierBasis(16, 1, 16, "dct")
    with pytest.raises(ValueError, match=r"kind must be one of"):
        fs.FourierBasis(16, 1, 3, "wavelet")
    with pytest.raises(ValueError, match=r"cutoff must be >= 0, got -1"):
        fs.FourierBasis(16, -1, 3)
    with pytest.raises(TypeError, match=r"n_actions must be an integer"):
        fs.FourierBasis(16.5, 1, 3)


def test_repr_is_one_line_with_sizes():
    from conftest import assert_one_line_repr

    b = fs.FourierBasis(64, 2, 8, "dct")
    assert_one_line_repr(b, "n_actions=64", "cutoff=2", "max_frequency=8", "kind='dct'",
                         "K=9", "n_low=3")


# --------------------------------------------------------------- product grids
shapes_nd = st.sampled_from([(6,), (5, 4), (4, 6), (4, 3, 4), (3, 4, 2)])
bands = st.sampled_from(["max", "l1", "l2"])


def _mode_projector(A: int, f: int, kind: str) -> np.ndarray:
    """The orthogonal projector on the 1-D grid modes of frequency ``f`` (cos and sin for
    the DFT, cos for the DCT-II), built from the formulas, not from the basis."""
    a = np.arange(A)
    if kind == "dft":
        cols = [np.cos(2 * np.pi * f * a / A), np.sin(2 * np.pi * f * a / A)]
    else:
        cols = [np.cos(np.pi * f * (a + 0.5) / A)]
    Q, r = np.linalg.qr(np.column_stack(cols))
    Q = Q[:, np.abs(np.diag(r)) > 1e-9]
    return Q @ Q.T


def _multiplicity(A: int, f: int, kind: str) -> int:
    return 2 if kind == "dft" and 0 < f and 2 * f != A else 1


@settings(max_examples=60, deadline=None)
@given(shapes_nd, st.sampled_from(["dft", "dct"]), bands, st.data())
def test_tensor_basis_is_orthonormal_and_holds_the_declared_modes(shape, kind, band, data):
    d = len(shape)
    tops = [fs.FourierBasis.top_frequency(A, kind) for A in shape]
    per_axis = data.draw(st.booleans()) or band == "max"
    if per_axis:
        kmax = tuple(data.draw(st.integers(0, t)) for t in tops)
        cut = tuple(data.draw(st.integers(0, m)) for m in kmax)
    else:
        kmax = data.draw(st.integers(0, min(tops)))
        cut = data.draw(st.integers(0, kmax))
    b = fs.FourierBasis(shape if d > 1 else shape[0], cut, kmax, kind, band)
    phi = b.matrix
    assert phi.shape[0] == int(np.prod(shape)) and b.action_shape == shape
    np.testing.assert_allclose(phi.T @ phi, np.eye(b.n_columns), atol=1e-12)
    F = b.frequencies.reshape(b.n_columns, d)
    # every column is a grid mode of its declared frequency vector: the tensor product of
    # the per-axis mode projectors leaves it unchanged
    for j in range(b.n_columns):
        col = phi[:, j].reshape(shape)
        proj = col
        for i in range(d):
            proj = np.moveaxis(np.tensordot(_mode_projector(shape[i], F[j, i], kind), proj,
                                            axes=(1, i)), 0, i)
        np.testing.assert_allclose(proj, col, atol=1e-10)

    # which vectors are in, counted independently from the band's definition
    def inside(f, lim):
        lim = np.broadcast_to(lim, (d,))
        if band == "max":
            return all(fi <= li for fi, li in zip(f, lim, strict=True))
        p = 1 if band == "l1" else 2
        return sum((fi / li) ** p if li else (0 if fi == 0 else np.inf)
                   for fi, li in zip(f, lim, strict=True)) <= 1 + 1e-12

    grid_f = np.array(np.meshgrid(*[np.arange(t + 1) for t in tops], indexing="ij")).reshape(
        d, -1).T
    expect = sum(int(np.prod([_multiplicity(shape[i], f[i], kind) for i in range(d)]))
                 for f in grid_f if inside(f, kmax))
    assert b.n_columns == expect
    low = np.array([inside(f, cut) for f in F])
    assert low[: b.n_low].all() and not low[b.n_low:].any()
    assert np.allclose(phi[:, 0], 1 / np.sqrt(phi.shape[0]))


def test_one_axis_through_the_product_path_is_bit_for_bit_1d():
    for kind, A in (("dft", 16), ("dft", 11), ("dct", 12)):
        flat, tup = fs.FourierBasis(A, 2, 5, kind), fs.FourierBasis((A,), 2, 5, kind)
        assert np.array_equal(flat.matrix, tup.matrix)
        assert np.array_equal(flat.frequencies, tup.frequencies) and tup.frequencies.ndim == 1
        assert tup.n_low == flat.n_low and tup.n_actions == A


def test_low_band_matches_the_low_columns_on_a_product_grid():
    for band in ("max", "l1", "l2"):
        b = fs.FourierBasis((6, 5), 1, 2, "dct", band)
        np.testing.assert_array_equal(b.low_band().matrix, b.low)


def test_product_grid_bad_input():
    with pytest.raises(fs.ValidationError, match="band must be one of max, l1, l2"):
        fs.FourierBasis((4, 4), 1, 2, band="l3")
    with pytest.raises(fs.ValidationError, match="max_frequency must be <= 2 .* on axis 1"):
        fs.FourierBasis((8, 4), 1, (2, 3))
    with pytest.raises(fs.ValidationError, match="a tuple of 2 ints"):
        fs.FourierBasis((8, 4), (1, 1, 1), 2)
    with pytest.raises(fs.ValidationError, match=r"n_actions\[1\] must be >= 1"):
        fs.FourierBasis((8, 0), 1, 2)
    with pytest.raises(fs.ValidationError, match="farthest mode"):
        fs.FourierBasis((4, 4), 1, 9, band="l1")
