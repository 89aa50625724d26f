"""Environments of the deep runner: reward noise statistics and the tabular MDP lift."""

import numpy as np
import pytest
import scipy.sparse as sp

pytest.importorskip("torch")
gym = pytest.importorskip("gymnasium")

from fourier_sac.deep.config import SACConfig  # noqa: E402
from fourier_sac.deep.envs import (  # noqa: E402
    CorrelatedOUField,
    SelfCorrelatedRewardNoise,
    TabularMDPEnv,
    grid_interpolation,
    make_env,
)
from fourier_sac.mdp import TabularMDP  # noqa: E402


# ------------------------------------------------------------ reward noise
def _simulate(field, T):
    out = np.empty((T,) + field.values.shape)
    for t in range(T):
        out[t] = field.values
        field.advance()
    return out


def test_noise_field_correlations_in_time_and_across_the_grid():
    """Sample moments against the model, within 5 standard errors.

    T = 20 000 correlated draws. Standard errors (large-T, Gaussian AR(1) series):
    lag-1 autocorrelation rho: sqrt((1 - rho^2) / T) = 0.0056; cross-correlation c of two
    series sharing the AR(1) time structure (Bartlett): (1 - c^2) sqrt((1 + rho^2) /
    ((1 - rho^2) T)) <= 0.011; variance, relative: sqrt(2 (1 + rho^2) / ((1 - rho^2) T))
    = 0.015. The bounds below are 5 of those.
    """
    T, theta, length, std = 20_000, 0.5, 0.5, 2.0
    field = CorrelatedOUField(9, 1, std=std, length=length, theta=theta, rng=123)
    x = _simulate(field, T)  # (T, 9)
    rho = np.exp(-theta)
    se_rho = np.sqrt((1 - rho**2) / T)
    infl = np.sqrt((1 + rho**2) / ((1 - rho**2) * T))
    # stationary variance at every grid point
    np.testing.assert_allclose(x.var(axis=0) / std**2, 1.0, atol=5 * np.sqrt(2) * infl)
    # in time: lag-1 and lag-2 autocorrelations exp(-theta m)
    for lag in (1, 2):
        for g in (0, 4, 8):
            r = np.corrcoef(x[:-lag, g], x[lag:, g])[0, 1]
            assert abs(r - rho**lag) < 5 * se_rho * lag, (lag, g, r)
    # across the grid (spacing 0.25): exp(-|x - x'| / length)
    coords = np.linspace(-1, 1, 9)
    C = np.corrcoef(x.T)
    for i, j in [(0, 1), (3, 4), (4, 6), (0, 4), (0, 8)]:
        c = np.exp(-abs(coords[i] - coords[j]) / length)
        assert abs(C[i, j] - c) < 5 * (1 - c**2) * infl + 1e-3, (i, j, C[i, j], c)


def test_noise_field_is_separable_in_two_dimensions():
    T, length = 20_000, 0.8
    field = CorrelatedOUField(3, 2, std=1.0, length=length, theta=2.0, rng=5)
    x = _simulate(field, T).reshape(T, 9)  # point (i, j) -> 3 i + j, spacing 1
    C = np.corrcoef(x.T)
    # L1 distance: one step diagonally is distance 2
    for (a, b), dist in [((0, 1), 1.0), ((0, 4), 2.0), ((0, 8), 4.0), ((2, 6), 4.0)]:
        c = np.exp(-dist / length)
        rho = np.exp(-2.0)
        infl = np.sqrt((1 + rho**2) / ((1 - rho**2) * T))
        assert abs(C[a, b] - c) < 5 * (1 - c**2) * infl + 1e-3, (a, b, C[a, b], c)


def test_noise_field_is_seeded_and_restorable():
    a = CorrelatedOUField(5, 2, std=1.0, length=0.3, theta=0.1, rng=9)
    b = CorrelatedOUField(5, 2, std=1.0, length=0.3, theta=0.1, rng=9)
    a.advance()
    b.advance()
    np.testing.assert_array_equal(a.values, b.values)
    state = a.get_state()
    a.advance()
    b.set_state(state)
    b.advance()
    np.testing.assert_array_equal(a.values, b.values)


def test_noise_field_rejects_bad_arguments():
    with pytest.raises(ValueError, match="length must be > 0, got 0"):
        CorrelatedOUField(5, 1, std=1.0, length=0.0, theta=0.1)
    with pytest.raises(ValueError, match="n_points \\*\\* n_dims must be <= "):
        CorrelatedOUField(50, 17, std=1.0, length=0.5, theta=0.1)


