"""Densities: stationary, discounted, behaviour and replay mixtures."""

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import random_mdp, random_policy

import fourier_sac as fs


@pytest.mark.parametrize("sparse", [False, True])
def test_stationary_density_is_invariant(sparse):
    mdp = random_mdp(30, 6, rng=0, sparse=sparse, sparsity=3)
    pi = random_policy(30, 6)
    d = fs.stationary_state_distribution(mdp, pi)
    P = fs.state_chain(mdp, pi)
    assert np.allclose(d @ (P.toarray() if sparse else P), d, atol=1e-13)
    n = fs.stationary_density(mdp, pi)
    assert n.sum() == pytest.approx(1) and np.allclose(n, d[:, None] * pi)


def test_large_sparse_stationary_uses_krylov_and_is_invariant():
    rng = np.random.default_rng(0)
    S, A, k = 4000, 2, 4
    cols = np.concatenate([rng.integers(0, S, (S * A, k - 1)),
                           ((np.arange(S * A) // A + 1) % S)[:, None]], axis=1)
    vals = rng.random((S * A, k)) + 0.1
    vals /= vals.sum(1, keepdims=True)
    P = sp.csr_matrix((vals.ravel(), cols.ravel(), np.arange(0, S * A * k + 1, k)),
                      shape=(S * A, S))
    mdp = fs.TabularMDP(P, np.zeros((S, A)), 0.9)
    pi = np.full((S, A), 0.5)
    d = fs.stationary_state_distribution(mdp, pi)
    Ppi = fs.state_chain(mdp, pi)
    assert np.abs(Ppi.T @ d - d).max() < 1e-10 * d.max()
    assert d.min() > 0


def test_discounted_density_solves_its_flow_equation():
    mdp = random_mdp(8, 4, rng=3)
    pi = random_policy(8, 4)
    n = fs.discounted_density(mdp, pi)
    d = n.sum(1)
    P = fs.state_chain(mdp, pi)
    assert np.allclose(d, (1 - mdp.discount) * mdp.initial + mdp.discount * P.T @ d)


def test_replay_density_is_a_mixture():
    mdp = random_mdp(6, 5, rng=4)
    p1, p2 = random_policy(6, 5, rng=1), fs.uniform_policy(6, 5)
    n = fs.replay_density(mdp, [p1, p2], weights=[3, 1])
    ref = 0.75 * fs.stationary_density(mdp, p1) + 0.25 * fs.behaviour_density(mdp, p2)
    assert np.allclose(n, ref)
    with pytest.raises(ValueError, match="weights must be 2 nonnegative numbers"):
        fs.replay_density(mdp, [p1, p2], weights=[1, -1])


def test_reducible_chains_are_reported():
    P = np.zeros((3, 1, 3))
    P[0, 0, 0] = 1.0
    P[1, 0, 1] = 1.0
    P[2, 0, 0] = 1.0
    mdp = fs.TabularMDP(P, np.zeros((3, 1)), 0.9)
    with pytest.raises(ValueError, match="several closed classes"):
        fs.stationary_density(mdp, np.ones((3, 1)))
    # a transient state gets zero stationary mass, which the solvers refuse by name
    P2 = np.zeros((2, 1, 2))
    P2[:, 0, 1] = 1.0
    mdp2 = fs.TabularMDP(P2, np.zeros((2, 1)), 0.9)
    with pytest.raises(ValueError, match=r"zero on 1 state\(s\) \[0\]"):
        fs.resolve_density(mdp2, np.ones((2, 1)), None)
    with pytest.raises(ValueError, match=r"density: unknown name 'replya' \(did you mean "
                                         r"'replay'\?\); known: on-policy, discounted, mixed, "
                                         "behaviour, replay"):
        fs.resolve_density(mdp2, np.ones((2, 1)), "replya")
    with pytest.raises(ValueError, match="density: unknown name 'zzz'; known:"):
        fs.resolve_density(mdp2, np.ones((2, 1)), "zzz")


def test_every_density_name_resolves_the_same_everywhere():
    """resolve_density, solve_fixed_point and coupling_sweep read one registry."""
    mdp = fs.garnet(6, 8, rng=3)
    basis = fs.FourierBasis(8, 1, 2)
    pi = fs.soft_value_iteration(mdp, 0.5).policy
    assert tuple(fs.DENSITY_NAMES) == fs.analysis.DENSITIES
    mixed = fs.stationary_density(mdp, fs.mix_policy(pi, 0.3))
    np.testing.assert_allclose(fs.resolve_density(mdp, pi, "mixed", mixing=0.3), mixed)
    broad = fs.behaviour_policy(pi, 2.0)
    np.testing.assert_allclose(fs.resolve_density(mdp, pi, "behaviour", behaviour_factor=2.0),
                               fs.behaviour_density(mdp, broad))
    np.testing.assert_allclose(fs.resolve_density(mdp, pi, None),
                               fs.resolve_density(mdp, pi, "on-policy"))
    np.testing.assert_allclose(fs.resolve_density(mdp, pi, "replay", replay_from=[pi, broad]),
                               fs.replay_density(mdp, [pi, broad]))
    for name in fs.DENSITY_NAMES:
        n = fs.resolve_density(mdp, pi, name)
        fp = fs.solve_fixed_point(mdp, pi, basis, 0.5, "classic", density=name)
        np.testing.assert_allclose(fp.system.n, n)
        df = fs.coupling_sweep(mdp, basis, stds=[0.3], density=name, progress=False)
        assert list(df.density.unique()) == [name]
    with pytest.raises(ValueError, match="behaviour_factor must be finite and > 0, got 0"):
        fs.resolve_density(mdp, pi, "behaviour", behaviour_factor=0.0)


def test_slowly_mixing_sparse_chain_matches_dense():
    S = 1000
    mdp = fs.chain_world(S, 8, slip=0.1, sparse=True)
    pi = fs.uniform_policy(S, 8)
    d = fs.stationary_state_distribution(mdp, pi)
    ref = fs.stationary_state_distribution(mdp.to_dense(), pi)
    assert np.abs(d - ref).max() < 1e-8 * ref.max()


def test_discounted_density_validates_initial():
    mdp = random_mdp(5, 3, rng=0)
    pi = fs.uniform_policy(5, 3)
    with pytest.raises(ValueError, match="initial sums to 0, expected 1"):
        fs.discounted_density(mdp, pi, initial=np.zeros(5))
    with pytest.raises(ValueError, match=r"initial must have shape \(5,\)"):
        fs.discounted_density(mdp, pi, initial=np.ones(3) / 3)
    with pytest.raises(ValueError, match=r"initial\[0\] is -0.5, expected >= 0"):
        fs.discounted_density(mdp, pi, initial=np.array([-0.5, 1.5, 0, 0, 0]))


def test_density_norm_does_not_overflow_near_the_float_range():
    from fourier_sac.densities import density_norm

    n = np.array([[0.25, 0.75]])
    x = np.array([[3.0, -4.0]])
    for scale in (1.0, 1e300, 1e-300):
        exact = scale * np.sqrt(0.25 * 9 + 0.75 * 16)
        assert density_norm(scale * x, n) == pytest.approx(exact, rel=1e-15)
    assert density_norm(np.zeros((1, 2)), n) == 0.0
    assert density_norm(np.array([[np.inf, 1.0]]), n) == np.inf
