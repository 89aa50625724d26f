"""The linear-critic SAC on a tabular lift lands on its predicted fixed point."""

from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import fourier_sac as fs  # noqa: E402
from fourier_sac.deep import SACConfig, Trainer  # noqa: E402
from fourier_sac.deep.bridge import (  # noqa: E402
    actor_on_grid,
    agent_target,
    buffer_gram,
    linear_crosscheck,
    linear_fixed_point,
)
from fourier_sac.deep.crosscheck import critic_on_grid, policy_on_grid  # noqa: E402
from fourier_sac.deep.envs import TabularMDPEnv  # noqa: E402
from fourier_sac.deep.sac import FourierLinearCritic, SACAgent  # noqa: E402


def _config(path, **kw):
    base = dict(env=f"tabular:{path}", critic="fourier-linear", cutoff=2, alpha=0.2,
                autotune=False, freeze_actor=True, hidden=32, batch_size=256, q_lr=0.02,
                lr_decay=True, learning_starts=1000, checkpoint_every=0, discount=0.8)
    base.update(kw)
    return SACConfig(**base)


@pytest.fixture(scope="module")
def garnet_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("bridge") / "garnet.npz"
    fs.garnet(6, 16, rng=0, discount=0.8).save(path)
    return path


@pytest.mark.parametrize("shape, grid", [(16, "periodic"), (12, "interval"),
                                         ((4, 5), "periodic"), ((4, 3), "interval")])
def test_linear_critic_is_phi_omega_on_the_grid_and_interpolates_between(shape, grid):
    mdp = fs.garnet(3, shape, 2, rng=1, grid=grid)
    basis = fs.FourierBasis.complete(mdp.action_shape if mdp.n_action_dims > 1
                                     else mdp.n_actions, 1, fs.FourierBasis.kind_for(grid))
    critic = FourierLinearCritic(mdp, basis)
    with torch.no_grad():
        critic.omega.copy_(torch.randn(critic.omega.shape))
    table = critic.table().detach().numpy()
    agent = type("A", (), {"critic": critic})()
    on_grid = critic_on_grid(agent, mdp, reduce="both")
    np.testing.assert_allclose(on_grid, table, atol=1e-5)
    # between grid points: the lift's interpolation weights, computed by numpy
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, (50, mdp.n_action_dims))
    s = rng.integers(0, 3, 50)
    w = TabularMDPEnv(mdp).grid_weights(x[:, 0] if mdp.n_action_dims == 1 else x)
    want = np.einsum("ma,nma->nm", w, table[:, s, :])
    got = critic(torch.eye(3)[s], torch.as_tensor(x, dtype=torch.float32)).detach().numpy()
    np.testing.assert_allclose(got, want, atol=1e-5)


def test_linear_fixed_point_with_a_diagonal_gram_is_the_projected_fixed_point():
    """With W_s = diag(n_s) the lift's equation is solve_fixed_point's (an independent,
    structured solver), for the classic, ideal low-pass and a filtered target; the actor's
    differential entropy enters as a reward bonus."""
    mdp = fs.garnet(5, 12, rng=2, discount=0.85)
    basis = fs.FourierBasis(12, 2, 4)
    pi = fs.boltzmann_policy(mdp.rewards, 0.4)
    n = fs.stationary_density(mdp, pi)
    H = fs.sinc_filter(12, 0.2, 3)
    entropy = np.random.default_rng(3).uniform(0.5, 1.5, 5)
    bonus_mdp = fs.TabularMDP(mdp.transitions, mdp.rewards + 0.85 * 0.3 * mdp.expect_next(
        entropy), 0.85, grid=mdp.grid)
    gram = np.stack([np.diag(n[s] / n[s].sum()) for s in range(5)])
    for target in ("classic", "bandlimited", H):
        ours = linear_fixed_point(mdp, basis, gram, pi, entropy, 0.3, target)
        ref = fs.solve_fixed_point(bonus_mdp, pi, basis, 0.0, target, density=n).omega
        np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-10)


