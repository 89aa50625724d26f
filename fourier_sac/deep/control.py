"""The paper's continuous-control comparison: plain against band-limited SAC.

The paper's headline (its Tables 1-3) is that SAC with the band-limiting filter on its
target critics returns more than SAC on continuous control, especially when the reward
carries self-correlated noise. :func:`control_experiment` runs that comparison for any
gymnasium environments (MuJoCo ``Hopper-v5`` and ``HalfCheetah-v5`` by default): every
cell ``(env, variant, noise)`` with ``variant`` in ``plain`` / ``bandlimited`` (the
paper's filter half-length for the task, :func:`~fourier_sac.deep.config.paper_filter_taps`)
and the Ornstein-Uhlenbeck reward noise off and on, with the same seeds in every cell.
Runs execute in parallel processes (or on a dask cluster through its executor), each in
its own folder, resumable: an interrupted experiment reruns only what is unfinished, and
every finished run is kept.

:func:`control_table` gives one row per finished run (the per-run table committed as
``figures/continuous_control.csv``), :func:`control_verdicts` the paper's statistics per
cell: Welch's t on the per-run mean and max return, and the smallest effect the seeds
could detect.

The budgets (:data:`BUDGETS`): ``small`` (5 seeds x 30 000 steps, what a 2-core machine
affords) and ``paper`` (the paper's 30 seeds x 1M steps, for a cluster). Both use the
``paper`` hyper-parameter preset (Appendix A).
"""

from __future__ import annotations

import json
import math
import os
import sys
from concurrent.futures import Executor
from pathlib import Path

import numpy as np
import pandas as pd

from ..continuous_control import BUDGETS, CONTROL_COLUMNS, Budget, _budget
from ..errors import ValidationError
from .config import PRESETS, SACConfig, paper_filter_taps, preset

__all__ = ["BUDGETS", "CONTROL_ENVS", "control_configs", "control_experiment",
           "control_table", "reward_noise_std", "run_row", "write_control_table"]

#: The paper's two MuJoCo tasks tested here (3 and 6 action dimensions).
CONTROL_ENVS = ("Hopper-v5", "HalfCheetah-v5")

def reward_noise_std(env: str) -> float:
    """Stationary std of the self-correlated reward noise for a task: about the size of
    one step's reward (MuJoCo locomotion: 1; Pendulum-v1, whose rewards lie in
    ``[-16.3, 0]``: 2).

    Examples
    --------
    >>> reward_noise_std("Hopper-v5"), reward_noise_std("Pendulum-v1")
    (1.0, 2.0)
    """
    return 2.0 if env.lower().startswith("pendulum") else 1.0