def test_wrapper_adds_the_nearest_grid_value_and_advances_at_reset():
    env = SelfCorrelatedRewardNoise(make_env(SACConfig()), std=3.0, n_points=5, length=0.5,
                                    theta=0.2, rng=0)
    clean = make_env(SACConfig())
    env.reset(seed=1)
    clean.reset(seed=1)
    first = env.field.values.copy()
    for a in (-1.0, -0.9, -0.3, 0.2, 0.74, 1.0):
        action = np.array([a], dtype=np.float32)
        _, r, *_ , info = env.step(action)
        _, r0, *_ = clean.step(action)
        nearest = int(np.rint((a + 1) / 2 * 4))  # grid -1, -0.5, 0, 0.5, 1
        assert info["reward_noise"] == pytest.approx(first[nearest])
        assert r == pytest.approx(r0 + first[nearest])
    np.testing.assert_array_equal(env.field.values, first)  # constant within an episode
    env.reset()
    assert not np.allclose(env.field.values, first)


def test_make_env_adds_noise_to_training_but_not_to_evaluation():
    cfg = SACConfig(reward_noise=1.0, noise_grid=5)
    assert isinstance(make_env(cfg), SelfCorrelatedRewardNoise)
    assert not isinstance(make_env(cfg, evaluation=True), SelfCorrelatedRewardNoise)


# ------------------------------------------------------- tabular MDP lift
def _mdp(S=4, A=6, grid="periodic", sparse=False, seed=0):
    rng = np.random.default_rng(seed)
    P = rng.random((S, A, S)) ** 3
    P /= P.sum(axis=2, keepdims=True)
    R = rng.normal(size=(S, A))
    mdp = TabularMDP(P, R, 0.9, grid=grid)
    return mdp.to_sparse() if sparse else mdp


@pytest.mark.parametrize("grid", ["periodic", "interval"])
@pytest.mark.parametrize("sparse", [False, True])
def test_lift_equals_the_tabular_model_at_grid_points(grid, sparse):
    mdp = _mdp(grid=grid, sparse=sparse)
    dense = mdp.to_dense()
    env = TabularMDPEnv(mdp)
    for s in range(mdp.n_states):
        for a, x in enumerate(mdp.actions):
            assert env.expected_reward(s, x) == mdp.rewards[s, a]
            np.testing.assert_array_equal(env.transition_probs(s, x), dense.transitions[s, a])
            np.testing.assert_array_equal(env.grid_weights(x), np.eye(mdp.n_actions)[a])


@pytest.mark.parametrize("grid", ["periodic", "interval"])
def test_lift_interpolates_between_grid_points(grid):
    mdp = _mdp(grid=grid)
    env = TabularMDPEnv(mdp)
    x = mdp.actions
    A = mdp.n_actions
    for a in range(A - 1):
        for t in (0.25, 0.5, 0.9):
            xt = (1 - t) * x[a] + t * x[a + 1]
            for s in range(mdp.n_states):
                assert env.expected_reward(s, xt) == pytest.approx(
                    (1 - t) * mdp.rewards[s, a] + t * mdp.rewards[s, a + 1])
                np.testing.assert_allclose(
                    env.transition_probs(s, xt),
                    (1 - t) * mdp.transitions[s, a] + t * mdp.transitions[s, a + 1])
    if grid == "periodic":  # the last cell wraps from x_{A-1} to x_0 = -1 (= +1)
        xt = x[-1] + 0.5 * (2.0 / A)
        np.testing.assert_allclose(env.grid_weights(xt), np.eye(A)[[A - 1, 0]].sum(0) / 2)
        np.testing.assert_array_equal(env.grid_weights(1.0), np.eye(A)[0])
    else:  # beyond the outer cell centres: the end point
        np.testing.assert_array_equal(env.grid_weights(-1.0), np.eye(A)[0])
        np.testing.assert_array_equal(env.grid_weights(1.0), np.eye(A)[-1])
    w = env.grid_weights(np.linspace(-1, 1, 11))
    assert w.shape == (11, A) and np.allclose(w.sum(1), 1)


def test_lift_samples_the_interpolated_transition_law():
    """Empirical next-state frequencies within 5 binomial standard errors."""
    mdp = _mdp(S=3, A=4)
    env = TabularMDPEnv(mdp, episode_length=10**9)
    env.reset(seed=0)
    s, x, n = 1, float(np.float32(-0.3)), 20_000
    counts = np.zeros(mdp.n_states)
    rewards = set()
    for _ in range(n):
        env.state = s
        obs, r, term, trunc, info = env.step(np.array([x], dtype=np.float32))
        counts[info["state"]] += 1
        assert obs[info["state"]] == 1.0 and obs.sum() == 1.0
        rewards.add(r)
        assert not term and not trunc
    p = env.transition_probs(s, x)
    assert np.all(np.abs(counts / n - p) < 5 * np.sqrt(p * (1 - p) / n) + 1e-12)
    assert rewards == {env.expected_reward(s, x)}


