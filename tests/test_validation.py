"""The shared validators of fourier_sac._validation: one check per rule, named messages."""

import numpy as np
import pytest

import fourier_sac as fs
from fourier_sac import _validation as v


def test_check_real_bounds_and_messages():
    assert v.check_real(1, "x", low=0.0, high=1.0) == 1.0
    assert v.check_real(np.inf, "length", low=0.0, low_open=True, finite=False) == np.inf
    with pytest.raises(ValueError, match="x must be > 0.0, got 0.0"):
        v.check_real(0.0, "x", low=0.0, low_open=True)
    with pytest.raises(ValueError, match="x must be < 1.0, got 1.0"):
        v.check_real(1.0, "x", high=1.0, high_open=True)
    with pytest.raises(ValueError, match="x must be finite, got inf"):
        v.check_real(np.inf, "x")
    with pytest.raises(ValueError, match="x must be a number, got nan"):
        v.check_real(np.nan, "x", finite=False)
    with pytest.raises(TypeError, match="x must be a real number, got True"):
        v.check_real(True, "x")


def test_grid_kind_and_distribution_checks_are_the_ones_every_module_uses():
    # one message wherever a grid is checked
    for call in (lambda: fs.action_grid(4, "circle"),
                 lambda: fs.gaussian_policy([0.0], [0.1], 4, "circle"),
                 lambda: fs.sinc_filter(4, 0.1, 2, grid="circle"),
                 lambda: fs.ou_covariance(4, 0.2, grid="circle"),
                 lambda: fs.garnet(3, 4, 2, grid="circle"),
                 lambda: fs.FourierBasis.kind_for("circle")):
        with pytest.raises(ValueError) as info:
            call()
        assert str(info.value) == "grid must be one of ('periodic', 'interval'), got 'circle'"
    with pytest.raises(ValueError, match="kind must be one of"):
        fs.FourierBasis.top_frequency(8, "dst")
    mdp = fs.garnet(4, 3, 2, rng=0)
    for call in (lambda mu: fs.TabularMDP(mdp.transitions, mdp.rewards, 0.9, mu),
                 lambda mu: fs.discounted_density(mdp, fs.uniform_policy(4, 3), mu)):
        with pytest.raises(ValueError, match="initial sums to 0.5, expected 1"):
            call(np.full(4, 0.125))
        with pytest.raises(ValueError, match=r"initial\[1\] is -0.5, expected >= 0"):
            call(np.array([1.0, -0.5, 0.25, 0.25]))


NOT_AN_MDP = r"mdp must be a TabularMDP \(or an opened .zarr store\), got dict"


def test_mdp_and_basis_checks():
    mdp = fs.garnet(4, 6, 2, rng=0)
    pi = fs.uniform_policy(4, 6)
    with pytest.raises(TypeError, match=NOT_AN_MDP):
        fs.solve_fixed_point({}, pi, fs.FourierBasis(6, 1, 2), 0.5)
    with pytest.raises(TypeError, match=NOT_AN_MDP):
        fs.analysis.dynamics.td_step_size({}, pi, fs.FourierBasis(6, 1, 2))
    with pytest.raises(ValueError, match="basis has 8 actions but the MDP has 6"):
        fs.solve_fixed_point(mdp, pi, fs.FourierBasis(8, 1, 2), 0.5)
    with pytest.raises(TypeError, match="basis must be a FourierBasis, got ndarray"):
        fs.frequency_response(np.eye(6), np.eye(6))
