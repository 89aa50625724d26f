"""The band-limiting filter on the target critics: weights, shifts, batched evaluation."""

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("gymnasium")

from fourier_sac.deep.config import SACConfig  # noqa: E402
from fourier_sac.deep.filter import filter_taps, filtered_value, filtered_value_loop  # noqa: E402
from fourier_sac.deep.sac import SACAgent  # noqa: E402


@pytest.mark.parametrize("K", [2, 3, 4])
@pytest.mark.parametrize("n_dims", [1, 3])
def test_weights_are_normalised_sinc(K, n_dims):
    unit, w = filter_taps(K, n_dims)
    # zero-weight end taps skipped, the N_A centre taps merged into one
    assert unit.shape == (1 + 2 * n_dims * (K - 1), n_dims)
    assert w.sum() == pytest.approx(1.0, abs=1e-12)
    assert (w > 0).all()
    raw = np.array([np.sinc(k / K) for k in range(-K + 1, K)])
    per_dim = raw / (raw.sum() + 0.0)  # the end taps are exactly 0
    # centre tap
    assert np.all(unit[0] == 0) and w[0] == pytest.approx(per_dim[K - 1])
    # each off-centre tap: shift 2k/K (units of sigma) on one axis, weight sinc(k/K)/(N_A W)
    for row, wt in zip(unit[1:], w[1:], strict=True):
        (axis,) = np.flatnonzero(row)
        k = row[axis] * K / 2
        assert k == pytest.approx(round(k)) and 0 < abs(k) < K
        assert wt == pytest.approx(np.sinc(k / K) / raw.sum() / n_dims)


@pytest.mark.parametrize("K", [2, 3, 5])
def test_weights_are_the_tabular_filters_weights(K):
    """One definition of the paper's weights: the deep filter's are fourier_sac.sinc_weights."""
    from fourier_sac.filters import sinc_weights

    w_tab = sinc_weights(K)
    unit, w = filter_taps(K, 1)
    k = np.rint(unit[:, 0] * K / 2).astype(int)
    np.testing.assert_array_equal(w, w_tab[K + k])


def test_weights_match_the_core_filters_module():
    filters = pytest.importorskip("fourier_sac.filters")
    for K in (2, 3, 4):
        _, w = filter_taps(K, 1)
        core = filters.sinc_weights(K)  # (2K+1,), ends 0
        np.testing.assert_allclose(w[0], core[K])
        inner = core[1:-1][np.arange(2 * K - 1) != K - 1]  # without the ends and the centre
        np.testing.assert_allclose(np.sort(w[1:]), np.sort(inner))


def test_shifts_are_the_papers_deltas():
    # delta_k = (k/K) pi / w_cutoff, w_cutoff = pi / (2 sigma): k = K reaches 2 sigma
    K, sigma = 4, np.array([0.3])
    unit, _ = filter_taps(K, 1)
    w_cutoff = math.pi / (2 * sigma[0])
    expected = sorted((k / K) * math.pi / w_cutoff for k in range(-K + 1, K))
    np.testing.assert_allclose(sorted(unit[:, 0] * sigma[0]), expected, atol=1e-12)


def test_zero_taps_is_plain_sac():
    unit, w = filter_taps(0, 2)
    assert unit.shape == (1, 2) and np.all(unit == 0) and w.tolist() == [1.0]


def _random_critic(obs_dim, act_dim, seed=0):
    g = torch.Generator().manual_seed(seed)
    W1 = torch.randn(2, obs_dim + act_dim, 8, generator=g, dtype=torch.float64)
    W2 = torch.randn(2, 8, 1, generator=g, dtype=torch.float64)

    def q(obs, act):  # (M, o), (M, d) -> (2, M), a nonlinear function of the action
        x = torch.cat([obs, act], -1)
        return torch.bmm(torch.sin(3 * torch.bmm(x.expand(2, *x.shape), W1)), W2)[..., 0]

    def q_one(o, a):  # one state-action -> (2,)
        out = q(torch.as_tensor(o)[None], torch.as_tensor(a)[None])
        return out[:, 0].numpy()

    return q, q_one


@pytest.mark.parametrize("K", [0, 2, 3, 4])
@pytest.mark.parametrize("n_dims", [1, 2, 3])
def test_batched_evaluation_matches_plain_loop(K, n_dims):
    rng = np.random.default_rng(K + 10 * n_dims)
    B, obs_dim = 7, 3
    obs = rng.normal(size=(B, obs_dim))
    u = rng.normal(size=(B, n_dims)) * 1.5
    std = np.exp(rng.uniform(-3, 1, size=(B, n_dims)))
    q, q_one = _random_critic(obs_dim, n_dims, seed=K)
    unit, w = (torch.as_tensor(x) for x in filter_taps(K, n_dims))
    calls = []

    def counted(o, a):
        calls.append(a.shape[0])
        return q(o, a)

    got = filtered_value(counted, torch.as_tensor(obs), torch.as_tensor(u), torch.as_tensor(std),
                         unit, w)
    ref = filtered_value_loop(q_one, obs, u, std, K)
    assert got.shape == (2, B)
    np.testing.assert_allclose(got.numpy(), ref, rtol=1e-10, atol=1e-10)
    # one forward pass over every shifted action
    n_taps = 1 if K == 0 else 1 + 2 * n_dims * (K - 1)
    assert calls == [B * n_taps]