def test_actor_quadrature_matches_monte_carlo(garnet_file):
    mdp = fs.TabularMDP.load(garnet_file)
    cfg = _config(garnet_file, filter_taps=3, seed=4)
    agent = SACAgent(mdp.n_states, 1, cfg, mdp=mdp)
    grid = actor_on_grid(agent, mdp)
    mc, mc_entropy = policy_on_grid(agent, mdp, n_samples=200_000, seed=1)
    np.testing.assert_allclose(grid["policy"], mc, atol=5e-3)   # MC error ~ 1e-3
    np.testing.assert_allclose(grid["entropy"], mc_entropy, atol=1e-2)
    np.testing.assert_allclose(grid["policy"].sum(1), 1.0, atol=1e-12)
    # pi^T H is the filtered next-state weights, rows of H sum to one
    H = grid["filter"]
    np.testing.assert_allclose(np.einsum("sa,sab->sb", grid["policy"], H), grid["filtered"],
                               atol=1e-12)
    np.testing.assert_allclose(H.sum(-1), 1.0, atol=1e-9)
    # the filtered weights by Monte Carlo through the agent's own filtered_value
    from fourier_sac.deep.filter import filtered_value

    g = torch.Generator().manual_seed(5)
    obs = torch.eye(mdp.n_states).repeat_interleave(100_000, 0)
    with torch.no_grad():
        _, u, _, std = agent.actor.sample(obs, g)
    lift = TabularMDPEnv(mdp)

    def q_fn(o, a):  # the grid weights, as "critics": one per grid action
        w = lift.grid_weights(a.double().numpy()[:, 0])
        return torch.as_tensor(w.T)

    fv = filtered_value(q_fn, obs, u, std, agent.unit, agent.taps_weights.double())
    mc_filtered = fv.numpy().T.reshape(mdp.n_states, 100_000, -1).mean(1)
    np.testing.assert_allclose(grid["filtered"], mc_filtered, atol=5e-3)
    target = agent_target(type("T", (), {"config": cfg, "agent": agent,
                                         "env": TabularMDPEnv(mdp)})())
    assert target.filter.shape == (6, 16, 16)


def _run(path, taps, seed):
    df = linear_crosscheck(_config(path, filter_taps=taps, steps=20_000, seed=seed),
                           every=5000)
    return taps, seed, df


@pytest.fixture(scope="module")
def runs(garnet_file):
    # (one seed per variant, a different one for each: two seeds covered at half the cost
    # of all four combinations)
    jobs = [(garnet_file, taps, seed) for taps, seed in ((0, 0), (3, 1))]
    with ProcessPoolExecutor(2) as pool:
        return list(pool.map(_run, *zip(*jobs, strict=True)))


def test_frozen_linear_critic_converges_to_its_predicted_fixed_point(runs):
    """Plain and band-limited (sinc K = 3) agents, 20 000 steps on a 6-state, 16-action
    Garnet with discount 0.8: within 5 % of the fixed point of their own target under the
    buffer's moments, shrinking with steps, and farther from the other target's."""
    for taps, seed, df in runs:
        first, last = df.iloc[0], df.iloc[-1]
        assert last.step == 20_000
        assert last.rel_error < 0.05, (taps, seed, last.rel_error)
        assert last.rel_error < 0.5 * first.rel_error, (taps, seed)      # shrinking
        assert df.rel_error.iloc[-1] < df.rel_error.iloc[-2], (taps, seed)
        # measurably farther from the other target's fixed point (they differ here)
        other = last.rel_error_filtered if taps == 0 else last.rel_error_classic
        assert other > 3 * last.rel_error, (taps, seed, other, last.rel_error)
        # the population fixed point (true transitions) differs from the buffer's by the
        # finite-sample error of the buffer's next states, which the critic also carries
        assert abs(last.rel_error_population - last.buffer_vs_population) <= last.rel_error


