"""Deep SAC: components, a smoke run, learning on Pendulum-v1, and exact resumption."""

import math
import shutil

import numpy as np
import pandas as pd
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("gymnasium")

from fourier_sac.deep import SACConfig, Trainer, preset, train  # noqa: E402
from fourier_sac.deep.runner import METRIC_COLUMNS  # noqa: E402
from fourier_sac.deep.sac import Actor, ReplayBuffer, SACAgent, TwinCritic  # noqa: E402

TIMING = ["sps", "wall_time"]


def _tiny(**kw):
    base = dict(steps=400, learning_starts=200, hidden=16, batch_size=32)
    base.update(kw)
    return preset("fast", **base)


# -------------------------------------------------------------- components
def test_actor_log_prob_matches_torch_distributions():
    torch.manual_seed(0)
    actor = Actor(3, 2, hidden=8)
    obs = torch.randn(64, 3)
    g = torch.Generator().manual_seed(1)
    a, u, logp, std = actor.sample(obs, g)
    mean, log_std = actor(obs)
    base = torch.distributions.Normal(mean, log_std.exp())
    dist = torch.distributions.TransformedDistribution(
        base, [torch.distributions.transforms.TanhTransform()])
    torch.testing.assert_close(logp, dist.log_prob(a).sum(-1), rtol=1e-4, atol=1e-3)
    torch.testing.assert_close(a, torch.tanh(u))
    assert (a.abs() < 1).all() and (std > 0).all()


def test_twin_critic_is_two_independent_mlps():
    torch.manual_seed(0)
    critic = TwinCritic(3, 2, hidden=8, layers=2)
    obs, act = torch.randn(5, 3), torch.randn(5, 2)
    out = critic(obs, act)
    x = torch.cat([obs, act], -1)
    for j in range(2):
        h = x
        for i, (W, b) in enumerate(zip(critic.weights, critic.biases, strict=True)):
            h = h @ W[j] + b[j]
            h = torch.relu(h) if i < 2 else h
        torch.testing.assert_close(out[j], h[:, 0])
    assert not torch.allclose(out[0], out[1])


def test_update_polyak_averages_the_target_and_tunes_temperature():
    cfg = SACConfig(hidden=8, tau=0.1, seed=0)
    agent = SACAgent(3, 1, cfg)
    assert agent.target_entropy == -1.0
    target_before = [p.clone() for p in agent.critic_target.parameters()]
    batch = (torch.randn(16, 3), torch.rand(16, 1) * 2 - 1, torch.randn(16), torch.randn(16, 3),
             torch.zeros(16))
    alpha0 = agent.alpha
    agent.update(batch)
    for tb, t, p in zip(target_before, agent.critic_target.parameters(),
                        agent.critic.parameters(), strict=True):
        torch.testing.assert_close(t, 0.9 * tb + 0.1 * p)
    assert agent.alpha != alpha0
    fixed = SACAgent(3, 1, SACConfig(hidden=8, autotune=False, alpha=0.3))
    fixed.update(batch)
    assert fixed.alpha == 0.3


def test_temperature_is_torch_adam_on_log_alpha(tmp_path):
    """The temperature step is torch.optim.Adam on log_alpha (as CleanRL), the same update
    as the scalar Adam it replaced, and its state survives a weights_only checkpoint."""
    cfg = SACConfig(hidden=8, seed=0, alpha=0.2, alpha_lr=3e-3)
    agent = SACAgent(3, 1, cfg)
    assert isinstance(agent.alpha_opt, torch.optim.Adam)
    assert agent.alpha_opt.param_groups[0]["params"] == [agent.log_alpha]
    gen = torch.Generator().manual_seed(1)

    def batch():
        return (torch.randn(16, 3, generator=gen), torch.rand(16, 1, generator=gen) * 2 - 1,
                torch.randn(16, generator=gen), torch.randn(16, 3, generator=gen),
                torch.zeros(16))

    # the loss -alpha * (mean log pi + target entropy) is its own gradient in log alpha
    m = v = 0.0
    ref = math.log(0.2)
    for t in range(1, 6):
        g = float(agent.update(batch())["alpha_loss"])
        m = 0.9 * m + 0.1 * g
        v = 0.999 * v + 0.001 * g * g
        ref -= 3e-3 * (m / (1 - 0.9**t)) / (math.sqrt(v / (1 - 0.999**t)) + 1e-8)
    assert agent.alpha == pytest.approx(math.exp(ref), rel=1e-12)
    torch.save(agent.state_dict(), tmp_path / "agent.pt")
    state = torch.load(tmp_path / "agent.pt", weights_only=True)
    again = SACAgent(3, 1, cfg)
    again.load_state_dict(state)
    assert again.alpha == agent.alpha
    b = batch()
    agent.update(b)
    again.update(b)
    assert again.alpha == agent.alpha
    # a checkpoint of the former hand-written Adam (moments m, v and step count t)
    old = dict(state, log_alpha=torch.tensor(ref, dtype=torch.float64),
               alpha_adam=torch.tensor([m, v, 5.0], dtype=torch.float64))
    del old["alpha_opt"]
    legacy = SACAgent(3, 1, cfg)
    legacy.load_state_dict(old)
    assert legacy.alpha == pytest.approx(math.exp(ref), rel=1e-15)
    moments = legacy.alpha_opt.state[legacy.log_alpha]
    assert float(moments["exp_avg"]) == m and float(moments["step"]) == 5


