"""Target constructors: the policy-adaptive sinc and Gaussian targets and the spec parser."""

import numpy as np
import pytest

import fourier_sac as fs
from fourier_sac.targets import FILTER_STD_MAX, FILTER_STD_MIN, TARGET_SPECS, Target


@pytest.fixture
def policies():
    mdp = fs.garnet(6, 16, rng=0)
    sharp = fs.soft_value_iteration(mdp, 0.05).policy
    return mdp, sharp, fs.uniform_policy(6, 16)


@pytest.mark.parametrize("grid", ["periodic", "interval"])
def test_sinc_is_the_sinc_filter_at_the_clipped_policy_std(policies, grid):
    _, pi, _ = policies
    std = np.clip(fs.policy_std(pi, grid), FILTER_STD_MIN, FILTER_STD_MAX)
    for normalize in (True, False):
        t = Target.sinc(pi, grid, 3, normalize=normalize)
        assert t.kind == "filtered" and t.name == "sinc K=3"
        np.testing.assert_array_equal(
            t.filter, fs.sinc_filter(16, std, 3, grid=grid, normalize=normalize))
    assert Target.sinc(pi, grid, 2, label="s").name == "s"


def test_filter_std_caps_so_taps_stay_inside_the_periodic_axis(policies):
    _, _, uniform = policies
    std = Target.filter_std(uniform, "periodic")
    assert np.all(std == FILTER_STD_MAX)             # circular std ~11.8, capped
    # the widest sinc taps then reach |delta| = 1, half the circle, and no further
    assert np.abs(fs.sinc_shifts(8, std)).max() == pytest.approx(1.0)
    assert np.all(Target.filter_std(np.eye(16)[:3], "interval") == FILTER_STD_MIN)


def test_gaussian_uses_the_same_width_as_sinc(policies):
    _, pi, _ = policies
    t = Target.gaussian(pi, "periodic")
    std = Target.filter_std(pi, "periodic")
    assert t.name == "gaussian"
    np.testing.assert_array_equal(t.filter, fs.gaussian_kernel_filter(16, std))


def test_parse_spec_builds_every_known_target(policies):
    mdp, pi, _ = policies
    ts = Target.parse_spec(" classic,bandlimited, sinc:3 ,gaussian,", pi, mdp.grid)
    assert [t.name for t in ts] == ["classic", "bandlimited", "sinc:3", "gaussian"]
    np.testing.assert_array_equal(ts[2].filter, Target.sinc(pi, mdp.grid, 3).filter)
    assert len(TARGET_SPECS) == 4


@pytest.mark.parametrize("text, message", [
    ("foo", "targets: unknown target 'foo'; known: classic, bandlimited, sinc:TAPS, gaussian"),
    ("classic,sinc", "targets: unknown target 'sinc'"),
    ("sinc:x", "targets: sinc:TAPS needs an integer TAPS >= 1, got 'sinc:x'"),
    ("sinc:0", "targets: sinc:TAPS needs an integer TAPS >= 1, got 'sinc:0'"),
    (" , ", "targets: give at least one target"),
])
def test_parse_spec_errors_name_argument_rule_and_value(policies, text, message):
    _, pi, _ = policies
    with pytest.raises(ValueError, match=message):
        Target.parse_spec(text, pi)


def test_parse_spec_names_the_argument_it_is_given(policies):
    _, pi, _ = policies
    with pytest.raises(ValueError, match="--targets: unknown target 'x'"):
        Target.parse_spec("x", pi, arg="--targets")


def test_parse_spec_needs_a_policy_only_for_filters():
    assert [t.name for t in Target.parse_spec("bandlimited")] == ["bandlimited"]
    with pytest.raises(ValueError, match="targets: 'gaussian' adapts to the policy"):
        Target.parse_spec("gaussian")


def test_repr_shows_the_filter_shape_not_the_filter():
    from conftest import assert_one_line_repr

    assert repr(Target("classic")) == "Target('classic')"
    pi = fs.uniform_policy(30, 64)
    assert_one_line_repr(Target.sinc(pi, "periodic", 3), "'filtered'", "filter=(30, 64, 64)",
                         "label=")


@pytest.fixture(params=["periodic", "interval"])
def product_policy(request):
    grid, shape = request.param, (6, 4)
    rng = np.random.default_rng(3)
    mean = rng.uniform(-1, 1, size=(5, 2))
    std = np.array([[0.05, 0.3], [0.2, 0.1], [1e-4, 0.4], [2.0, 2.0], [0.15, 0.15]])
    return grid, shape, fs.gaussian_policy(mean, std, shape, grid)


def test_product_grid_filter_std_is_the_clipped_per_axis_marginal_std(product_policy):
    grid, shape, pi = product_policy
    std = Target.filter_std(pi, grid, shape)
    assert std.shape == (5, 2)
    np.testing.assert_array_equal(
        std, np.clip(fs.policy_std(pi, grid, shape), FILTER_STD_MIN, FILTER_STD_MAX))
    assert std.min() >= FILTER_STD_MIN and std.max() <= FILTER_STD_MAX
    assert std.max() == FILTER_STD_MAX  # the wide state (std 2 on both axes) is capped


def test_product_grid_sinc_and_gaussian_targets(product_policy):
    grid, shape, pi = product_policy
    std = Target.filter_std(pi, grid, shape)
    for normalize in (True, False):
        t = Target.sinc(pi, grid, 3, normalize=normalize, action_shape=shape)
        assert t.name == "sinc K=3" and t.filter.shape == (5, 24, 24)
        np.testing.assert_array_equal(
            t.filter, fs.separable_sinc_filter(shape, std, 3, grid=grid, normalize=normalize))
    g = Target.gaussian(pi, grid, action_shape=shape)
    np.testing.assert_array_equal(g.filter, fs.gaussian_kernel_filter(shape, std, grid=grid))
    np.testing.assert_allclose(g.filter.sum(-1), 1.0, atol=1e-12)
    ts = Target.parse_spec("classic,sinc:2,gaussian", pi, grid, action_shape=shape)
    np.testing.assert_array_equal(ts[1].filter,
                                  Target.sinc(pi, grid, 2, action_shape=shape).filter)
    np.testing.assert_array_equal(ts[2].filter, g.filter)


def test_one_axis_action_shape_changes_nothing(policies):
    _, pi, _ = policies
    for grid in ("periodic", "interval"):
        np.testing.assert_array_equal(Target.sinc(pi, grid, 3, action_shape=(16,)).filter,
                                      Target.sinc(pi, grid, 3).filter)
        np.testing.assert_array_equal(Target.gaussian(pi, grid, action_shape=(16,)).filter,
                                      Target.gaussian(pi, grid).filter)


def test_action_shape_must_hold_the_policys_actions(policies):
    _, pi, _ = policies
    with pytest.raises(fs.ValidationError, match=r"action_shape \(6, 4\) holds 24 actions but "
                                                 r"the policy has 16"):
        Target.sinc(pi, "periodic", 2, action_shape=(6, 4))
    with pytest.raises(fs.ValidationError, match=r"holds 24 actions"):
        Target.parse_spec("gaussian", pi, action_shape=(6, 4))
