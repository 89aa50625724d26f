"""Environments for the deep runner.

* any gymnasium task with a ``Box`` action space, its actions rescaled to ``[-1, 1]^d``
  (so the networks and the filter always work in the unit box);
* :class:`SelfCorrelatedRewardNoise`, the paper's reward noise: one Ornstein-Uhlenbeck
  process per point of a grid over the action box, correlated across the grid, advanced
  at every episode start, the nearest grid point's value added to the reward;
* :class:`TabularMDPEnv`, the continuous-action lift of a :class:`fourier_sac.mdp.TabularMDP`:
  one-hot state, action in ``[-1, 1]^d`` interpolated onto the MDP's action grid (one
  axis, or a product grid of ``d`` axes by multilinear weights).
"""

from __future__ import annotations

import difflib
import json
import os

import gymnasium as gym
import numpy as np

from ..errors import ValidationError

__all__ = [
    "check_env_id",
    "CorrelatedOUField",
    "SelfCorrelatedRewardNoise",
    "TabularMDPEnv",
    "grid_interpolation",
    "make_env",
]


# --------------------------------------------------------------- reward noise
class CorrelatedOUField:
    """An OU process at every point of a regular grid over ``[-1, 1]^d``.

    The values ``x_t`` (shape ``(n,) * d``) are stationary Gaussian with::

        cov(x_t[g], x_{t+m}[g']) = std^2 exp(-theta |m|) exp(-|g - g'|_1 / length)

    where ``|g - g'|_1`` is the L1 distance between the grid points' coordinates. The L1
    distance makes the spatial covariance a Kronecker product of one-dimensional
    exponential covariances, so a draw costs ``O(n^d n d)`` and never forms the
    ``n^d x n^d`` matrix; along each axis it is itself an OU (AR(1)) process in space.
    :meth:`advance` is the exact discretisation of the OU process over one unit of time,
    ``x <- rho x + sqrt(1 - rho^2) std L z`` with ``rho = exp(-theta)``, started from the
    stationary law.

    Parameters
    ----------
    n_points : int
        Grid points per axis (coordinates ``linspace(-1, 1, n)``; the centre for ``n = 1``).
    n_dims : int
    std, length, theta : float
        Stationary std, spatial correlation length, mean reversion per step.
    rng : int or numpy Generator, optional

    Examples
    --------
    >>> f = CorrelatedOUField(5, 1, std=1.0, length=0.5, theta=0.1, rng=0)
    >>> f.values.shape
    (5,)
    >>> f.value_at([[-1.0], [0.1]]).shape
    (2,)
    """

    max_points = 1_000_000

    def __init__(self, n_points: int, n_dims: int, *, std: float, length: float,
                 theta: float, rng=None):
        if not isinstance(n_points, (int, np.integer)) or n_points < 1:
            raise ValidationError(f"n_points must be an integer >= 1, got {n_points!r}")
        if not isinstance(n_dims, (int, np.integer)) or n_dims < 1:
            raise ValidationError(f"n_dims must be an integer >= 1, got {n_dims!r}")
        if float(n_points) ** n_dims > self.max_points:
            raise ValidationError(f"n_points ** n_dims must be <= {self.max_points} grid points, "
                             f"got {n_points} ** {n_dims}; use a coarser noise grid")
        if not std >= 0:
            raise ValidationError(f"std must be >= 0, got {std!r}")
        if not length > 0:
            raise ValidationError(f"length must be > 0, got {length!r}")
        if not theta >= 0:
            raise ValidationError(f"theta must be >= 0, got {theta!r}")
        self.n_points, self.n_dims = int(n_points), int(n_dims)
        self.std, self.length, self.theta = float(std), float(length), float(theta)
        self.rho = float(np.exp(-self.theta))
        self.coords = np.linspace(-1.0, 1.0, n_points) if n_points > 1 else np.zeros(1)
        cov = np.exp(-np.abs(self.coords[:, None] - self.coords[None, :]) / self.length)
        self._chol = np.linalg.cholesky(cov + 1e-12 * np.eye(n_points))
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self.values = self._draw()

    def _draw(self) -> np.ndarray:
        """A draw from the stationary spatial law N(0, std^2 C)."""
        z = self.rng.standard_normal((self.n_points,) * self.n_dims)
        for axis in range(self.n_dims):
            z = np.moveaxis(np.tensordot(self._chol, z, axes=([1], [axis])), 0, axis)
        return self.std * z

    def advance(self) -> None:
        """One unit of time of the OU process at every grid point."""
        self.values = self.rho * self.values + np.sqrt(1.0 - self.rho**2) * self._draw()

    def nearest_index(self, actions) -> tuple[np.ndarray, ...]:
        """Grid index of the point nearest to each action ``(..., d)`` in ``[-1, 1]^d``."""
        a = np.clip(np.asarray(actions, dtype=float), -1.0, 1.0)
        if a.shape[-1] != self.n_dims:
            raise ValidationError(f"actions must have last axis {self.n_dims}, got {a.shape}")
        idx = np.rint((a + 1.0) / 2.0 * (self.n_points - 1)).astype(int)
        return tuple(idx[..., i] for i in range(self.n_dims))

    def value_at(self, actions) -> np.ndarray:
        """The field at the grid point nearest to each action ``(..., d) -> (...)``."""
        return self.values[self.nearest_index(actions)]

    def get_state(self) -> dict:
        """Arrays that restore the field exactly (values and the generator state)."""
        return {"values": self.values.copy(),
                "rng": np.array(json.dumps(self.rng.bit_generator.state))}

    def set_state(self, state: dict) -> None:
        self.values = np.asarray(state["values"], dtype=float).copy()
        self.rng.bit_generator.state = json.loads(str(state["rng"]))


