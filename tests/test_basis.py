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