def control_configs(env: str, budget="small", *, steps: int | None = None,
                    preset_name: str = "paper", **fields) -> dict[str, SACConfig]:
    """The four variants of one task: plain and band-limited, reward noise off and on.

    Parameters
    ----------
    env : str
        A gymnasium id.
    budget : str or Budget
    steps : int, optional
        Overrides the budget's steps.
    preset_name : str
        The hyper-parameter preset (``paper`` by default; its filter length is the
        paper's for the task).
    **fields
        Further :class:`SACConfig` fields for every variant.

    Returns
    -------
    dict
        ``{"plain", "bandlimited-K<taps>", "plain+noise", "bandlimited-K<taps>+noise"}``
        -> config (seed 0; the experiment sets each seed).

    Examples
    --------
    >>> cfgs = control_configs("Hopper-v5", steps=6000)
    >>> list(cfgs)
    ['plain', 'bandlimited-K3', 'plain+noise', 'bandlimited-K3+noise']
    >>> cfgs["bandlimited-K3+noise"].reward_noise, cfgs["plain"].filter_taps
    (1.0, 0)
    """
    b = _budget(budget)
    if preset_name not in PRESETS:
        raise ValidationError(f"preset must be one of {', '.join(PRESETS)}, got "
                              f"{preset_name!r}")
    taps = paper_filter_taps(env)
    base = preset(preset_name, env=env, steps=b.steps if steps is None else steps,
                  eval_every=b.eval_every, eval_episodes=b.eval_episodes,
                  checkpoint_every=max(5_000, (b.steps if steps is None else steps) // 50),
                  **dict(dict(filter_taps=0), **fields))
    noise = dict(reward_noise=reward_noise_std(env), noise_grid=9, noise_length=0.5,
                 noise_theta=0.1)
    filt = f"bandlimited-K{taps}"
    return {"plain": base, filt: base.replace(filter_taps=taps),
            "plain+noise": base.replace(**noise),
            f"{filt}+noise": base.replace(filter_taps=taps, **noise)}


def _run_dir(root: Path, env: str, label: str, seed: int) -> Path:
    return root / env / label / f"seed-{seed}"


def _record(budget: Budget, steps: int, preset_name: str) -> dict:
    return dict(budget=budget.name, steps=steps, preset=preset_name)


def _check_task_folder(folder: Path, record: dict, force: bool) -> None:
    """Refuse a task folder that holds another experiment's runs (unless ``force``,
    which deletes them)."""
    import shutil

    from ..provenance import first_difference

    saved = folder / "experiment.json"
    if not saved.exists():
        return
    try:
        stored = json.loads(saved.read_text())
    except (OSError, ValueError) as exc:
        raise ValidationError(f"out: {saved} is damaged ({type(exc).__name__}); give another "
                              "folder, or force=True (--force) to start the task anew") from None
    diff = first_difference({k: stored.get(k) for k in record}, record)
    if diff is None:
        return
    if not force:
        raise ValidationError(f"out: {folder} holds another experiment ({diff}); give another "
                              "folder, or force=True (--force) to replace its runs")
    shutil.rmtree(folder)


def control_experiment(out, *, envs=CONTROL_ENVS, budget="small", seeds=None,
                       steps: int | None = None, preset_name: str = "paper",
                       executor: Executor | None = None, max_workers: int | None = 2,
                       force: bool = False, progress: bool = True) -> pd.DataFrame:
    """Run (or resume) the comparison and return its per-run table.

    Parameters
    ----------
    out : path
        Root folder: run ``(env, variant, seed)`` lives in
        ``out/<env>/<variant>/seed-<seed>/`` (metrics, config, checkpoints) beside
        ``out/<env>/experiment.json`` (budget, steps, preset). After each finished run the
        per-run table of every finished run under ``out`` is rewritten to
        ``out/continuous_control.csv``. Finished runs are skipped, interrupted ones
        resume from their last checkpoint; a task folder of another budget, length or
        preset is refused.
    envs : sequence of str
    budget : {"small", "paper"} or Budget
    seeds : int or iterable of int, optional
        The seeds (an int ``n`` means ``0 .. n - 1``); default the budget's.
    steps : int, optional
        Overrides the budget's steps per run.
    preset_name : str
        Hyper-parameter preset (default ``paper``).
    executor : concurrent.futures.Executor, optional
        Where runs execute (``dask.distributed.Client(...).get_executor()`` for a
        cluster); by default a pool of ``max_workers`` spawned processes.
    max_workers : int, optional
    force : bool
        Replace the runs of a task folder that holds another experiment.
    progress : bool
        A progress bar over runs on stderr.

    Returns
    -------
    pandas.DataFrame
        :func:`control_table` of ``out``.
    """
    from concurrent.futures import as_completed

    from .envs import check_env_id
    from .runner import _default_executor, _run_one

    b = _budget(budget)
    if seeds is None:
        seeds = b.seeds
    if isinstance(seeds, (int, np.integer)) and not isinstance(seeds, bool):
        if seeds < 1:
            raise ValidationError(f"seeds must be >= 1, got {seeds}")
        seeds = list(range(int(seeds)))
    else:
        seeds = [int(s) for s in seeds]
        if not seeds or min(seeds) < 0:
            raise ValidationError(f"seeds must be non-negative integers, got {seeds!r}")
    if steps is not None and (not isinstance(steps, (int, np.integer)) or steps < 1):
        raise ValidationError(f"steps must be an integer >= 1, got {steps!r}")
    envs = [check_env_id(env) for env in ([envs] if isinstance(envs, str) else envs)]
    if not envs:
        raise ValidationError("envs must name at least one environment")
    root = Path(out)
    n_steps = b.steps if steps is None else int(steps)
    record = _record(b, n_steps, preset_name)
    variants = {env: control_configs(env, b, steps=n_steps, preset_name=preset_name)
                for env in envs}
    for env in envs:
        _check_task_folder(root / env, record, force)
    jobs = []
    # seed-major within a task, so that whole seeds (all four cells) finish first
    for env, cfgs in variants.items():
        for seed in seeds:
            for label, cfg in cfgs.items():
                run = _run_dir(root, env, label, seed)
                if not (run / "done.json").exists():
                    jobs.append((cfg.replace(seed=seed, name=label), run))
    for env in envs:
        (root / env).mkdir(parents=True, exist_ok=True)
        (root / env / "experiment.json").write_text(json.dumps(record))
    if not jobs:
        return write_control_table(root)
    own = executor is None
    pool = _default_executor(max_workers) if own else executor
    try:
        futures = [pool.submit(_run_one, cfg.to_dict(), str(run)) for cfg, run in jobs]
        it = as_completed(futures)
        if progress:
            from tqdm.auto import tqdm

            it = tqdm(it, total=len(futures), desc="runs", file=sys.stderr)
        for fut in it:
            fut.result()  # re-raise a failed run here
            write_control_table(root)
    finally:
        if own:
            pool.shutdown(cancel_futures=True)
    return write_control_table(root)


def run_row(run_dir) -> dict:
    """The per-run statistics of one finished run folder.

    ``mean_return`` / ``max_return``: mean and max over the run's training episodes of
    the noise-free return (the environment's own reward, without the reward noise the
    agent learns from), as the paper's tables; ``final_eval_return``: the deterministic
    policy's mean return at the last evaluation (``nan`` without evaluations);
    ``steps_per_s``: mean environment steps per second of the episodes after the
    warm-up (updates included, evaluations not).
    """
    run_dir = Path(run_dir)
    cfg = SACConfig.load(run_dir / "config.json")
    m = pd.read_csv(run_dir / "metrics.csv")
    train = m[m.event == "train"]
    evals = m[m.event == "eval"].dropna(subset=["eval_return"])
    clean = train["episode_return_noiseless"].to_numpy(dtype=float)
    sps = train["sps"].to_numpy(dtype=float)
    updating = train.step.to_numpy() > cfg.learning_starts + cfg.max_episode_steps
    try:
        record = json.loads((run_dir.parent.parent / "experiment.json").read_text())
    except (OSError, ValueError):
        record = {}
    return dict(env=cfg.env, variant="bandlimited" if cfg.filter_taps else "plain",
                noise="on" if cfg.reward_noise else "off", seed=cfg.seed,
                steps=int(m.step.max()) if len(m) else 0,
                mean_return=float(clean.mean()) if clean.size else math.nan,
                max_return=float(clean.max()) if clean.size else math.nan,
                final_eval_return=(float(evals.eval_return.iloc[-1]) if len(evals)
                                   else math.nan),
                episodes=int(clean.size), filter_taps=cfg.filter_taps,
                reward_noise=cfg.reward_noise, preset=record.get("preset", ""),
                budget=record.get("budget", ""),
                steps_per_s=(float(np.nanmean(sps[updating])) if updating.any()
                             else math.nan))


def control_table(out) -> pd.DataFrame:
    """One row per finished run under ``out`` (columns :data:`CONTROL_COLUMNS`), sorted by
    task, noise, variant and seed."""
    root = Path(out)
    rows = [run_row(done.parent) for done in sorted(root.glob("*/*/seed-*/done.json"))]
    df = pd.DataFrame(rows, columns=CONTROL_COLUMNS)
    return df.sort_values(["env", "noise", "variant", "seed"]).reset_index(drop=True)


def write_control_table(out) -> pd.DataFrame:
    """Rewrite ``out/continuous_control.csv`` from the finished runs under ``out``
    (atomically, the package's provenance in its first line) and return it."""
    from ..provenance import write_csv

    df = control_table(out)
    path = Path(out) / "continuous_control.csv"
    tmp = path.with_name(path.name + ".tmp")
    write_csv(df, tmp, dict(what="continuous_control",
                            experiments={p.parent.name: json.loads(p.read_text())
                                         for p in sorted(Path(out).glob("*/experiment.json"))}))
    os.replace(tmp, path)
    return df


