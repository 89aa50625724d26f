"""Soft Actor-Critic with twin critics, automatic temperature and an optional
band-limited target (CPU, PyTorch).

Structure follows CleanRL's ``sac_continuous_action.py``: a tanh-squashed Gaussian actor,
twin critics with the minimum of the twin *target* critics in the Bellman target (no
separate value network, which is also the paper's choice), Polyak-averaged target
critics, automatic temperature with target entropy ``-dim(A)``, one gradient update of
every network per environment step. What differs:

* the twin critics are one module that evaluates both networks with batched matrix
  products (half the kernel launches of two ``nn.Sequential``; on CPU small networks are
  launch-bound);
* the target can be band-limited (:mod:`fourier_sac.deep.filter`), or smoothed TD3-style;
* the actor loss can use the mean of the twin critics (the paper) instead of the min.

Every action the networks see lies in ``[-1, 1]^d``; environments are rescaled to it.
"""

from __future__ import annotations

import json
import math

import numpy as np
import torch
from torch import nn

from ..errors import ValidationError
from .filter import filter_taps, filtered_value

__all__ = ["ReplayBuffer", "Actor", "TwinCritic", "SACAgent", "LOG_STD_MIN", "LOG_STD_MAX"]

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


# ------------------------------------------------------------------- replay
class ReplayBuffer:
    """A preallocated ring buffer of transitions (numpy, float32).

    Parameters
    ----------
    capacity, obs_dim, act_dim : int
    rng : int or numpy Generator
        Draws the minibatch indices.

    Examples
    --------
    >>> buf = ReplayBuffer(3, obs_dim=2, act_dim=1, rng=0)
    >>> for t in range(5):
    ...     buf.add(np.full(2, t), np.zeros(1), float(t), np.full(2, t + 1), False)
    >>> len(buf), sorted(buf.rewards[:len(buf)].tolist())  # the oldest two were overwritten
    (3, [2.0, 3.0, 4.0])
    >>> obs, act, rew, nxt, term = buf.sample(4)
    >>> obs.shape, rew.shape
    (torch.Size([4, 2]), torch.Size([4]))
    """

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, rng=None):
        if capacity < 1:
            raise ValidationError(f"capacity must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        # np.zeros pages memory in lazily, so a 1M buffer costs only what is filled.
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.actions = np.zeros((capacity, act_dim), dtype=np.float32)
        self.rewards = np.zeros(capacity, dtype=np.float32)
        self.terminated = np.zeros(capacity, dtype=np.float32)
        self.pos = 0
        self.size = 0
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)

    def __len__(self) -> int:
        return self.size

    def add(self, obs, action, reward: float, next_obs, terminated: bool) -> None:
        i = self.pos
        self.obs[i] = obs
        self.actions[i] = action
        self.rewards[i] = reward
        self.next_obs[i] = next_obs
        self.terminated[i] = float(terminated)
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int):
        """``(obs, action, reward, next_obs, terminated)`` tensors, with replacement."""
        idx = self.rng.integers(0, self.size, batch_size)
        return tuple(torch.from_numpy(a[idx]) for a in
                     (self.obs, self.actions, self.rewards, self.next_obs, self.terminated))

    # Checkpoints: only the filled part is written, loaded with allow_pickle=False.
    def state_arrays(self) -> dict:
        n = self.size
        return dict(obs=self.obs[:n], actions=self.actions[:n], rewards=self.rewards[:n],
                    next_obs=self.next_obs[:n], terminated=self.terminated[:n],
                    pos=np.int64(self.pos), size=np.int64(self.size),
                    rng=np.array(json.dumps(self.rng.bit_generator.state)))

    def load_arrays(self, f) -> None:
        n = int(f["size"])
        if n > self.capacity:
            raise ValidationError(
                f"checkpoint holds {n} transitions, above capacity {self.capacity}")
        for name in ("obs", "actions", "rewards", "next_obs", "terminated"):
            getattr(self, name)[:n] = f[name]
        self.pos, self.size = int(f["pos"]), n
        self.rng.bit_generator.state = json.loads(str(f["rng"]))


