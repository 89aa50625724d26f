"""Soft policy iteration with exact and projected evaluators."""

import numpy as np
import pytest

import fourier_sac as fs
from fourier_sac.analysis.policy_iteration import soft_policy_iteration


@pytest.mark.parametrize("temperature", [0.1, 1.0])
def test_exact_evaluator_reaches_the_soft_optimum(temperature):
    mdp = fs.garnet(15, 8, rng=3, discount=0.95)
    spi = soft_policy_iteration(mdp, temperature)
    vi = fs.soft_value_iteration(mdp, temperature)
    assert spi.status == "converged"
    assert np.abs(spi.policy - vi.policy).max() < 1e-8
    ret = spi.history.soft_return.to_numpy()
    assert np.all(np.diff(ret) >= -1e-10)  # soft policy improvement
    assert ret[-1] == pytest.approx(mdp.initial @ vi.v, rel=1e-10)


def test_projected_evaluators_and_flags():
    mdp = fs.garnet(10, 16, rng=4)
    basis = fs.FourierBasis(16, 1, 4)
    for ev in ("classic", "bandlimited", "lowres", fs.sinc_filter(16, 0.2, 3)):
        spi = soft_policy_iteration(mdp, 0.5, ev, basis, floor=0.05, max_iter=30)
        assert spi.status in ("converged", "cycle", "max_iter")
        assert np.all(np.isfinite(spi.history.soft_return))
        assert spi.policy.min() >= 0.05 / 16 - 1e-15  # the exploration floor holds
    with pytest.raises(ValueError, match="needs a basis"):
        soft_policy_iteration(mdp, 0.5, "classic")
    with pytest.raises(ValueError, match="evaluator must be one of"):
        soft_policy_iteration(mdp, 0.5, "lowpass", basis)


def test_singular_evaluation_is_reported():
    mdp = fs.TabularMDP(np.full((2, 4, 2), 0.5), np.ones((2, 4)), 0.5)
    basis = fs.FourierBasis(4, 0, 1)
    spi = soft_policy_iteration(mdp, 0.5, 2.0 * np.eye(4), basis)
    assert spi.status == "singular"


def test_cycle_length():
    from fourier_sac.analysis.policy_iteration import cycle_length

    a, b, c = (np.eye(3)[[i]] for i in range(3))
    assert cycle_length([a, b, c, a], 1e-12) == 3
    assert cycle_length([a, b, a, b], 1e-12) == 2
    assert cycle_length([a, b, c], 1e-12) is None
    assert cycle_length([a, a], 1e-12) is None  # a fixed point is convergence, not a cycle


def test_off_policy_density_array_and_floor_validation():
    mdp, basis = fs.garnet(6, 8, 3, rng=0), fs.FourierBasis(8, 1, 3)
    off = np.random.default_rng(0).uniform(0.1, 1, (6, 8))
    spi = soft_policy_iteration(mdp, 0.5, "classic", basis, density=off)
    assert spi.status == "converged"
    with pytest.raises(ValueError, match=r"floor must lie in \[0, 1\], got -0.5"):
        soft_policy_iteration(mdp, 0.5, floor=-0.5)


def test_repr_is_one_line():
    from conftest import assert_one_line_repr, random_mdp

    res = soft_policy_iteration(random_mdp(5, 8), 0.5, "exact")
    assert_one_line_repr(res, f"status={res.status!r}", f"iterates={len(res.policies)}",
                         "n_states=5", "n_actions=8", "soft_return=")


def test_soft_policy_iteration_on_a_product_grid_reaches_the_soft_optimum():
    base = fs.garnet(6, 12, rng=3)
    mdp = fs.TabularMDP(base.transitions, base.rewards, base.discount, action_shape=(3, 4))
    vi = fs.soft_value_iteration(mdp, 0.5)
    complete = fs.FourierBasis.complete((3, 4), 1)
    for evaluator in ("exact", "classic"):
        res = soft_policy_iteration(mdp, 0.5, evaluator, complete)
        assert np.abs(res.policy - vi.policy).max() < 1e-8
