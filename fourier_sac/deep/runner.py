"""Training loop, checkpoints, experiments over configurations x seeds, statistics, plots.

One run is a :class:`Trainer`: it owns the environment, the agent and the replay
buffer, logs one row per training episode and per evaluation, and, given an output
directory, checkpoints itself at episode boundaries so that an interrupted run resumes
exactly where the checkpoint left it (same networks, optimiser moments, replay contents
and random number generator states, hence the same future).

Layout of a run directory::

    config.json        the SACConfig
    metrics.csv        the metrics table (rewritten at every checkpoint and at the end)
    checkpoint/LATEST  name of the newest complete checkpoint folder
    checkpoint/step-N/ model.pt (torch state dicts), replay.npz, state.json
    done.json          written last: the run is finished and will be skipped
"""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
import time
import warnings
from collections.abc import Iterable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from pathlib import Path

import numpy as np
import torch

from .._lazy import pandas as pd
from ..errors import TrainingDivergedError, ValidationError
from .config import SACConfig
from .envs import make_env
from .sac import ReplayBuffer, SACAgent

__all__ = [
    "NoUpdatesWarning",
    "Trainer",
    "train",
    "evaluate",
    "run_experiments",
    "run_statistics",
    "compare_variants",
    "plot_learning_curves",
    "METRIC_COLUMNS",
]

#: Columns of the metrics table, in order. ``event`` is "train" (one row per finished
#: training episode) or "eval" (one row per deterministic evaluation).
METRIC_COLUMNS = ["event", "step", "episode", "episode_return", "episode_return_noiseless",
                  "episode_length",
                  "eval_return", "eval_std", "qf_loss", "qf_mean", "actor_loss",
                  "alpha_loss", "temperature", "sps", "wall_time"]
_TIMING = ("sps", "wall_time")

#: Updates between checks that the losses are finite (a check reads four scalars, a
#: diverged run is caught within this many steps of its first non-finite loss).
_FINITE_CHECK_EVERY = 100


def evaluate(agent: SACAgent, env, episodes: int, seed: int) -> np.ndarray:
    """Returns of ``episodes`` episodes of the deterministic policy ``tanh(mean)``.

    The environment is reset with ``seed`` first, so an evaluation depends only on the
    agent and the seed.
    """
    returns = []
    for e in range(episodes):
        obs, _ = env.reset(seed=seed if e == 0 else None)
        total, done = 0.0, False
        while not done:
            obs, r, terminated, truncated, _ = env.step(agent.act(obs, deterministic=True))
            total += float(r)
            done = terminated or truncated
        returns.append(total)
    return np.array(returns)


def _rng_state(gen: np.random.Generator) -> str:
    return json.dumps(gen.bit_generator.state)


class NoUpdatesWarning(UserWarning):
    """A run too short to make any gradient update (``steps <= learning_starts``)."""