# ----------------------------------------------------------------- networks
def _mlp(sizes: list[int]) -> nn.Sequential:
    layers = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """Tanh-squashed diagonal Gaussian policy (CleanRL's log-std squashing).

    ``forward(obs (B, obs_dim)) -> (mean (B, d), log_std (B, d))`` in pre-squash space,
    ``log_std`` kept in ``[LOG_STD_MIN, LOG_STD_MAX]`` by a tanh.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: int = 256, layers: int = 2):
        super().__init__()
        self.trunk = _mlp([obs_dim] + [hidden] * layers)
        self.head = nn.Linear(hidden, 2 * act_dim)
        self.act_dim = act_dim

    def forward(self, obs: torch.Tensor):
        h = torch.relu(self.trunk(obs))
        mean, log_std = self.head(h).split(self.act_dim, dim=-1)
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(log_std) + 1)
        return mean, log_std

    def sample(self, obs: torch.Tensor, generator: torch.Generator | None = None):
        """Reparameterised sample.

        Returns
        -------
        action : (B, d) tensor
            ``tanh(u)`` in ``(-1, 1)``.
        pre_action : (B, d) tensor
            ``u = mean + std * eps``.
        log_prob : (B,) tensor
            ``log pi(action | obs)``, with the tanh Jacobian.
        std : (B, d) tensor
            Pre-squash std (the filter's ``sigma(s')``).
        """
        mean, log_std = self(obs)
        std = log_std.exp()
        eps = torch.randn(mean.shape, generator=generator)
        u = mean + std * eps
        # log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)), exact and stable for large |u|
        log_det = 2.0 * (math.log(2.0) - u - nn.functional.softplus(-2.0 * u))
        log_prob = (-0.5 * eps.pow(2) - log_std - 0.5 * math.log(2 * math.pi) - log_det).sum(-1)
        return torch.tanh(u), u, log_prob, std


class TwinCritic(nn.Module):
    """``n`` independent MLP critics evaluated together with batched matrix products.

    ``forward(obs (M, obs_dim), action (M, d)) -> (n, M)``. Each critic is initialised
    like a stack of ``nn.Linear`` layers.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: int = 256, layers: int = 2,
                 n: int = 2):
        super().__init__()
        sizes = [obs_dim + act_dim] + [hidden] * layers + [1]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
            bound = 1.0 / math.sqrt(fan_in)  # nn.Linear's default init
            W = torch.empty(n, fan_in, fan_out).uniform_(-bound, bound)
            b = torch.empty(n, 1, fan_out).uniform_(-bound, bound)
            self.weights.append(nn.Parameter(W))
            self.biases.append(nn.Parameter(b))
        self.n = n

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        x = torch.cat([obs, action], dim=-1)
        h = x.unsqueeze(0).expand(self.n, *x.shape)
        last = len(self.weights) - 1
        for i, (W, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = torch.baddbmm(b, h, W)
            if i < last:
                h = torch.relu(h)
        return h.squeeze(-1)


# ------------------------------------------------------------------- agent
def _adam(params, lr: float) -> torch.optim.Adam:
    # The fused CPU kernel does the whole step in one call: faster for small networks.
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError):  # pragma: no cover - older torch
        return torch.optim.Adam(params, lr=lr)


