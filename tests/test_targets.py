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
    ("foo", "targets: unknown target 'foo'; known: classic, bandlimited, sinc:K, gaussian"),
    ("classic,sinc", "targets: unknown target 'sinc'"),
    ("sinc:x", "targets: sinc:K needs an integer K >= 1, got 'sinc:x'"),
    ("sinc:0", "targets: sinc:K needs an integer K >= 1, got 'sinc:0'"),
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