def test_replay_buffer_round_trips_through_npz(tmp_path):
    buf = ReplayBuffer(10, 2, 1, rng=0)
    for t in range(13):
        buf.add(np.full(2, t), np.full(1, -t), t, np.full(2, t + 1), t % 3 == 0)
    np.savez(tmp_path / "b.npz", **buf.state_arrays())
    other = ReplayBuffer(10, 2, 1, rng=99)
    with np.load(tmp_path / "b.npz", allow_pickle=False) as f:
        other.load_arrays(f)
    assert (other.pos, other.size) == (3, 10)
    for name in ("obs", "actions", "rewards", "next_obs", "terminated"):
        np.testing.assert_array_equal(getattr(other, name), getattr(buf, name))
    for x, y in zip(buf.sample(8), other.sample(8), strict=True):
        torch.testing.assert_close(x, y)


def test_config_errors_name_the_argument():
    with pytest.raises(ValueError, match="discount must be in \\[0, 1\\), got 1.0"):
        SACConfig(discount=1.0)
    with pytest.raises(ValueError, match="batch_size must be an integer >= 1, got 0"):
        SACConfig(batch_size=0)
    with pytest.raises(ValueError, match="actor_q must be 'min' or 'mean', got 'max'"):
        SACConfig(actor_q="max")
    with pytest.raises(ValueError, match="preset must be one of"):
        preset("nope")


def test_paper_preset_is_appendix_a():
    cfg = preset("paper", env="HalfCheetah-v5")
    assert (cfg.discount, cfg.tau, cfg.policy_lr, cfg.q_lr, cfg.batch_size,
            cfg.learning_starts, cfg.buffer_size) == (0.99, 0.005, 0.003, 0.003, 256, 5000,
                                                      1_000_000)
    assert cfg.filter_length == 9 and cfg.actor_q == "mean"
    assert preset("paper", env="Hopper-v5").filter_length == 7
    assert preset("paper").filter_length == 5


# ------------------------------------------------------------------ runs
def test_smoke_run_a_few_hundred_steps():
    df = train(_tiny(filter_taps=2, eval_episodes=1, eval_every=400))
    assert list(df.columns) == METRIC_COLUMNS
    episodes = df[df.event == "train"]
    assert episodes.step.tolist() == [200, 400]  # Pendulum: 200-step episodes
    assert episodes.episode_length.tolist() == [200, 200]
    assert (episodes.episode_return < 0).all()
    last = episodes.iloc[-1]
    assert np.isfinite(last[["qf_loss", "actor_loss", "temperature"]].astype(float)).all()
    assert df[df.event == "eval"].step.tolist() == [400]


def test_td3_smoothing_baseline_runs():
    df = train(_tiny(smoothing_noise=0.2))
    assert np.isfinite(df.qf_loss.iloc[-1])


def _learn(filter_taps):
    cfg = preset("fast", steps=10_000, seed=1, filter_taps=filter_taps, eval_every=1000,
                 eval_episodes=10, stop_return=-300.0, torch_threads=1)
    return train(cfg)


@pytest.mark.slow
@pytest.mark.parametrize("filter_taps", [0, 3], ids=["plain", "bandlimited-K3"])
def test_sac_learns_pendulum_within_10k_steps(filter_taps):
    """Deterministic evaluation mean over 10 episodes >= -300 within 10 000 steps.

    A random policy scores about -1200 and a policy that never swings up about -800 or
    worse, so -300 averaged over 10 random starts needs a working swing-up.
    The run stops at the first evaluation that reaches it.
    """
    df = _learn(filter_taps)
    evals = df[df.event == "eval"]
    assert evals.eval_return.max() >= -300.0, evals[["step", "eval_return"]]
    assert evals.step.max() <= 10_000
    assert evals.eval_return.iloc[0] < -600  # it did have to learn