class SelfCorrelatedRewardNoise(gym.Wrapper):
    """The paper's self-correlated reward noise (section "Experiments").

    Adds ``field.value_at(action)`` to each reward, where ``field`` is a
    :class:`CorrelatedOUField` over the action box, advanced at every ``reset``. Actions
    must already lie in ``[-1, 1]^d`` (wrap after rescaling). ``info["reward_noise"]``
    holds the added value.

    Examples
    --------
    >>> from fourier_sac.deep.config import SACConfig
    >>> env = SelfCorrelatedRewardNoise(make_env(SACConfig()), std=1.0, rng=0)
    >>> _ = env.reset(seed=0)
    >>> _, r, *_, info = env.step(np.zeros(1, dtype=np.float32))
    >>> bool(info["reward_noise"] == env.field.value_at(np.zeros(1)))
    True
    """

    def __init__(self, env: gym.Env, *, std: float, n_points: int = 9, length: float = 0.5,
                 theta: float = 0.1, rng=None):
        super().__init__(env)
        space = env.action_space
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
            raise ValidationError(f"env.action_space must be a 1-D Box, got {space}")
        self.field = CorrelatedOUField(n_points, space.shape[0], std=std, length=length,
                                       theta=theta, rng=rng)
        self._fresh = True

    def reset(self, **kwargs):
        # The field starts stationary, so the first episode uses it as drawn.
        if not self._fresh:
            self.field.advance()
        self._fresh = False
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        noise = float(self.field.value_at(np.asarray(action, dtype=float)))
        info = dict(info, reward_noise=noise)
        return obs, float(reward) + noise, terminated, truncated, info

    def get_state(self) -> dict:
        return dict(self.field.get_state(), fresh=np.array(self._fresh))

    def set_state(self, state: dict) -> None:
        self.field.set_state(state)
        self._fresh = bool(state["fresh"])


# -------------------------------------------------------- tabular MDP lift
def grid_interpolation(x, n_actions, grid: str = "periodic"):
    """Linear interpolation of actions ``x in [-1, 1]`` onto an action grid.

    On a product grid (``n_actions`` a tuple of axis sizes) each coordinate is
    interpolated on its own axis exactly as a one-axis action is; the multilinear
    weight of a corner of the cell is the product of its axes' weights
    (:meth:`TabularMDPEnv.grid_weights`).

    Parameters
    ----------
    x : array_like
        ``(...)`` actions; ``(..., d)`` on a product grid of ``d`` axes.
    n_actions : int or tuple of int
        ``A``, or the axis sizes ``(A_1, ..., A_d)``.
    grid : {"periodic", "interval"}
        As in :func:`fourier_sac.mdp.action_grid` (every axis). On the periodic grid
        ``x = 1`` is the same point as ``x = -1`` and the last cell wraps around to grid
        point 0; on the interval grid actions beyond the outer cell centres take the end
        point.

    Returns
    -------
    lo, hi : int ndarrays
        The two neighbouring grid indices (per axis, ``(..., d)``, on a product grid).
    w : float ndarray
        Weight of ``hi`` (``lo`` gets ``1 - w``).

    Examples
    --------
    >>> grid_interpolation([-1.0, -0.75, 1.0], 4, "periodic")
    (array([0, 0, 0]), array([1, 1, 1]), array([0. , 0.5, 0. ]))
    >>> grid_interpolation([-1.0, 0.0], 4, "interval")
    (array([0, 1]), array([1, 2]), array([0. , 0.5]))
    >>> grid_interpolation([[-0.75, 0.0]], (4, 2), "periodic")
    (array([[0, 1]]), array([[1, 0]]), array([[0.5, 0. ]]))
    """
    if isinstance(n_actions, (tuple, list)):
        shape = tuple(int(n) for n in n_actions)
        x = np.asarray(x, dtype=float)
        if x.ndim == 0 or x.shape[-1] != len(shape):
            raise ValidationError(
                f"x must have a last axis of {len(shape)} (one coordinate per axis of the "
                f"action grid {shape}), got shape {x.shape}")
        parts = [grid_interpolation(x[..., i], n, grid) for i, n in enumerate(shape)]
        return tuple(np.stack([p[j] for p in parts], axis=-1) for j in range(3))
    x = np.clip(np.asarray(x, dtype=float), -1.0, 1.0)
    A = int(n_actions)

    def snap(p):
        # Grid coordinates such as -1 + 2/3 map to 0.9999999999999998 grid units; snap
        # them so that an action on a grid point is exactly that point.
        r = np.rint(p)
        return np.where(np.abs(p - r) < 1e-9, r, p)

    if grid == "periodic":
        p = snap((x + 1.0) * A / 2.0)
        lo = np.floor(p)
        w = p - lo
        lo = lo.astype(int) % A
        return lo, (lo + 1) % A, w
    if grid == "interval":
        if A == 1:
            z = np.zeros(x.shape, dtype=int)
            return z, z, np.zeros(x.shape)
        p = np.clip(snap((x + 1.0) * A / 2.0 - 0.5), 0.0, A - 1.0)
        lo = np.minimum(np.floor(p), A - 2)
        return lo.astype(int), lo.astype(int) + 1, p - lo
    raise ValidationError(f"grid must be 'periodic' or 'interval', got {grid!r}")


class TabularMDPEnv(gym.Env):
    """A :class:`~fourier_sac.mdp.TabularMDP` as a continuous-action gymnasium task.

    Observation: the one-hot state, ``(S,)`` float32. Action: ``(d,)`` in ``[-1, 1]^d``
    for an MDP with ``d`` action axes (``mdp.action_shape``; ``(1,)`` on one axis),
    mapped onto the nearest points of the MDP's action grid by linear interpolation per
    axis (see :func:`grid_interpolation`): the two neighbours on one axis, the ``2^d``
    corners of the grid cell with multilinear weights (products of the per-axis
    weights) on a product grid. The reward and the next-state distribution are
    interpolated with the same weights, so that under any policy the lift is exactly the
    tabular MDP under the policy's induced distribution over grid points. Episodes are
    truncated (never terminated) after ``episode_length`` steps, so a critic bootstraps
    through every step just as the discounted tabular model does.

    Examples
    --------
    >>> from fourier_sac.mdp import TabularMDP
    >>> mdp = TabularMDP(np.full((2, 4, 2), 0.5), np.arange(8.0).reshape(2, 4), 0.9)
    >>> env = TabularMDPEnv(mdp, episode_length=3)
    >>> obs, _ = env.reset(seed=0)
    >>> env.expected_reward(1, -0.75)  # halfway between grid points 0 and 1 of state 1
    4.5

    The same 4 actions as a 2 x 2 product grid: a 2-D action, halfway along the first
    axis (grid points -1 and 0 per axis):

    >>> grid2 = TabularMDP(mdp.transitions, mdp.rewards, 0.9, action_shape=(2, 2))
    >>> TabularMDPEnv(grid2).action_space.shape
    (2,)
    >>> TabularMDPEnv(grid2).expected_reward(1, [-0.5, -1.0])  # (r[1, 0] + r[1, 2]) / 2
    5.0
    """

    metadata = {"render_modes": []}

    def __init__(self, mdp, episode_length: int = 100):
        if not isinstance(episode_length, (int, np.integer)) or episode_length < 1:
            raise ValidationError(f"episode_length must be an integer >= 1, got {episode_length!r}")
        self.mdp = mdp
        self.episode_length = int(episode_length)
        S = mdp.n_states
        self._shape = tuple(getattr(mdp, "action_shape", None) or (mdp.n_actions,))
        self.observation_space = gym.spaces.Box(0.0, 1.0, (S,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (len(self._shape),), dtype=np.float32)
        self._eye = np.eye(S, dtype=np.float32)
        self.state = 0
        self._t = 0

    @property
    def n_action_dims(self) -> int:
        """``d``, the number of action axes (the action space's size)."""
        return len(self._shape)

    def corners(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Grid actions and multilinear weights of action(s) ``x`` on a product grid.

        Parameters
        ----------
        x : (..., d) array_like

        Returns
        -------
        index : (..., 2^d) int ndarray
            Flat (row-major) grid action of each corner of ``x``'s cell (a corner may
            repeat where an axis has one point).
        weight : (..., 2^d) ndarray
            ``prod_i (w_i or 1 - w_i)``, the per-axis weights of
            :func:`grid_interpolation`; they sum to 1.
        """
        lo, hi, w = grid_interpolation(x, self._shape, self.mdp.grid)
        index = np.zeros(lo.shape[:-1] + (1,), dtype=np.int64)
        weight = np.ones(lo.shape[:-1] + (1,))
        for i, n in enumerate(self._shape):
            a, b, t = lo[..., i, None], hi[..., i, None], w[..., i, None]
            index = np.concatenate([index * n + a, index * n + b], axis=-1)
            weight = np.concatenate([weight * (1.0 - t), weight * t], axis=-1)
        return index, weight

    def grid_weights(self, x) -> np.ndarray:
        """Interpolation weights of action(s) ``x`` on the grid, ``(...,) -> (..., A)``
        (``(..., d) -> (..., A)`` on a product grid of ``d`` axes)."""
        if self.n_action_dims > 1:
            index, weight = self.corners(x)
            k = index.shape[-1]
            flat_i, flat_w = index.reshape(-1, k), weight.reshape(-1, k)
            out = np.zeros((flat_i.shape[0], self.mdp.n_actions))
            rows = np.broadcast_to(np.arange(flat_i.shape[0])[:, None], flat_i.shape)
            np.add.at(out, (rows, flat_i), flat_w)  # add: corners repeat on a 1-point axis
            return out.reshape(index.shape[:-1] + (self.mdp.n_actions,))
        shape = np.shape(x)
        lo, hi, w = (np.ravel(v) for v in grid_interpolation(x, self.mdp.n_actions,
                                                              self.mdp.grid))
        out = np.zeros((w.size, self.mdp.n_actions))
        rows = np.arange(w.size)
        # add.at rather than assignment: lo == hi when A == 1
        np.add.at(out, (rows, lo), 1.0 - w)
        np.add.at(out, (rows, hi), w)
        return out.reshape(shape + (self.mdp.n_actions,))

    def expected_reward(self, state: int, x) -> float:
        """``(1 - w) r[s, lo] + w r[s, hi]``; on a product grid the sum over the cell's
        corners of ``weight * r[s, corner]``."""
        if self.n_action_dims > 1:
            index, weight = self.corners(x)
            return float(weight @ self.mdp.rewards[state, index])
        lo, hi, w = grid_interpolation(x, self.mdp.n_actions, self.mdp.grid)
        r = self.mdp.rewards[state]
        return float((1.0 - w) * r[lo] + w * r[hi])

    def transition_probs(self, state: int, x) -> np.ndarray:
        """``(1 - w) p(.|s, lo) + w p(.|s, hi)``, ``(S,)``; on a product grid the sum over
        the cell's corners of ``weight * p(.|s, corner)``."""
        A = self.mdp.n_actions
        P = self.mdp.flat_transitions
        if self.n_action_dims > 1:
            index, weight = self.corners(x)
            rows = P[state * A + index]
            rows = rows.toarray() if hasattr(rows, "toarray") else np.asarray(rows)
            return weight @ rows
        lo, hi, w = grid_interpolation(x, self.mdp.n_actions, self.mdp.grid)
        rows = [P[state * A + int(lo)], P[state * A + int(hi)]]
        rows = [np.asarray(r.toarray()).ravel() if hasattr(r, "toarray") else np.asarray(r)
                for r in rows]
        return (1.0 - w) * rows[0] + w * rows[1]

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        init = self.mdp.initial
        self.state = int(self.np_random.choice(init.size, p=init))
        self._t = 0
        return self._eye[self.state].copy(), {"state": self.state}

    def step(self, action):
        if self.n_action_dims > 1:
            return self._step_product(np.asarray(action, dtype=float).reshape(-1))
        x = float(np.asarray(action, dtype=float).reshape(-1)[0])
        lo, hi, w = grid_interpolation(x, self.mdp.n_actions, self.mdp.grid)
        s = self.state
        reward = float((1.0 - w) * self.mdp.rewards[s, lo] + w * self.mdp.rewards[s, hi])
        # A mixture draw: s' ~ p(.|s, hi) with probability w, else p(.|s, lo), whose law
        # is the interpolated transition row.
        a = int(hi) if self.np_random.random() < w else int(lo)
        self.state = int(self.mdp.sample_next(np.array([s]), np.array([a]),
                                              rng=self.np_random)[0])
        self._t += 1
        truncated = self._t >= self.episode_length
        return self._eye[self.state].copy(), reward, False, truncated, {"state": self.state}

    def _step_product(self, x: np.ndarray):
        d = self.n_action_dims
        if x.size != d:
            raise ValidationError(f"action must have {d} coordinates (one per axis of the "
                                  f"action grid {self._shape}), got {x.size}")
        lo, hi, w = grid_interpolation(x, self._shape, self.mdp.grid)
        s = self.state
        reward = self.expected_reward(s, x)
        # One independent draw per axis (hi with probability w_i): the corner's law is
        # the product of the per-axis weights, so s' follows the interpolated row.
        pick = np.where(self.np_random.random(d) < w, hi, lo)
        a = int(np.ravel_multi_index(tuple(pick), self._shape))
        self.state = int(self.mdp.sample_next(np.array([s]), np.array([a]),
                                              rng=self.np_random)[0])
        self._t += 1
        truncated = self._t >= self.episode_length
        return self._eye[self.state].copy(), reward, False, truncated, {"state": self.state}


# ---------------------------------------------------------------- factory
def _load_tabular(spec: str):
    from fourier_sac.mdp import TabularMDP

    path = spec.split(":", 1)[1]
    if not os.path.isfile(path):
        raise ValidationError(f"env: {spec!r} names no MDP file ({path!r} does not exist)")
    return TabularMDP.load(path)


def check_env_id(env_id: str) -> str:
    """``env_id`` if gymnasium knows it (or it is ``tabular:PATH`` of an existing file).

    Raises
    ------
    ValidationError
        Naming the environment and the registered ids closest to it.

    Examples
    --------
    >>> check_env_id("Pendulum-v1")
    'Pendulum-v1'
    >>> check_env_id("Pendulm-v1")
    Traceback (most recent call last):
    ...
    fourier_sac.errors.ValidationError: env: unknown environment 'Pendulm-v1' (close \
matches: Pendulum-v1, ...
    """
    if env_id.startswith("tabular:"):
        path = env_id.split(":", 1)[1]
        if not os.path.isfile(path):
            raise ValidationError(f"env: {env_id!r} names no MDP file ({path!r} does not "
                                  "exist)")
        return env_id
    known = list(gym.envs.registry.keys())
    if env_id in known:
        return env_id
    close = difflib.get_close_matches(env_id, known, n=5, cutoff=0.6)
    hint = f" (close matches: {', '.join(close)})" if close else ""
    raise ValidationError(f"env: unknown environment {env_id!r}{hint}; see "
                          "gymnasium.envs.registry, or tabular:PATH for an MDP file")


def make_env(config, *, evaluation: bool = False, seed: int | None = None) -> gym.Env:
    """The environment of a :class:`~fourier_sac.deep.config.SACConfig`.

    Actions are rescaled to ``[-1, 1]^d``. The reward noise wrapper (when
    ``config.reward_noise > 0``) is left out of evaluation environments, so evaluations
    report the true return.

    Parameters
    ----------
    config : SACConfig
    evaluation : bool
    seed : int, optional
        Seed of the reward noise (default: derived from ``config.seed``).
    """
    if config.env.startswith("tabular:"):
        env = TabularMDPEnv(_load_tabular(config.env), config.max_episode_steps or 100)
    else:
        kwargs = {"max_episode_steps": config.max_episode_steps} if config.max_episode_steps else {}
        env = gym.make(check_env_id(config.env), **kwargs)
        space = env.action_space
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
            raise ValidationError(
                f"env {config.env!r} must have a 1-D Box action space, got {space}")
        if not np.all(np.isfinite(space.low)) or not np.all(np.isfinite(space.high)):
            raise ValidationError(
                f"env {config.env!r} must have a bounded action space, got {space}")
        # float32 bounds: float64 ones make gymnasium warn about lowered precision
        unit = np.ones(space.shape, dtype=np.float32)
        env = gym.wrappers.RescaleAction(env, -unit, unit)
    obs_space = env.observation_space
    if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
        raise ValidationError(f"env {config.env!r} must have a 1-D Box observation space, "
                         f"got {obs_space}")
    if config.reward_noise > 0 and not evaluation:
        noise_seed = [config.seed, 7919] if seed is None else seed
        env = SelfCorrelatedRewardNoise(env, std=config.reward_noise, n_points=config.noise_grid,
                                        length=config.noise_length, theta=config.noise_theta,
                                        rng=np.random.default_rng(noise_seed))
    return env
