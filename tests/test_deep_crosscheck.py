"""The deep critic on a lifted tabular MDP against the exact soft Q and the fixed points."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("gymnasium")

from fourier_sac.deep import Trainer, preset  # noqa: E402
from fourier_sac.deep.crosscheck import critic_on_grid, crosscheck, policy_on_grid  # noqa: E402
from fourier_sac.mdp import TabularMDP  # noqa: E402


def _mdp(S=3, A=8, seed=0):
    rng = np.random.default_rng(seed)
    P = rng.dirichlet(np.ones(S), size=(S, A))
    x = -1 + 2 * np.arange(A) / A
    R = np.cos(np.pi * x)[None, :] + rng.normal(0, 0.3, size=(S, 1))
    return TabularMDP(P, R, 0.8)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    path = tmp_path_factory.mktemp("mdp") / "mdp.npz"
    mdp = _mdp()
    mdp.save(path)
    cfg = preset("fast", env=f"tabular:{path}", steps=2500, learning_starts=500, discount=0.8,
                 max_episode_steps=25, filter_taps=2, seed=0)
    trainer = Trainer(cfg)
    trainer.run()
    return trainer, mdp


def test_critic_and_policy_on_the_grid(trained):
    trainer, mdp = trained
    q = critic_on_grid(trainer.agent, mdp, "both")
    assert q.shape == (2, 3, 8)
    s, a = 1, 5
    with torch.no_grad():
        direct = trainer.agent.critic(torch.eye(3)[[s]], torch.tensor([[mdp.actions[a]]],
                                                                      dtype=torch.float32))
    np.testing.assert_allclose(q[:, s, a], direct[:, 0].numpy(), rtol=1e-6)
    np.testing.assert_allclose(critic_on_grid(trainer.agent, mdp), q.min(0))
    pi, h = policy_on_grid(trainer.agent, mdp, n_samples=2000)
    assert pi.shape == (3, 8) and np.allclose(pi.sum(1), 1) and (pi >= 0).all()
    assert h.shape == (3,) and np.isfinite(h).all()


def test_crosscheck_against_the_theory(trained):
    trainer, mdp = trained
    df = crosscheck(trainer).set_index("critic")
    assert list(df.index) == ["learned", "exact_soft_q", "exact_soft_q-continuous",
                              "fixed_point-classic-continuous",
                              "fixed_point-bandlimited-continuous"]
    # with the complete basis the classic projected fixed point is the exact soft Q
    assert df.loc["fixed_point-classic-continuous", "rmse_exact"] < 1e-8
    # band energies partition the critic's energy (the basis is complete)
    q = critic_on_grid(trainer.agent, mdp)
    total = df.loc["learned", "low_energy"] + df.loc["learned", "high_energy"]
    assert total == pytest.approx((q**2).sum(), rel=1e-9)
    # the entropy conventions differ by about gamma alpha log(A/2) / (1 - gamma) per entry
    gap = (df.loc["exact_soft_q", "rmse_exact"])
    alpha = df.loc["learned", "temperature"]
    assert 0.5 < gap / (0.8 * alpha * np.log(4) / 0.2) < 1.5
    # the deep critic learned the exact soft Q of its own policy to a fraction of its size
    pi, h = policy_on_grid(trainer.agent, mdp)
    scale = np.sqrt(np.mean(q**2))
    assert df.loc["learned", "rmse_exact"] < 0.3 * scale, df.loc["learned", "rmse_exact"]


def test_crosscheck_on_policy_density_and_bad_arguments(trained):
    trainer, _ = trained
    df = crosscheck(trainer, density="on-policy", n_samples=500).set_index("critic")
    assert (df.density == "on-policy").all()
    # the learned policy is sharp: its on-policy density cannot carry the complete basis,
    # which the fixed-point solver reports instead of returning garbage
    fp = df.loc["fixed_point-classic-continuous"]
    if fp.note:
        assert "singular" in fp.note and np.isnan(fp.rmse)
    else:
        assert fp.rmse_exact < 1e-8
    assert np.isfinite(df.loc["exact_soft_q-continuous", "rmse"])
    with pytest.raises(ValueError, match="density must be 'replay' or 'on-policy', got 'x'"):
        crosscheck(trainer, density="x")


def test_crosscheck_on_a_product_grid_lift(tmp_path):
    """The cross-check of a 2-D lift: the grid critic is the agent's critic at the (A, 2)
    grid actions, the grid policy is row-stochastic, and the report is finite."""
    import fourier_sac as fs

    base = _mdp(S=3, A=9, seed=1)
    mdp = TabularMDP(base.transitions, base.rewards, 0.8, action_shape=(3, 3))
    path = tmp_path / "mdp2.npz"
    mdp.save(path)
    cfg = preset("fast", env=f"tabular:{path}", steps=400, learning_starts=200, discount=0.8,
                 max_episode_steps=25, filter_taps=2, seed=0, hidden=16)
    trainer = Trainer(cfg)
    trainer.run()
    q = critic_on_grid(trainer.agent, mdp, "both")
    with torch.no_grad():
        direct = trainer.agent.critic(torch.eye(3)[[2]],
                                      torch.tensor(mdp.actions[[4]], dtype=torch.float32))
    assert np.allclose(q[:, 2, 4], direct.double().numpy().ravel(), atol=1e-6)
    policy, entropy = policy_on_grid(trainer.agent, mdp, n_samples=256)
    assert policy.shape == (3, 9) and np.allclose(policy.sum(axis=1), 1.0)
    df = crosscheck(trainer, fs.FourierBasis((3, 3), 1, 1, "dft"), n_samples=256)
    assert np.isfinite(df[df.critic == "learned"].rmse_exact).all()