def test_filter_has_unit_dc_gain_and_keeps_actions_inside_the_box():
    seen = []

    def q(obs, act):
        seen.append(act.clone())
        return torch.full((2, act.shape[0]), 5.0, dtype=act.dtype)

    unit, w = (torch.as_tensor(x) for x in filter_taps(4, 2))
    u = torch.tensor([[3.0, -3.0]], dtype=torch.float64)
    out = filtered_value(q, torch.zeros(1, 1, dtype=torch.float64), u,
                         torch.full((1, 2), 7.0, dtype=torch.float64), unit, w)
    assert torch.allclose(out, torch.full((2, 1), 5.0, dtype=torch.float64))
    assert seen[0].abs().max() < 1.0  # shifts of +-14 in pre-squash space stay in (-1, 1)


def test_agent_target_uses_the_filter_and_the_min_of_the_twin_critics():
    cfg = SACConfig(hidden=8, filter_taps=3, seed=0, autotune=False, alpha=0.1)
    agent = SACAgent(3, 1, cfg)
    B = 5
    reward, next_obs, term = torch.ones(B), torch.randn(B, 3), torch.tensor([0, 0, 0, 0, 1.0])
    state = agent.generator.get_state()
    y = agent.target_q(reward, next_obs, term)
    # recompute by hand with the same actor noise
    agent.generator.set_state(state)
    a, u, logp, std = agent.actor.sample(next_obs, agent.generator)
    filt = filtered_value(agent.critic_target, next_obs, u, std, agent.unit, agent.taps_weights)
    v = filt.min(0).values - 0.1 * logp
    expected = reward + cfg.discount * (1 - term) * v
    assert torch.allclose(y, expected)
    assert y[-1] == 1.0  # terminal transitions do not bootstrap
    # and the filter changed the target compared with the plain critic at a'
    plain = agent.critic_target(next_obs, a).min(0).values - 0.1 * logp
    assert not torch.allclose(v, plain)


def test_filter_taps_is_the_numpy_filters_definition():
    """One definition, in the torch-free fourier_sac.filters, re-exported here."""
    import fourier_sac as fs
    from fourier_sac import filters

    assert filter_taps is filters.filter_taps is fs.filter_taps
    for K, n_dims in ((2, 1), (3, 2), (4, 3)):
        unit_raw, raw = filter_taps(K, n_dims, normalize=False)
        unit, w = filter_taps(K, n_dims)
        np.testing.assert_array_equal(unit_raw, unit)
        # the paper's raw weights: the N_A merged centre taps weigh 1 each, the rest sinc
        assert raw[0] == n_dims
        np.testing.assert_allclose(raw[1:], np.sinc(unit[1:].sum(1) / 2), rtol=1e-15)
        np.testing.assert_allclose(raw / raw.sum(), w, rtol=1e-14)


@pytest.mark.parametrize("bad, pattern", [
    ((-1, 2), r"taps must be >= 0, got -1"),
    ((2, 0), r"n_dims must be >= 1, got 0"),
    ((2.5, 1), r"taps must be an integer, got 2\.5"),
])
def test_filter_taps_rejects_bad_arguments(bad, pattern):
    from fourier_sac.errors import ValidationError

    with pytest.raises(ValidationError, match=pattern):
        filter_taps(*bad)


@pytest.mark.parametrize("n_dims", [1, 3])
@pytest.mark.parametrize("layers", [0, 1, 2])
def test_twin_critic_taps_pass_equals_the_repeated_forward(n_dims, layers):
    """``TwinCritic.forward_taps`` (first layer's state part shared by the taps, later
    layers in place) is ``forward`` on the states repeated once per tap."""
    from fourier_sac.deep.sac import TwinCritic

    torch.manual_seed(n_dims + layers)
    critic = TwinCritic(4, n_dims, hidden=16, layers=layers).double()
    B, T = 6, 5
    obs = torch.randn(B, 4, dtype=torch.float64)
    actions = torch.rand(B, T, n_dims, dtype=torch.float64) * 2 - 1
    got = critic.forward_taps(obs, actions)
    ref = critic(obs[:, None].expand(B, T, 4).reshape(B * T, 4),
                 actions.reshape(B * T, n_dims)).reshape(2, B, T)
    assert got.shape == (2, B, T)
    torch.testing.assert_close(got, ref, rtol=1e-12, atol=1e-12)
    # the filter takes that path without gradients, and still equals the paper's loop
    u = torch.randn(B, n_dims, dtype=torch.float64)
    std = torch.rand(B, n_dims, dtype=torch.float64) + 0.1
    unit, w = (torch.as_tensor(x) for x in filter_taps(3, n_dims))
    with torch.no_grad():
        fast = filtered_value(critic, obs, u, std, unit, w)
    ref = filtered_value_loop(lambda o, a: critic(torch.as_tensor(o)[None],
                                                  torch.as_tensor(a)[None])[:, 0].detach(),
                              obs.numpy(), u.numpy(), std.numpy(), 3)
    np.testing.assert_allclose(fast.numpy(), ref, rtol=1e-10, atol=1e-10)