def test_lift_truncates_episodes_and_starts_from_the_initial_law():
    mdp = TabularMDP(_mdp().transitions, _mdp().rewards, 0.9, initial=[0, 0, 1.0, 0])
    env = TabularMDPEnv(mdp, episode_length=3)
    obs, info = env.reset(seed=0)
    assert info["state"] == 2 and obs.tolist() == [0, 0, 1, 0]
    flags = [env.step(np.zeros(1))[3] for _ in range(3)]
    assert flags == [False, False, True]
    assert env.observation_space.shape == (4,) and env.action_space.shape == (1,)


def test_grid_interpolation_rejects_unknown_grid():
    with pytest.raises(ValueError, match="grid must be 'periodic' or 'interval', got 'x'"):
        grid_interpolation(0.0, 4, "x")


def test_make_env_loads_a_saved_tabular_mdp(tmp_path):
    mdp = _mdp()
    mdp.save(tmp_path / "m.npz")
    env = make_env(SACConfig(env=f"tabular:{tmp_path / 'm.npz'}", max_episode_steps=7))
    assert isinstance(env, TabularMDPEnv) and env.episode_length == 7
    np.testing.assert_array_equal(env.mdp.rewards, mdp.rewards)
    assert sp.issparse(mdp.to_sparse().transitions)


def test_make_env_rejects_discrete_actions():
    with pytest.raises(ValueError, match="must have a 1-D Box action space"):
        make_env(SACConfig(env="CartPole-v1"))


# ------------------------------------------------- the lift on product grids
def _mdp_nd(shape=(4, 3), S=3, seed=0, grid="periodic", sparse=False):
    import fourier_sac as fs

    mdp = fs.garnet(S, shape, min(S, 3), grid=grid, reward="rough", rng=seed)
    return mdp.to_sparse() if sparse else mdp


@pytest.mark.parametrize("grid", ["periodic", "interval"])
def test_product_interpolation_is_the_one_axis_rule_per_axis(grid):
    rng = np.random.default_rng(0)
    x = rng.uniform(-1.2, 1.2, size=(50, 3))
    x[:5] = [[-1, 1, 0]] * 5
    shape = (4, 1, 5)
    lo, hi, w = grid_interpolation(x, shape, grid)
    assert lo.shape == hi.shape == w.shape == (50, 3)
    for i, n in enumerate(shape):
        for got, want in zip((lo[:, i], hi[:, i], w[:, i]), grid_interpolation(x[:, i], n, grid),
                             strict=True):
            np.testing.assert_array_equal(got, want)
    # a one-axis tuple is the int rule with a trailing axis
    for got, want in zip(grid_interpolation(x[:, :1], (4,), grid),
                         grid_interpolation(x[:, 0], 4, grid), strict=True):
        np.testing.assert_array_equal(got[:, 0], want)
    with pytest.raises(ValueError, match=r"x must have a last axis of 3 .* got shape \(50, 2\)"):
        grid_interpolation(x[:, :2], shape, grid)


@pytest.mark.parametrize("grid", ["periodic", "interval"])
@pytest.mark.parametrize("shape", [(4, 3), (2, 3, 2)])
def test_product_weights_are_the_products_of_the_axis_weights(grid, shape):
    mdp = _mdp_nd(shape, grid=grid)
    env = TabularMDPEnv(mdp)
    assert env.action_space.shape == (len(shape),) and env.n_action_dims == len(shape)
    x = np.random.default_rng(1).uniform(-1, 1, size=(40, len(shape)))
    w = env.grid_weights(x)
    assert w.shape == (40, mdp.n_actions)
    axis_w = [TabularMDPEnv(_mdp_nd((n,), grid=grid)).grid_weights(x[:, i])
              for i, n in enumerate(shape)]
    want = axis_w[0]
    for wi in axis_w[1:]:
        want = np.einsum("na,nb->nab", want, wi).reshape(len(x), -1)
    np.testing.assert_allclose(w, want, rtol=0, atol=1e-15)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-14)
    index, weight = env.corners(x)
    assert index.shape == weight.shape == (40, 2 ** len(shape))