class Trainer:
    """One SAC run, resumable from its checkpoints.

    Parameters
    ----------
    config : SACConfig
    out : path, optional
        Run directory. When it holds a checkpoint of the same configuration, the
        trainer starts from it.

    Examples
    --------
    >>> from fourier_sac.deep.config import preset
    >>> t = Trainer(preset("fast", steps=250, learning_starts=100, hidden=16, batch_size=32))
    >>> df = t.run()
    >>> t.step, list(df.step[df.event == "train"])
    (250, [200])
    """

    def __init__(self, config: SACConfig, out: str | os.PathLike | None = None):
        self.config = config
        self.out = Path(out) if out is not None else None
        if config.steps <= config.learning_starts:
            warnings.warn(f"steps={config.steps} does not exceed learning_starts="
                          f"{config.learning_starts}: no gradient update will be made",
                          NoUpdatesWarning, stacklevel=2)
        torch.set_num_threads(config.torch_threads)
        self.env = make_env(config)
        self.eval_env = make_env(config, evaluation=True) if config.eval_episodes else None
        obs_dim = self.env.observation_space.shape[0]
        act_dim = self.env.action_space.shape[0]
        lift = self.env.unwrapped
        self.agent = SACAgent(obs_dim, act_dim, config,
                              mdp=getattr(lift, "mdp", None) if config.critic != "mlp"
                              else None)
        # Separate streams: random warm-up actions, and the replay buffer's minibatches.
        self.rng = np.random.default_rng([config.seed, 1])
        self.buffer = ReplayBuffer(min(config.buffer_size, config.steps), obs_dim, act_dim,
                                   rng=np.random.default_rng([config.seed, 2]))
        self.step = 0
        self.episode = 0
        self.n_evals = 0
        self.rows: list[dict] = []
        self.stopped = False
        self._train_time = 0.0
        self._last_ckpt = 0
        self._obs = None  # None: the environment must be reset before the next step
        self._ep_return, self._ep_len, self._ep_time = 0.0, 0, 0.0
        self._ep_clean = 0.0
        self._losses: dict[str, torch.Tensor] = {}
        self._first_reset = True
        if self.out is not None:
            self.out.mkdir(parents=True, exist_ok=True)
            saved = self.out / "config.json"
            if saved.exists() and not SACConfig.load(saved).same_as(config):
                raise ValidationError(f"out {self.out} holds a run of a different config; "
                                 "use a new directory")
            if saved.exists() and config.env.startswith("tabular:"):
                # the same path may now hold another MDP: compare the recorded checksum
                import hashlib

                stored = json.loads(saved.read_text()).get("provenance", {}).get("mdp_sha1")
                with open(config.env.split(":", 1)[1], "rb") as fh:
                    now = hashlib.sha1(fh.read()).hexdigest()[:16]
                if stored is not None and stored != now:
                    raise ValidationError(f"out {self.out} holds a run on another MDP file "
                                          f"(sha1 {stored} there, {now} here); use a new "
                                          "directory")
            config.save(saved)
            self._maybe_resume()

    # ------------------------------------------------------------------ loop
    @property
    def done(self) -> bool:
        return self.stopped or self.step >= self.config.steps

    def run(self, until: int | None = None) -> pd.DataFrame:
        """Train up to step ``until`` (default: ``config.steps``) and return the metrics.

        Running to the end writes ``metrics.csv`` and ``done.json`` in the run directory;
        stopping earlier (``until``) leaves the run resumable from its last checkpoint.
        """
        cfg = self.config
        until = cfg.steps if until is None else min(int(until), cfg.steps)
        agent, buf, env = self.agent, self.buffer, self.env
        losses = self._losses
        # Wall time of the current stretch of training steps; evaluations are excluded.
        t_start = time.perf_counter()
        t_progress, step_progress = t_start, self.step
        while self.step < until and not self.stopped:
            if self._obs is None:
                seed = cfg.seed if self._first_reset else None
                self._obs, _ = env.reset(seed=seed)
                self._first_reset = False
            if self.step < cfg.learning_starts:
                action = self.rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
            else:
                action = agent.act(self._obs)
            next_obs, reward, terminated, truncated, info = env.step(action)
            buf.add(self._obs, action, reward, next_obs, terminated)
            self._obs = next_obs
            self._ep_return += float(reward)
            # the reward without the self-correlated noise, for honest statistics
            self._ep_clean += float(reward) - float(info.get("reward_noise", 0.0))
            self._ep_len += 1
            self.step += 1
            if self.step > cfg.learning_starts:
                losses = self._losses = agent.update(buf.sample(cfg.batch_size))
                if self.step % _FINITE_CHECK_EVERY == 0:
                    self._check_finite(losses)

            if cfg.eval_episodes and self.step % cfg.eval_every == 0:
                now = time.perf_counter()
                self._ep_time += now - t_start
                self._evaluate()
                t_start = time.perf_counter()

            if terminated or truncated:
                now = time.perf_counter()
                self._ep_time += now - t_start
                t_start = now
                self._train_time += self._ep_time
                row = dict(event="train", step=self.step, episode=self.episode,
                           episode_return=self._ep_return,
                           episode_return_noiseless=self._ep_clean,
                           episode_length=self._ep_len,
                           temperature=agent.alpha,
                           sps=self._ep_len / max(self._ep_time, 1e-9),
                           wall_time=self._train_time)
                row.update({k: float(v) for k, v in losses.items()})
                self.rows.append(row)
                self.episode += 1
                self._ep_return, self._ep_len, self._ep_time = 0.0, 0, 0.0
                self._ep_clean = 0.0
                self._obs = None
                if (self.out is not None and cfg.checkpoint_every
                        and self.step - self._last_ckpt >= cfg.checkpoint_every):
                    self.save_checkpoint()
                t_start = time.perf_counter()

            if cfg.progress_every and self.step % cfg.progress_every == 0:
                now = time.perf_counter()
                sps = (self.step - step_progress) / max(now - t_progress, 1e-9)
                t_progress, step_progress = now, self.step
                self._progress(sps)
        self._ep_time += time.perf_counter() - t_start
        if losses:
            self._check_finite(losses)
        if (self.step >= cfg.steps and cfg.eval_episodes and not self.stopped
                and self.step % cfg.eval_every):
            self._evaluate()  # every run ends with an evaluation of its final policy
        if self.done and self.out is not None:
            self._finish()
        return self.metrics()

    def _check_finite(self, losses) -> None:
        """Stop with a one-line error once a loss is not finite (the parameters are then
        NaN or infinite, and every later number would be too)."""
        bad = [k for k, v in losses.items() if not math.isfinite(float(v))]
        if bad:
            cfg = self.config
            raise TrainingDivergedError(
                f"{cfg.label} seed {cfg.seed}: {bad[0]} is {float(losses[bad[0]])} at step "
                f"{self.step}: training diverged (q_lr {cfg.q_lr:g}, policy_lr "
                f"{cfg.policy_lr:g}, alpha {self.agent.alpha:g}); lower the learning rates "
                "or the temperature")

    def _evaluate(self) -> None:
        cfg = self.config
        returns = evaluate(self.agent, self.eval_env, cfg.eval_episodes,
                           seed=cfg.seed + 1_000_003 * (self.n_evals + 1))
        self.n_evals += 1
        self.rows.append(dict(event="eval", step=self.step, episode=self.episode,
                              eval_return=float(returns.mean()),
                              eval_std=float(returns.std()),
                              temperature=self.agent.alpha, wall_time=self._train_time))
        if not math.isnan(cfg.stop_return) and returns.mean() >= cfg.stop_return:
            self.stopped = True

    def _progress(self, sps: float) -> None:
        cfg = self.config
        last = {r["event"]: r for r in self.rows[-5:]}
        ret = last.get("train", {}).get("episode_return", float("nan"))
        ev = last.get("eval", {}).get("eval_return", float("nan"))
        print(f"[{cfg.label} seed {cfg.seed}] step {self.step}/{cfg.steps}  return {ret:8.1f}"
              f"  eval {ev:8.1f}  alpha {self.agent.alpha:.3g}  {sps:6.0f} steps/s",
              file=sys.stderr, flush=True)

    def metrics(self) -> pd.DataFrame:
        """The metrics table (columns :data:`METRIC_COLUMNS`)."""
        return pd.DataFrame(self.rows, columns=METRIC_COLUMNS)

    # ----------------------------------------------------------- checkpoints
    def save_checkpoint(self) -> Path:
        """Write a complete checkpoint folder, then point ``LATEST`` at it.

        Only at an episode boundary (the environment is reset on resume), so no
        simulator state has to be saved, only generator states.
        """
        if self.out is None:
            raise ValidationError("out must be set to save checkpoints, got None")
        if self._obs is not None:
            raise RuntimeError("checkpoints are taken at episode boundaries only")
        root = self.out / "checkpoint"
        folder = root / f"step-{self.step}"
        tmp = root / f"tmp-step-{self.step}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        torch.save(self.agent.state_dict(), tmp / "model.pt")
        np.savez(tmp / "replay.npz", **self.buffer.state_arrays())
        base_env = self.env.unwrapped
        state = dict(step=self.step, episode=self.episode, n_evals=self.n_evals,
                     stopped=self.stopped, train_time=self._train_time,
                     first_reset=self._first_reset, rng=_rng_state(self.rng),
                     env_rng=_rng_state(base_env.np_random), rows=self.rows)
        if hasattr(self.env, "get_state"):  # the reward noise wrapper
            np.savez(tmp / "noise.npz", **self.env.get_state())
        with open(tmp / "state.json", "w") as fh:
            json.dump(state, fh, allow_nan=True)
        shutil.rmtree(folder, ignore_errors=True)
        os.replace(tmp, folder)
        with open(root / "LATEST.tmp", "w") as fh:
            fh.write(folder.name)
        os.replace(root / "LATEST.tmp", root / "LATEST")
        for old in root.glob("step-*"):
            if old != folder:
                shutil.rmtree(old, ignore_errors=True)
        self.metrics().to_csv(self.out / "metrics.csv", index=False)
        self._last_ckpt = self.step
        return folder

    def _maybe_resume(self) -> None:
        latest = self.out / "checkpoint" / "LATEST"
        if not latest.exists():
            return
        folder = self.out / "checkpoint" / latest.read_text().strip()
        state = json.loads((folder / "state.json").read_text())
        self.agent.load_state_dict(torch.load(folder / "model.pt", weights_only=True))
        with np.load(folder / "replay.npz", allow_pickle=False) as f:
            self.buffer.load_arrays(f)
        self.step, self.episode = int(state["step"]), int(state["episode"])
        self.n_evals, self.stopped = int(state["n_evals"]), bool(state["stopped"])
        self._train_time = float(state["train_time"])
        self._first_reset = bool(state["first_reset"])
        self.rows = state["rows"]
        self.rng.bit_generator.state = json.loads(state["rng"])
        # Seed the environment as the original run did, then put its generator where the
        # checkpoint left it; the next reset starts the next episode of the same run.
        self.env.reset(seed=self.config.seed)
        self.env.unwrapped.np_random.bit_generator.state = json.loads(state["env_rng"])
        if hasattr(self.env, "set_state"):
            with np.load(folder / "noise.npz", allow_pickle=False) as f:
                self.env.set_state(dict(f))
        self._obs = None
        self._last_ckpt = self.step

    def _finish(self) -> None:
        df = self.metrics()
        df.to_csv(self.out / "metrics.csv", index=False)
        summary = dict(steps=self.step, episodes=self.episode, stopped_early=self.stopped,
                       train_time=self._train_time)
        with open(self.out / "done.json", "w") as fh:
            json.dump(summary, fh)


