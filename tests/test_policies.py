"""Policies: stability of the Boltzmann map, discretised Gaussians, entropy."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import fourier_sac as fs

finite_q = arrays(float, st.tuples(st.integers(1, 5), st.integers(1, 9)),
                  elements=st.floats(-1e6, 1e6))


@settings(max_examples=80, deadline=None)
@given(finite_q, st.one_of(st.just(0.0), st.floats(1e-300, 1e300)))
def test_boltzmann_is_a_policy_at_any_temperature(q, temperature):
    pi = fs.boltzmann_policy(q, temperature)
    assert np.all(np.isfinite(pi)) and np.all(pi >= 0)
    assert np.allclose(pi.sum(1), 1)
    # the argmax always keeps the largest probability
    best = q.argmax(1)
    assert np.all(pi[np.arange(len(q)), best] >= pi.max(1) - 1e-12)


def test_boltzmann_limits_and_formula():
    q = np.array([[0.0, 1.0, 3.0]])
    assert np.allclose(fs.boltzmann_policy(q, 1.0), np.exp(q) / np.exp(q).sum())
    assert np.allclose(fs.boltzmann_policy(q, 1e-8), [[0, 0, 1]])
    assert np.allclose(fs.boltzmann_policy(q, 1e9), 1 / 3, atol=1e-8)
    with pytest.raises(ValueError, match="temperature must be finite and >= 0, got -0.5"):
        fs.boltzmann_policy(q, -0.5)
    with pytest.raises(ValueError, match=r"q\[0, 1\] is nan"):
        fs.boltzmann_policy(np.array([[0.0, np.nan]]), 1.0)


def test_gaussian_policy_moments_and_limits():
    A = 201
    pi = fs.gaussian_policy([0.1, -0.3], [0.05, 0.1], A, grid="interval")
    x = fs.action_grid(A, "interval")
    assert np.allclose(pi.sum(1), 1)
    assert np.allclose(pi @ x, [0.1, -0.3], atol=1e-3)
    assert np.allclose(fs.policy_std(pi, "interval"), [0.05, 0.1], rtol=2e-2)
    # periodic wrap: a mean at the edge spreads to both ends of the grid
    pw = fs.gaussian_policy([-1.0], [0.1], 20, grid="periodic")
    assert pw[0, 1] == pytest.approx(pw[0, -1])
    with pytest.raises(ValueError, match=r"std\[0\] is -0.1, expected >= 0"):
        fs.gaussian_policy([0.0], [-0.1], 5)


def test_entropy_is_scipys_entr_summed_blocks_and_zeros_included(monkeypatch):
    """The entropy of the checked path (p log max(p, tiny), row blocks) against scipy's entr,
    rows with zeros and a subnormal probability included, in one block and in many."""
    from scipy.special import entr

    from fourier_sac import policies

    rng = np.random.default_rng(5)
    pi = rng.random((37, 9)) ** 4
    pi[3, :4] = 0.0
    pi[5, 1] = 1e-310
    pi /= pi.sum(axis=1, keepdims=True)
    expected = entr(pi).sum(axis=1)
    np.testing.assert_allclose(fs.entropy(pi), expected, rtol=1e-14, atol=1e-300)
    monkeypatch.setattr(policies, "row_blocks", lambda n, m: [(i, min(n, i + 4))
                                                              for i in range(0, n, 4)])
    np.testing.assert_allclose(fs.entropy(pi), expected, rtol=1e-14, atol=1e-300)


def test_entropy_with_zero_probabilities():
    pi = np.array([[1.0, 0.0, 0.0], [1 / 3, 1 / 3, 1 / 3]])
    assert np.allclose(fs.entropy(pi), [0.0, np.log(3)])
    assert np.allclose(fs.normalized_entropy(pi), [0.0, 1.0])
    assert np.all(np.isfinite(fs.entropy(fs.boltzmann_policy(np.array([[0, -800.0]]), 1.0))))


def test_mix_policy_floor():
    pi = fs.mix_policy(np.array([[1.0, 0.0, 0.0, 0.0]]), 0.2)
    assert np.allclose(pi, [[0.85, 0.05, 0.05, 0.05]])
    with pytest.raises(ValueError, match=r"floor must lie in \[0, 1\], got 1.5"):
        fs.mix_policy(pi, 1.5)


def test_product_gaussian_policy_and_per_axis_std():
    pi = fs.gaussian_policy(np.array([[0.0, 0.5], [-0.5, 0.0]]), np.array([[0.1, 0.2],
                                                                          [0.2, 0.1]]),
                            (32, 16), grid="interval")
    assert pi.shape == (2, 512) and np.allclose(pi.sum(axis=1), 1.0)
    # axes are independent: the policy is the outer product of its marginals
    grid_pi = pi.reshape(2, 32, 16)
    outer = np.einsum("si,sj->sij", grid_pi.sum(axis=2), grid_pi.sum(axis=1))
    np.testing.assert_allclose(grid_pi, outer, atol=1e-15)
    std = fs.policy_std(pi, "interval", (32, 16))
    np.testing.assert_allclose(std, [[0.1, 0.2], [0.2, 0.1]], rtol=0.05)
    with pytest.raises(fs.ValidationError, match=r"one column per action axis, \(S, 2\)"):
        fs.gaussian_policy(np.zeros((2, 3)), 0.1, (4, 4))
    with pytest.raises(fs.ValidationError, match="std must be a scalar"):
        fs.gaussian_policy(np.zeros((2, 2)), np.full((2, 3), 0.1), (4, 4))


def test_one_axis_gaussian_policy_refuses_multi_column_means():
    with pytest.raises(fs.ValidationError, match=r"one-axis grid of 16 actions.*\(3, 2\)"):
        fs.gaussian_policy(np.zeros((3, 2)), 0.1, 16)


@pytest.mark.parametrize("std", [1e-160, 1e-200, 1e-300, 5e-324])
def test_a_std_too_small_to_square_is_the_zero_std_limit(std):
    # std^2 underflows: the weights' exponents are -inf (or 0/0): the limit is the
    # nearest grid point, exactly what std = 0 gives, never NaN
    mean = np.array([0.1, -0.3, 0.0])
    with np.errstate(all="raise"):
        p = fs.gaussian_policy(mean, np.full(3, std), 8)
    np.testing.assert_array_equal(p, fs.gaussian_policy(mean, np.zeros(3), 8))
    grid = fs.gaussian_policy([[0.1, -0.3]], std, (4, 4))
    np.testing.assert_array_equal(grid, fs.gaussian_policy([[0.1, -0.3]], 0.0, (4, 4)))