# ---------------------------------------------------------------- resume
def _resume_config(**kw):
    return _tiny(steps=1200, learning_starts=300, checkpoint_every=400, eval_every=400,
                 eval_episodes=2, reward_noise=1.0, noise_grid=5, **kw)


def _same_runs(a: pd.DataFrame, b: pd.DataFrame):
    pd.testing.assert_frame_equal(a.drop(columns=TIMING).reset_index(drop=True),
                                  b.drop(columns=TIMING).reset_index(drop=True))


def test_interrupted_run_resumes_to_the_same_result(tmp_path):
    cfg = _resume_config()
    full = Trainer(cfg, tmp_path / "full")
    ref = full.run()

    first = Trainer(cfg, tmp_path / "cut")
    first.run(until=700)  # checkpoint at step 400, then "killed" at 700
    assert (tmp_path / "cut" / "checkpoint" / "LATEST").read_text() == "step-400"
    assert not (tmp_path / "cut" / "done.json").exists()
    del first

    resumed = Trainer(cfg, tmp_path / "cut")
    assert resumed.step == 400 and len(resumed.buffer) == 400
    out = resumed.run()
    assert resumed.step == 1200 and (tmp_path / "cut" / "done.json").exists()
    _same_runs(ref, out)
    _same_runs(ref, pd.read_csv(tmp_path / "cut" / "metrics.csv"))
    pairs = zip(full.agent.actor.parameters(), resumed.agent.actor.parameters(), strict=True)
    for p, q in pairs:
        assert torch.equal(p, q)
    for name in ("obs", "actions", "rewards", "next_obs", "terminated"):
        np.testing.assert_array_equal(getattr(full.buffer, name), getattr(resumed.buffer, name))
    assert full.agent.alpha == resumed.agent.alpha


def test_checkpoint_loads_with_weights_only_and_finished_runs_are_skipped(tmp_path):
    cfg = _tiny(steps=400, checkpoint_every=200)
    df = train(cfg, tmp_path)
    ckpt = tmp_path / "checkpoint" / (tmp_path / "checkpoint" / "LATEST").read_text()
    state = torch.load(ckpt / "model.pt", weights_only=True)
    assert {"actor", "critic", "critic_target", "actor_opt", "critic_opt"} <= set(state)
    with np.load(ckpt / "replay.npz", allow_pickle=False) as f:
        assert int(f["size"]) == 400
    # a finished run is read back, not retrained
    shutil.rmtree(tmp_path / "checkpoint")
    again = train(cfg, tmp_path)
    _same_runs(df, again)
    with pytest.raises(ValueError, match="holds a run of a different config"):
        Trainer(cfg.replace(seed=5), tmp_path)


def test_early_stop_and_nan_stop_return():
    cfg = _tiny(steps=600, eval_every=200, eval_episodes=1, stop_return=-1e9)
    df = train(cfg)
    assert df.step.max() == 200  # stopped at the first evaluation
    assert math.isnan(SACConfig().stop_return)


def test_mujoco_task_smoke():
    pytest.importorskip("mujoco")
    cfg = preset("paper", env="Hopper-v5", steps=300, learning_starts=100, hidden=32,
                 batch_size=32)
    assert cfg.filter_taps == 3
    df = train(cfg)
    assert df.step.max() <= 300 and np.isfinite(df.episode_return.dropna()).all()


def test_review_regressions(tmp_path):
    import fourier_sac as fs

    assert fs.deep.train is train  # the Python contract: fs.deep.train(config)
    with pytest.raises(ValueError, match=r"filter_taps must be 0 \(plain SAC\) or in 2..6"):
        _tiny(filter_taps=1)
    # bookkeeping fields do not make a run directory "a different config"
    a, b = _tiny(progress_every=100), _tiny(progress_every=0, torch_threads=2)
    assert a.same_as(b) and not a.same_as(_tiny(seed=a.seed + 1))
    # without reward noise the noiseless return is the return; with it, they differ
    from fourier_sac.deep.runner import NoUpdatesWarning

    with pytest.warns(NoUpdatesWarning, match="no gradient update"):
        clean = train(_tiny(steps=400, learning_starts=400))
    ep = clean[clean.event == "train"]
    assert np.allclose(ep.episode_return, ep.episode_return_noiseless)
    with pytest.warns(NoUpdatesWarning):
        noisy = train(_tiny(steps=400, learning_starts=400, reward_noise=1.0))
    ep2 = noisy[noisy.event == "train"]
    assert not np.allclose(ep2.episode_return, ep2.episode_return_noiseless)
    # same actions (random warm-up, same seed): the noiseless return is the clean one
    assert np.allclose(ep2.episode_return_noiseless, ep.episode_return)