def train(config: SACConfig, out: str | os.PathLike | None = None) -> pd.DataFrame:
    """Train one SAC agent and return its metrics table.

    Parameters
    ----------
    config : SACConfig
    out : path, optional
        Run directory: ``metrics.csv``, checkpoints (every ``config.checkpoint_every``
        steps), resumption of an interrupted run, and ``done.json`` at the end. A
        finished run is not trained again; its table is read back.

    Returns
    -------
    pandas.DataFrame
        One row per training episode (``event == "train"``: ``step``, ``episode_return``,
        losses, ``temperature``, ``sps``) and per evaluation (``event == "eval"``:
        ``eval_return``), columns :data:`METRIC_COLUMNS`.
    """
    if out is not None and (Path(out) / "done.json").exists():
        saved = Path(out) / "config.json"
        if saved.exists() and SACConfig.load(saved).same_as(config):
            return pd.read_csv(Path(out) / "metrics.csv")
    return Trainer(config, out).run()


# ------------------------------------------------------------ experiments
def _run_one(config_dict: dict, out: str) -> str:
    """Executor task: train one run in its folder (resuming it) and return the folder."""
    train(SACConfig.from_dict(config_dict), out)
    return out


def _default_executor(max_workers: int | None) -> Executor:
    import multiprocessing

    # "spawn": forking a process that has already used torch's thread pools can hang.
    return ProcessPoolExecutor(max_workers=max_workers,
                               mp_context=multiprocessing.get_context("spawn"))