@pytest.mark.parametrize("grid", ["periodic", "interval"])
@pytest.mark.parametrize("sparse", [False, True])
def test_product_lift_equals_the_tabular_model_at_grid_points(grid, sparse):
    mdp = _mdp_nd((4, 3), S=4, grid=grid, sparse=sparse)
    dense = mdp.to_dense()
    env = TabularMDPEnv(mdp)
    for a, x in enumerate(mdp.actions):
        np.testing.assert_array_equal(env.grid_weights(x), np.eye(mdp.n_actions)[a])
        for s in range(mdp.n_states):
            assert env.expected_reward(s, x) == mdp.rewards[s, a]
            np.testing.assert_array_equal(env.transition_probs(s, x), dense.transitions[s, a])


def test_product_lift_interpolates_bilinearly():
    mdp = _mdp_nd((4, 3), S=3, grid="interval")
    env = TabularMDPEnv(mdp)
    ax0, ax1 = mdp.actions[::3, 0], mdp.actions[:3, 1]
    P = mdp.transitions.reshape(3, 4, 3, 3)
    R = mdp.rewards.reshape(3, 4, 3)
    for t, u in [(0.25, 0.5), (0.9, 0.1)]:
        x = [(1 - t) * ax0[1] + t * ax0[2], (1 - u) * ax1[0] + u * ax1[1]]
        c = np.array([[(1 - t) * (1 - u), (1 - t) * u], [t * (1 - u), t * u]])
        for s in range(3):
            assert env.expected_reward(s, x) == pytest.approx((c * R[s, 1:3, 0:2]).sum())
            np.testing.assert_allclose(env.transition_probs(s, x),
                                       np.einsum("ab,abt->t", c, P[s, 1:3, 0:2]))


def test_product_lift_samples_the_interpolated_transition_law():
    mdp = _mdp_nd((4, 3), S=3, seed=2)
    env = TabularMDPEnv(mdp, episode_length=10**9)
    env.reset(seed=0)
    s, x, n = 1, np.array([-0.3, 0.2], dtype=np.float32), 20_000
    counts = np.zeros(mdp.n_states)
    rewards = set()
    for _ in range(n):
        env.state = s
        obs, r, term, trunc, info = env.step(x)
        counts[info["state"]] += 1
        rewards.add(r)
    p = env.transition_probs(s, x.astype(float))
    assert np.all(np.abs(counts / n - p) < 5 * np.sqrt(p * (1 - p) / n) + 1e-12)
    assert rewards == {env.expected_reward(s, x.astype(float))}
    with pytest.raises(ValueError, match=r"action must have 2 coordinates .* got 3"):
        env.step(np.zeros(3))


def test_one_axis_action_shape_is_the_one_axis_lift():
    mdp = _mdp()
    same = TabularMDP(mdp.transitions, mdp.rewards, 0.9, action_shape=(mdp.n_actions,))
    a, b = TabularMDPEnv(mdp), TabularMDPEnv(same)
    assert a.action_space == b.action_space and b.action_space.shape == (1,)
    a.reset(seed=3), b.reset(seed=3)
    for x in np.linspace(-1, 1, 7):
        act = np.array([x], dtype=np.float32)
        (oa, *ra), (ob, *rb) = a.step(act), b.step(act)
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb


def test_make_env_lifts_a_product_grid_mdp(tmp_path):
    mdp = _mdp_nd((4, 4), S=5)
    mdp.save(tmp_path / "m.npz")
    env = make_env(SACConfig(env=f"tabular:{tmp_path / 'm.npz'}", max_episode_steps=5,
                             reward_noise=0.5))
    assert env.action_space.shape == (2,)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (5,)
    _, r, *_, info = env.step(np.zeros(2, dtype=np.float32))
    assert np.isfinite(r) and "reward_noise" in info


def test_short_sac_run_on_a_product_grid_lift(tmp_path):
    from fourier_sac.deep import Trainer, preset

    path = tmp_path / "m.npz"
    _mdp_nd((4, 4), S=4, seed=1).save(path)
    for taps in (0, 2):
        cfg = preset("fast", env=f"tabular:{path}", steps=300, learning_starts=100,
                     batch_size=32, hidden=16, max_episode_steps=20, filter_taps=taps,
                     discount=0.8, seed=0)
        trainer = Trainer(cfg)
        trainer.run()
        assert trainer.env.action_space.shape == (2,)
        acts = trainer.buffer.actions[:len(trainer.buffer)]
        assert acts.shape == (300, 2) and np.abs(acts).max() <= 1.0