class SACAgent:
    """Networks, optimisers and the update rule of one SAC learner.

    Parameters
    ----------
    obs_dim, act_dim : int
    config : SACConfig
        Uses ``hidden, layers, policy_lr, q_lr, alpha_lr, discount, tau, autotune, alpha,
        actor_q, filter_taps, smoothing_noise, smoothing_clip, seed``.

    Examples
    --------
    >>> from fourier_sac.deep.config import SACConfig
    >>> agent = SACAgent(3, 1, SACConfig(hidden=16, filter_taps=2, seed=0))
    >>> batch = (torch.zeros(8, 3), torch.zeros(8, 1), torch.ones(8), torch.zeros(8, 3),
    ...          torch.zeros(8))
    >>> sorted(agent.update(batch))
    ['actor_loss', 'alpha_loss', 'qf_loss', 'qf_mean']
    """

    def __init__(self, obs_dim: int, act_dim: int, config):
        self.config = config
        torch.manual_seed(config.seed)
        self.generator = torch.Generator().manual_seed(config.seed + 1)
        h, n = config.hidden, config.layers
        self.actor = Actor(obs_dim, act_dim, h, n)
        self.critic = TwinCritic(obs_dim, act_dim, h, n)
        self.critic_target = TwinCritic(obs_dim, act_dim, h, n)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        self.actor_opt = _adam(self.actor.parameters(), config.policy_lr)
        self.critic_opt = _adam(self.critic.parameters(), config.q_lr)
        self.target_entropy = -float(act_dim)
        # the log-temperature and its optimiser, as CleanRL's sac_continuous_action.py;
        # ``alpha`` is its value as a float, refreshed after every temperature step
        init = math.log(config.alpha) if config.alpha > 0 else -math.inf
        self.log_alpha = torch.full((1,), init, dtype=torch.float64, requires_grad=True)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=config.alpha_lr)
        self.alpha = float(config.alpha)
        unit, weights = filter_taps(config.filter_taps, act_dim)
        self.unit = torch.as_tensor(unit, dtype=torch.float32)
        self.taps_weights = torch.as_tensor(weights, dtype=torch.float32)
        self._params = list(self.critic.parameters())
        self._target_params = list(self.critic_target.parameters())

    # ---------------------------------------------------------------- acting
    @torch.inference_mode()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """Action in ``(-1, 1)^d`` for one observation ``(obs_dim,)``."""
        x = torch.as_tensor(obs, dtype=torch.float32).unsqueeze(0)
        if deterministic:
            mean, _ = self.actor(x)
            return torch.tanh(mean)[0].numpy()
        return self.actor.sample(x, self.generator)[0][0].numpy()

    # --------------------------------------------------------------- targets
    @torch.no_grad()
    def target_q(self, reward, next_obs, terminated) -> torch.Tensor:
        """Bellman target ``r + gamma (1 - done) (min_j (h*Q'_j)(s', a') - alpha log pi)``, (B,)."""
        cfg = self.config
        a_next, u_next, logp_next, std_next = self.actor.sample(next_obs, self.generator)
        if cfg.filter_taps:
            q_next = filtered_value(self.critic_target, next_obs, u_next, std_next,
                                    self.unit, self.taps_weights)
        elif cfg.smoothing_noise:
            # TD3's target policy smoothing, on the (already stochastic) SAC next action.
            noise = torch.randn(a_next.shape, generator=self.generator) * cfg.smoothing_noise
            noise = noise.clamp(-cfg.smoothing_clip, cfg.smoothing_clip)
            q_next = self.critic_target(next_obs, (a_next + noise).clamp(-1.0, 1.0))
        else:
            q_next = self.critic_target(next_obs, a_next)
        v_next = q_next.min(dim=0).values - self.alpha * logp_next
        return reward + cfg.discount * (1.0 - terminated) * v_next

    # ---------------------------------------------------------------- update
    def update(self, batch) -> dict[str, torch.Tensor]:
        """One gradient step of critics, actor and temperature, then Polyak averaging.

        ``batch = (obs, action, reward, next_obs, terminated)`` as from
        :meth:`ReplayBuffer.sample`. Returns detached scalar tensors (call ``.item()``
        only when logging: it is the expensive part of a small update).
        """
        cfg = self.config
        obs, action, reward, next_obs, terminated = batch
        y = self.target_q(reward, next_obs, terminated)
        q = self.critic(obs, action)
        qf_loss = (q - y).pow(2).mean(dim=1).sum()
        self.critic_opt.zero_grad(set_to_none=True)
        qf_loss.backward()
        self.critic_opt.step()

        # The actor's gradient must not flow into the critics' weights (it would only be
        # discarded), so freeze them for this pass.
        self.critic.requires_grad_(False)
        a, _, logp, _ = self.actor.sample(obs, self.generator)
        qa = self.critic(obs, a)
        qa = qa.min(dim=0).values if cfg.actor_q == "min" else qa.mean(dim=0)
        actor_loss = (self.alpha * logp - qa).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        self.critic.requires_grad_(True)

        out = {"qf_loss": qf_loss.detach() / 2, "qf_mean": q.detach().mean(),
               "actor_loss": actor_loss.detach()}
        if cfg.autotune:
            # CleanRL's temperature loss -exp(log a) * mean(log pi + target entropy)
            alpha_loss = -self.log_alpha.exp() * (logp.detach().double().mean()
                                                  + self.target_entropy)
            self.alpha_opt.zero_grad(set_to_none=True)
            alpha_loss.backward()
            self.alpha_opt.step()
            self.alpha = float(self.log_alpha.detach().exp())
            out["alpha_loss"] = alpha_loss.detach()[0]
        else:
            out["alpha_loss"] = torch.zeros(())

        with torch.no_grad():
            torch._foreach_lerp_(self._target_params, self._params, cfg.tau)
        return out

    # ----------------------------------------------------------- checkpoints
    def state_dict(self) -> dict:
        """Tensors and plain containers only, so ``torch.load(weights_only=True)`` reads it."""
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "alpha_opt": self.alpha_opt.state_dict(),
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.critic_target.load_state_dict(state["critic_target"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        with torch.no_grad():
            self.log_alpha.copy_(torch.as_tensor(state["log_alpha"], dtype=torch.float64)
                                 .reshape(1))
        if "alpha_opt" in state:
            self.alpha_opt.load_state_dict(state["alpha_opt"])
        elif "alpha_adam" in state:
            # a checkpoint of the former hand-written Adam: its moments are torch's
            m, v, t = state["alpha_adam"].tolist()
            if t > 0:
                opt = self.alpha_opt.state_dict()
                opt["state"] = {0: {"step": torch.tensor(float(t)),
                                    "exp_avg": torch.tensor([m], dtype=torch.float64),
                                    "exp_avg_sq": torch.tensor([v], dtype=torch.float64)}}
                self.alpha_opt.load_state_dict(opt)
        self.alpha = (float(self.log_alpha.detach().exp()) if self.config.autotune
                      else self.config.alpha)
        self.generator.set_state(state["generator"])
