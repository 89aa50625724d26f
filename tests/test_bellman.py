"""Exact soft Bellman ground truth and soft value iteration."""

import numpy as np
import pytest
from conftest import random_mdp, random_policy
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp

import fourier_sac as fs


@pytest.mark.parametrize("sparse", [False, True])
@pytest.mark.parametrize("temperature", [0.0, 0.2, 3.0])
def test_exact_soft_q_is_the_fixed_point_of_T(sparse, temperature):
    mdp = random_mdp(10, 6, rng=1, sparse=sparse, sparsity=3)
    pi = random_policy(10, 6)
    q = fs.exact_soft_q(mdp, pi, temperature)
    assert np.abs(fs.soft_bellman(mdp, pi, temperature, q) - q).max() < 1e-10


def test_soft_q_against_sa_by_sa_reference():
    """Independent check: solve the SA x SA system (I - gamma P_pi) q = r - gamma P_pi Omega."""
    mdp = random_mdp(5, 4, rng=2)
    pi = random_policy(5, 4, rng=3)
    P = mdp.transitions.reshape(20, 5)
    P_pi = (P[:, :, None] * pi[None]).reshape(20, 20)
    Omega = 0.7 * np.log(pi).ravel()
    q = np.linalg.solve(np.eye(20) - 0.9 * P_pi, mdp.rewards.ravel() - 0.9 * P_pi @ Omega)
    assert np.allclose(fs.exact_soft_q(mdp, pi, 0.7).ravel(), q, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 6), st.floats(0.0, 5.0), st.floats(0.0, 0.99), st.integers(0, 999))
def test_one_state_closed_form(A, temperature, discount, seed):
    R = np.random.default_rng(seed).standard_normal((1, A))
    mdp = fs.TabularMDP(np.ones((1, A, 1)), R, discount)
    vi = fs.soft_value_iteration(mdp, temperature)
    # temperature * logsumexp(R / temperature), written shifted so tiny temperatures
    # do not overflow (R - max R <= 0)
    with np.errstate(over="ignore"):
        z = (R - R.max()) / temperature if temperature > 0 else None
    soft = R.max() if temperature == 0 else R.max() + temperature * logsumexp(z)
    assert vi.v[0] == pytest.approx(soft / (1 - discount), rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("temperature", [0.0, 0.1, 1.0])
def test_value_iteration_methods_agree_and_solve_bellman(temperature):
    mdp = random_mdp(12, 5, rng=4, discount=0.95)
    newton = fs.soft_value_iteration(mdp, temperature, method="newton")
    value = fs.soft_value_iteration(mdp, temperature, method="value", tol=1e-11)
    assert newton.iterations < 30 < value.iterations
    assert np.abs(newton.q - value.q).max() < 1e-8
    tq = fs.soft_optimal_bellman(mdp, temperature, newton.q)
    assert np.abs(tq - newton.q).max() < 1e-9
    # the Boltzmann policy of Q* has Q* as its own soft Q
    if temperature > 0:
        q_pi = fs.exact_soft_q(mdp, newton.policy, temperature)
        assert np.abs(q_pi - newton.q).max() < 1e-8


def test_value_iteration_reports_non_convergence():
    mdp = random_mdp(5, 3, rng=0, discount=0.99)
    with pytest.raises(RuntimeError, match=r"did not converge in 3 iterations: Bellman residual"):
        fs.soft_value_iteration(mdp, 0.5, method="value", max_iter=3)


def test_repr_is_one_line_with_sizes():
    from conftest import assert_one_line_repr

    res = fs.soft_value_iteration(random_mdp(6, 9), 0.5)
    assert_one_line_repr(res, "n_states=6", "n_actions=9", f"iterations={res.iterations}",
                         "residual=", f"method={res.method!r}")