def test_residual_is_sgd_noise(garnet_file):
    """Refit the critic on one frozen buffer with three minibatch seeds: each lands near the
    predicted fixed point, and the mean of the three is closer by about 1/sqrt(3) (zero-mean
    noise averages away; a bias of the prediction would not): the ratio is required below
    0.8, against 0.58 expected for independent noise and 1 for a bias of the same size."""
    from fourier_sac.deep.bridge import _distance, buffer_moments, refit_on_buffer

    trainer = Trainer(_config(garnet_file, steps=8000, seed=3))
    trainer.run()
    mdp = trainer.env.unwrapped.mdp
    basis = trainer.agent.critic.basis
    grid = actor_on_grid(trainer.agent, mdp)
    moments = buffer_moments(trainer)
    ref = linear_fixed_point(mdp, basis, moments, grid["policy"], grid["entropy"], 0.2,
                             discount=trainer.config.discount)
    fits = [refit_on_buffer(trainer, 5000, seed) for seed in (0, 1, 2)]
    share = moments["counts"] / moments["counts"].sum()
    errors = [_distance(f, ref, basis.matrix, moments["gram"], basis.n_low, share)[0]
              for f in fits]
    mean_error = _distance(np.mean(fits, axis=0), ref, basis.matrix, moments["gram"],
                           basis.n_low, share)[0]
    assert max(errors) < 0.05
    assert mean_error < 0.8 * np.sqrt(np.mean(np.square(errors)))


def test_bad_inputs(garnet_file, tmp_path):
    with pytest.raises(fs.ValidationError, match="'fourier-linear' needs the grid"):
        SACConfig(env="Pendulum-v1", critic="fourier-linear")
    cfg = _config(garnet_file, cutoff=9, steps=2000)
    with pytest.raises(fs.ValidationError, match="cutoff must be <= 8"):
        Trainer(cfg)
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(fs.ValidationError, match="is not a checkpoint"):
        Trainer(_config(garnet_file, actor_from=str(tmp_path / "junk.pt"), steps=2000))
    other = Trainer(_config(garnet_file, hidden=16, steps=1100, checkpoint_every=50),
                    tmp_path / "small")
    other.run()
    with pytest.raises(fs.ValidationError, match="actor of other sizes"):
        Trainer(_config(garnet_file, actor_from=str(tmp_path / "small"), steps=2000))
    # a matching checkpoint is loaded
    same = Trainer(_config(garnet_file, actor_from=str(tmp_path / "small"), hidden=16,
                           steps=2000))
    for a, b in zip(same.agent.actor.parameters(), other.agent.actor.parameters(),
                    strict=True):
        assert torch.equal(a, b)
    again = Trainer(_config(garnet_file, actor_from=str(tmp_path / "small" / "checkpoint"),
                            hidden=16, steps=2000))                # the checkpoint folder
    for a, b in zip(again.agent.actor.parameters(), other.agent.actor.parameters(),
                    strict=True):
        assert torch.equal(a, b)
    gram, counts = buffer_gram(other)
    assert counts.sum() == len(other.buffer)
    np.testing.assert_allclose(gram.sum(axis=(1, 2))[counts > 0], 1.0, atol=1e-9)


def test_a_resumed_crosscheck_keeps_its_evaluation_spacing(garnet_file, tmp_path):
    cfg = _config(garnet_file, steps=1300, checkpoint_every=100)
    first = linear_crosscheck(cfg, every=100, out=tmp_path / "run")
    assert list(first.step) == [1100, 1200, 1300]
    with pytest.raises(fs.ValidationError, match="evaluated every 100 steps, not 200"):
        linear_crosscheck(cfg, every=200, out=tmp_path / "run")
    again = linear_crosscheck(cfg, every=100, out=tmp_path / "run")   # finished: the rows
    assert list(again.step) == list(first.step)
    np.testing.assert_array_equal(again.rel_error, first.rel_error)


def test_a_diverging_run_stops_with_one_clear_error(garnet_file):
    cfg = _config(garnet_file, steps=1400, q_lr=1e300)
    with pytest.raises(fs.TrainingDivergedError, match=r"qf_loss is (nan|inf) at step \d+: "
                                                      r"training diverged \(q_lr 1e\+300"):
        Trainer(cfg).run()