def run_experiments(configs: Sequence[SACConfig] | dict[str, SACConfig], seeds: Iterable[int],
                    out: str | os.PathLike, *, executor: Executor | None = None,
                    max_workers: int | None = None, progress: bool = True) -> pd.DataFrame:
    """Train every configuration with every seed, in parallel, resumably.

    Parameters
    ----------
    configs : sequence of SACConfig, or dict label -> SACConfig
        The variants; their ``seed`` is replaced by each of ``seeds``. A list uses each
        config's :attr:`SACConfig.label` (labels must be distinct).
    seeds : iterable of int
    out : path
        Root folder; run ``(label, seed)`` lives in ``out/label/seed-<seed>/``. Finished
        runs (``done.json``) are skipped; interrupted ones resume from their checkpoint.
    executor : concurrent.futures.Executor, optional
        Where the runs execute: by default a ``ProcessPoolExecutor`` (spawned workers);
        for a cluster, ``dask.distributed.Client(...).get_executor()``.
    max_workers : int, optional
        Size of the default process pool.
    progress : bool
        A tqdm bar over finished runs.

    Returns
    -------
    pandas.DataFrame
        Every run's metrics with ``variant`` and ``seed`` columns in front.
    """
    from concurrent.futures import as_completed

    if isinstance(configs, dict):
        variants = dict(configs)
    else:
        variants = {}
        for c in configs:
            if c.label in variants:
                raise ValidationError(f"configs must have distinct labels, got {c.label!r} twice "
                                 "(set SACConfig.name)")
            variants[c.label] = c
    seeds = [int(s) for s in seeds]
    root = Path(out)
    jobs = []
    for label, cfg in variants.items():
        for seed in seeds:
            run_dir = root / label / f"seed-{seed}"
            jobs.append((label, seed, cfg.replace(seed=seed, name=label), run_dir))
    pending = [j for j in jobs if not (j[3] / "done.json").exists()]
    own = executor is None and pending
    pool = _default_executor(max_workers) if own else executor
    try:
        futures = [pool.submit(_run_one, cfg.to_dict(), str(d)) for _, _, cfg, d in pending]
        it = as_completed(futures)
        if progress and futures:
            from tqdm.auto import tqdm

            it = tqdm(it, total=len(futures), desc="runs", file=sys.stderr)
        for fut in it:
            fut.result()  # re-raise a failed run here
    finally:
        if own:
            pool.shutdown()
    frames = []
    for label, seed, _, run_dir in jobs:
        df = pd.read_csv(run_dir / "metrics.csv")
        df.insert(0, "seed", seed)
        df.insert(0, "variant", label)
        frames.append(df)
    return pd.concat(frames, ignore_index=True)


