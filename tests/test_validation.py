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


_MDP = fs.garnet(7, 6, rng=0)
_PI = fs.uniform_policy(7, 6)
_BASIS = fs.FourierBasis(6, 2, 3)


def _sweep(**kw):
    args = dict(temperatures=[0.1])
    args.update(kw)
    return lambda: fs.coupling_sweep(_MDP, _BASIS, progress=False, **args)


#: (call, exception type, message) for the inputs a review found unchecked or mis-named
BAD_INPUTS = [
    (lambda: fs.TabularMDP(_MDP.transitions, _MDP.rewards + 1j, 0.9), TypeError,
     "rewards must be real, got complex values"),
    (lambda: fs.boltzmann_policy(np.zeros((7, 6)).astype(str), 1.0), TypeError,
     "q must be a numeric array, got text"),
    (lambda: fs.solve_fixed_point(_MDP, _PI.astype(object).astype(str), _BASIS, 0.1),
     TypeError, "policy must be a numeric array, got text"),
    (lambda: fs.TabularMDP(_MDP.transitions * (1 + 1e-6), _MDP.rewards, 0.9), ValueError,
     r"transitions\[0, 0\] sums to 1.000001, expected 1 \(within 1e-08\)"),
    (lambda: fs.garnet(7, 6, rng=-1), ValueError, "rng must be a seed >= 0"),
    (lambda: fs.chain_world(5, 4, rng="x"), TypeError, "rng must be an int"),
    (lambda: fs.uniform_policy(7, 0), ValueError, "n_actions must be >= 1, got 0"),
    (lambda: fs.uniform_policy(7, 6.0), TypeError, "n_actions must be an integer"),
    (lambda: fs.action_grid(6.5), TypeError, "n_actions must be an integer, got 6.5"),
    (lambda: fs.boltzmann_policy(np.zeros((7, 0)), 1.0), ValueError,
     "at least one state and one action"),
    (lambda: fs.gaussian_policy(np.zeros(7), np.full(8, 0.3), 6), ValueError,
     r"std must be a number or one per state like mean \(7,\), got shape \(8,\)"),
    (lambda: fs.entropy(-_PI), ValueError, r"policy\[0, 0\] is -0.166667, expected >= 0"),
    (lambda: fs.normalized_entropy(2 * _PI), ValueError, r"policy\[0\] sums to 2"),
    (lambda: fs.resolve_density(_MDP, _PI, "mixed", mixing=-0.1), ValueError,
     "mixing must be >= 0.0, got -0.1"),
    (lambda: fs.exact_soft_q(fs.TabularMDP(_MDP.transitions, np.full((7, 6), 1e308), 0.9),
                             _PI, 0.1), ValueError, "soft values overflow the float range"),
    (lambda: fs.soft_optimal_bellman(_MDP, 0.1, np.full((7, 6), np.nan)), ValueError,
     r"q\[0, 0\] is nan"),
    (lambda: fs.soft_value_iteration(_MDP, 0.1, q0=np.zeros((6, 7))), ValueError,
     r"q0 must have shape \(7, 6\), got \(6, 7\)"),
    (lambda: fs.soft_value_iteration(_MDP, 0.1, tol=0.0), ValueError, "tol must be > 0.0"),
    (lambda: fs.exact_soft_q({}, _PI, 0.1), TypeError, "mdp must be a TabularMDP"),
    (lambda: fs.chain_radius(np.full((3, 3), np.nan), 0.9), ValueError,
     "chain has a NaN or infinite entry"),
    (_sweep(temperatures=None, cutoffs=[1.5], policy=_PI), TypeError,
     "cutoffs must be an integer, got 1.5"),
    (_sweep(temperatures=[]), ValueError, "temperatures must be a non-empty sequence"),
    (_sweep(temperatures=0.1), ValueError, "temperatures must be a non-empty sequence"),
    (_sweep(temperatures=[-0.1]), ValueError, "temperatures must be >= 0.0"),
    (_sweep(targets="classic"), ValueError, "targets must be a non-empty list of targets"),
    (_sweep(density=[]), ValueError, "non-empty list of them, got an empty list"),
    (_sweep(workers=0), ValueError, "workers must be >= 1, got 0"),
    (_sweep(executor="x"), ValueError, "executor must be a concurrent.futures Executor"),
    (lambda: fs.coupling_sweep(lambda s: _MDP, _BASIS, [0.1], seeds=[0.7], progress=False),
     TypeError, "seeds must be an integer, got 0.7"),
    (lambda: fs.Target.parse("sinc:3", n_actions=6), ValueError,
     "'sinc:3' adapts to the policy: give policy="),
    (lambda: fs.Target.parse(None), TypeError, "got NoneType"),
    (lambda: fs.garnet(7, 6, scale=1), TypeError, "scale: not a reward option"),
    (lambda: fs.projected_system(_MDP, _PI, _BASIS, 0.1, like="x"), TypeError,
     "like must be a ProjectedSystem"),
]


@pytest.mark.parametrize(("call", "kind", "message"), BAD_INPUTS,
                         ids=[m[:40] for _, _, m in BAD_INPUTS])
def test_bad_input_gets_a_named_one_line_error(call, kind, message):
    with pytest.raises(fs.ValidationError, match=message) as err:
        call()
    assert isinstance(err.value, kind) and "\n" not in str(err.value)


def test_inputs_the_checks_still_take():
    rng = np.random.default_rng(0)
    x = rng.random((5, 64)).astype(np.float32)
    soft = x / x.sum(axis=1, keepdims=True)              # a float32 softmax: sums off 1e-7
    assert np.isfinite(fs.entropy(soft)).all() and fs.Target.sinc(soft, "periodic", 2)
    with pytest.raises(fs.ValidationError, match="x must be real, got complex values"):
        v.as_float_array(np.array([1 + 1j], dtype=object), "x")
    pi = fs.uniform_policy(7, 6)
    whole = fs.coupling_sweep(_MDP, _BASIS, cutoffs=np.linspace(0, 2, 3), policy=pi,
                              progress=False)
    assert sorted(whole.cutoff.unique()) == [0, 1, 2]
    gen = fs.coupling_sweep(_MDP, _BASIS, temperatures=(t for t in [0.5, 1.0]),
                            progress=False)
    assert sorted(gen.value.unique()) == [0.5, 1.0]
