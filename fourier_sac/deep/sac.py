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

__all__ = ["ReplayBuffer", "Actor", "TwinCritic", "FourierLinearCritic", "SACAgent",
           "linear_critic_basis", "LOG_STD_MIN", "LOG_STD_MAX"]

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

    @torch.no_grad()
    def forward_taps(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Values at ``T`` actions per state, ``(B, obs_dim), (B, T, d) -> (n, B, T)``, no
        gradient (the target critics of the band-limiting filter).

        Equal to ``forward`` on the repeated states, but the first layer's state part
        ``obs @ W[:obs_dim]`` is computed once per state and shared by its ``T`` actions,
        and every later layer works in place (bias added into the product, ReLU in place):
        the filter's ``T``-fold larger batch is memory-bound, so the copies that
        ``baddbmm``'s broadcast bias and an out-of-place ReLU make cost about as much as the
        products.
        """
        B, T, d = actions.shape
        W0, b0 = self.weights[0], self.biases[0]
        n_obs = obs.shape[1]
        state_part = torch.baddbmm(b0, obs.unsqueeze(0).expand(self.n, B, n_obs),
                                   W0[:, :n_obs])                        # (n, B, H)
        h = torch.bmm(actions.reshape(1, B * T, d).expand(self.n, B * T, d),
                      W0[:, n_obs:])                                     # (n, B*T, H)
        last = len(self.weights) - 1
        h = h.view(self.n, B, T, -1).add_(state_part.unsqueeze(2))
        if last > 0:                      # a hidden layer (else h is the output)
            h.relu_()
        h = h.view(self.n, B * T, -1)
        for i in range(1, last + 1):
            h = torch.bmm(h, self.weights[i]).add_(self.biases[i])
            if i < last:
                h.relu_()
        return h.view(self.n, B, T)


def _axis_corners(x: torch.Tensor, n: int, grid: str):
    """Per-axis linear interpolation of ``x in [-1, 1]`` onto ``n`` grid points, as
    :func:`~fourier_sac.deep.envs.grid_interpolation` (differentiable in ``x``)."""
    x = x.clamp(-1.0, 1.0)
    if grid == "periodic":
        p = (x + 1.0) * (n / 2.0)
        lo = torch.floor(p + 1e-5)   # a grid point in float32 is that point
        w = p - lo
        lo = lo.long() % n
        return lo, (lo + 1) % n, w
    if n == 1:
        z = torch.zeros_like(x, dtype=torch.long)
        return z, z, torch.zeros_like(x)
    p = ((x + 1.0) * (n / 2.0) - 0.5).clamp(0.0, n - 1.0)
    lo = torch.floor(p + 1e-5).clamp(max=n - 2)
    return lo.long(), lo.long() + 1, p - lo


class FourierLinearCritic(nn.Module):
    """Twin linear critics ``Q_j(s, x) = w(x)^T phi omega_j[s]`` on a tabular lift.

    ``w(x)`` are the lift's interpolation weights of the continuous action ``x`` on the
    MDP's action grid (multilinear on a product grid) and ``phi`` the ``(A, K)`` matrix
    of a :class:`~fourier_sac.basis.FourierBasis`, so on the grid the critic is exactly
    ``Q = Phi omega`` of the linear theory. Both twins start at zero, so they receive the
    same gradients and stay equal: the minimum in the target is their common value and
    the target is linear in ``omega``, as the theory assumes.

    ``forward(obs (M, S) one-hot, action (M, d)) -> (n, M)``.
    """

    def __init__(self, mdp, basis, n: int = 2):
        super().__init__()
        from .._validation import check_basis

        check_basis(basis, mdp.n_actions, action_shape=mdp.action_shape)
        self.register_buffer("phi", torch.tensor(np.array(basis.matrix), dtype=torch.float32))
        self.omega = nn.Parameter(torch.zeros(n, mdp.n_states, basis.n_columns))
        self.shape = tuple(mdp.action_shape or (mdp.n_actions,))
        self.grid = mdp.grid
        self.basis = basis
        self.n = n

    def table(self) -> torch.Tensor:
        """The critics on the grid, ``(n, S, A)``."""
        return self.omega @ self.phi.T

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        state = obs.argmax(dim=-1)
        index = torch.zeros(action.shape[0], 1, dtype=torch.long)
        weight = torch.ones(action.shape[0], 1)
        for i, n in enumerate(self.shape):
            lo, hi, w = _axis_corners(action[:, i], n, self.grid)
            index = torch.cat([index * n + lo[:, None], index * n + hi[:, None]], dim=1)
            weight = torch.cat([weight * (1.0 - w[:, None]), weight * w[:, None]], dim=1)
        values = self.table()[:, state[:, None], index]        # (n, M, 2^d)
        return (values * weight).sum(-1)


def _load_actor(actor: nn.Module, path: str) -> None:
    """Actor weights from a run directory, a checkpoint folder or a ``model.pt``."""
    from pathlib import Path

    p = Path(path)
    if p.is_dir():
        for latest in (p / "checkpoint" / "LATEST", p / "LATEST"):  # run dir, or its
            if latest.exists():                                      # checkpoint/ folder
                p = latest.parent / latest.read_text().strip()
                break
        p = p / "model.pt"
    if not p.is_file():
        raise ValidationError(f"actor_from: {path} holds no checkpoint (a run directory, a "
                              "checkpoint folder or a model.pt)")
    try:
        state = torch.load(p, weights_only=True)
    except Exception as exc:  # not a torch file, or not a weights-only one
        raise ValidationError(f"actor_from: {p} is not a checkpoint of this runner "
                              f"({type(exc).__name__})") from None
    if not isinstance(state, dict) or "actor" not in state:
        raise ValidationError(f"actor_from: {p} is not a checkpoint of this runner (no "
                              "'actor' entry)")
    mine = actor.state_dict()
    theirs = state["actor"]
    for name, tensor in mine.items():
        other = theirs.get(name) if isinstance(theirs, dict) else None
        if other is None or tuple(other.shape) != tuple(tensor.shape):
            got = None if other is None else tuple(other.shape)
            raise ValidationError(f"actor_from: {p} holds an actor of other sizes ({name}: "
                                  f"{got} there, {tuple(tensor.shape)} here; match the "
                                  "environment, --hidden and --layers)")
    actor.load_state_dict(theirs)


# ------------------------------------------------------------------- agent
def _adam(params, lr: float) -> torch.optim.Adam:
    # The fused CPU kernel does the whole step in one call: faster for small networks.
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError):  # pragma: no cover - older torch
        return torch.optim.Adam(params, lr=lr)


def linear_critic_basis(mdp, config):
    """The :class:`~fourier_sac.basis.FourierBasis` of a ``fourier-linear`` critic: the
    grid's DFT (periodic) or DCT (interval) modes, ``config.cutoff`` and
    ``config.max_frequency`` on every axis (0: the highest the grid holds)."""
    from ..basis import FourierBasis

    shape = mdp.action_shape if mdp.n_action_dims > 1 else mdp.n_actions
    kind = FourierBasis.kind_for(mdp.grid)
    top = FourierBasis.top_frequency(shape, kind)
    lowest = min(top) if isinstance(top, tuple) else top
    if not config.max_frequency and config.cutoff > lowest:
        raise ValidationError(f"cutoff must be <= {lowest}, the highest frequency of the "
                              f"lift's grid {shape}, got {config.cutoff}")
    return FourierBasis(shape, config.cutoff, config.max_frequency or top, kind=kind)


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

    def __init__(self, obs_dim: int, act_dim: int, config, mdp=None):
        self.config = config
        torch.manual_seed(config.seed)
        self.generator = torch.Generator().manual_seed(config.seed + 1)
        h, n = config.hidden, config.layers
        self.actor = Actor(obs_dim, act_dim, h, n)
        if config.actor_from:
            _load_actor(self.actor, config.actor_from)
        if config.critic == "fourier-linear":
            if mdp is None:
                raise ValidationError("critic: 'fourier-linear' needs the tabular MDP of the "
                                      "lift (mdp=...)")
            basis = linear_critic_basis(mdp, config)
            self.critic = FourierLinearCritic(mdp, basis)
            self.critic_target = FourierLinearCritic(mdp, basis)
        else:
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
        self._schedulers = []
        if config.lr_decay:
            # linear decay to 0 at the last update (updates start after learning_starts)
            n_updates = max(config.steps - config.learning_starts, 1)

            def factor(t):
                return max(0.0, 1.0 - t / n_updates)

            self._schedulers = [torch.optim.lr_scheduler.LambdaLR(opt, factor)
                                for opt in (self.critic_opt, self.actor_opt, self.alpha_opt)]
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

        out = {"qf_loss": qf_loss.detach() / 2, "qf_mean": q.detach().mean()}
        if cfg.freeze_actor:
            # policy evaluation: the actor and the temperature stay as they are
            out.update(actor_loss=torch.zeros(()), alpha_loss=torch.zeros(()))
            with torch.no_grad():
                torch._foreach_lerp_(self._target_params, self._params, cfg.tau)
            for sched in self._schedulers[:1]:  # only the critic's optimiser stepped
                sched.step()
            return out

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

        out["actor_loss"] = actor_loss.detach()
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
        for sched in self._schedulers:
            sched.step()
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
            "schedulers": [sched.state_dict() for sched in self._schedulers],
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
        for sched, saved in zip(self._schedulers, state.get("schedulers", []), strict=False):
            sched.load_state_dict(saved)