# ------------------------------------------------------------- statistics
def run_statistics(metrics: pd.DataFrame, column: str = "episode_return") -> pd.DataFrame:
    """Per run: the paper's "max" and "mean" return.

    Parameters
    ----------
    metrics : DataFrame
        From :func:`run_experiments` (columns ``variant``, ``seed`` and ``column``).
    column : str
        ``"episode_return"`` (training episodes, as in the paper's tables) or
        ``"eval_return"``.

    Returns
    -------
    DataFrame
        One row per ``(variant, seed)``: ``max_return``, ``mean_return``, ``final_return``
        (mean of the last 10% of the values), ``n``.
    """
    if column not in metrics:
        raise ValidationError(f"column must be a column of metrics, got {column!r}")
    d = metrics.dropna(subset=[column])

    def one(g: pd.DataFrame) -> pd.Series:
        v = g.sort_values("step")[column].to_numpy()
        tail = v[-max(1, len(v) // 10):]
        return pd.Series(dict(max_return=v.max(), mean_return=v.mean(),
                              final_return=tail.mean(), n=len(v)))

    return d.groupby(["variant", "seed"])[["step", column]].apply(one).reset_index()


def compare_variants(stats: pd.DataFrame, baseline: str,
                     statistic: str = "mean_return") -> pd.DataFrame:
    """Across seeds: mean and std of a per-run statistic, and Welch's t against a baseline.

    As in the paper's Tables 1-3: ``delta = mean(variant) - mean(baseline)`` and the
    t-statistic of ``scipy.stats.ttest_ind(variant, baseline, equal_var=False)``.

    Examples
    --------
    >>> stats = pd.DataFrame(dict(variant=["a"] * 3 + ["b"] * 3, seed=[0, 1, 2] * 2,
    ...                           mean_return=[1.0, 2.0, 3.0, 3.0, 4.0, 5.0]))
    >>> compare_variants(stats, "a")[["variant", "mean", "delta", "t_stat"]]
      variant  mean  delta    t_stat
    0       a   2.0    0.0       NaN
    1       b   4.0    2.0  2.44949
    """
    from scipy import stats as st

    if baseline not in set(stats["variant"]):
        raise ValidationError(f"baseline must be one of the variants {sorted(set(stats.variant))}, "
                         f"got {baseline!r}")
    base = stats.loc[stats.variant == baseline, statistic].to_numpy()
    rows = []
    for variant, g in stats.groupby("variant", sort=False):
        v = g[statistic].to_numpy()
        if variant == baseline:
            t, p = float("nan"), float("nan")
        else:
            t, p = st.ttest_ind(v, base, equal_var=False)
        rows.append(dict(variant=variant, statistic=statistic, n_seeds=len(v),
                         mean=v.mean(), std=v.std(ddof=1) if len(v) > 1 else float("nan"),
                         delta=v.mean() - base.mean(), t_stat=float(t), p_value=float(p)))
    return pd.DataFrame(rows)


def plot_learning_curves(metrics: pd.DataFrame, path: str | os.PathLike | None = None, *,
                         column: str = "episode_return", window: int = 10, ax=None):
    """Mean (line) and std (band) across seeds of a smoothed learning curve per variant.

    Each run's ``column`` is smoothed by a moving average over ``window`` rows, put on a
    common step grid by linear interpolation, then averaged across seeds. Uses the Agg
    backend when saving to ``path``. Returns the matplotlib Figure.
    """
    import matplotlib

    if path is not None and ax is None:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = metrics.dropna(subset=[column])
    if ax is None:
        fig, ax = plt.subplots(figsize=(6, 4))
    else:
        fig = ax.figure
    if d.empty:
        raise ValidationError(f"metrics has no values in column {column!r}")
    grid = np.linspace(d.step.min(), d.step.max(), 200)
    for variant, g in d.groupby("variant", sort=False):
        curves = []
        for _, run in g.groupby("seed"):
            run = run.sort_values("step")
            y = run[column].rolling(window, min_periods=1).mean().to_numpy()
            curves.append(np.interp(grid, run.step.to_numpy(), y))
        c = np.array(curves)
        m, s = c.mean(0), c.std(0)
        ax.plot(grid, m, label=f"{variant} (n={len(c)})")
        ax.fill_between(grid, m - s, m + s, alpha=0.2)
    ax.set_xlabel("environment steps")
    ax.set_ylabel(column.replace("_", " "))
    ax.legend()
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig
