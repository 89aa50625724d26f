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

from .._lazy import pandas as pd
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


def _budget_name(budget: Budget, steps: int, n_seeds: int) -> str:
    """The budget's name when the experiment meets it, else ``"custom"``."""
    return budget.name if steps >= budget.steps and n_seeds >= budget.seeds else "custom"


#: The settings of an experiment record that decide its runs (a task folder of other
#: values is refused); ``budget`` and ``seeds`` are reported, not compared (more seeds
#: extend an experiment).
_COMPARED = ("steps", "preset")


def _read_record(folder: Path) -> dict | None:
    saved = folder / "experiment.json"
    if not saved.exists():
        return None
    try:
        stored = json.loads(saved.read_text())
        if not isinstance(stored, dict):
            raise ValueError("not a JSON object")
    except (OSError, ValueError) as exc:
        return {"damaged": type(exc).__name__}
    return stored


def _check_task_folder(folder: Path, record: dict, force: bool) -> bool:
    """Whether a task folder must be cleared first (``force`` and another experiment's
    runs in it); refuses it without ``force``."""
    from ..provenance import first_difference

    stored = _read_record(folder)
    if stored is None:
        if folder.exists() and any(folder.glob("*/seed-*")) and not force:
            raise ValidationError(f"out: {folder} holds runs but no experiment.json; give "
                                  "another folder, or force=True (--force) to replace them")
        return bool(force and folder.exists() and any(folder.glob("*/seed-*")))
    if "damaged" in stored:
        if not force:
            raise ValidationError(f"out: {folder / 'experiment.json'} is damaged "
                                  f"({stored['damaged']}); give another folder, or force=True "
                                  "(--force) to start the task anew")
        return True
    diff = first_difference({k: stored.get(k) for k in _COMPARED},
                            {k: record[k] for k in _COMPARED})
    if diff is None:
        return False
    if not force:
        raise ValidationError(f"out: {folder} holds another experiment ({diff}); give another "
                              "folder, or force=True (--force) to replace its runs")
    return True


def _check_table_file(root: Path, force: bool, planned) -> None:
    """Refuse an ``out`` whose ``continuous_control.csv`` lists runs that are neither in
    its run folders nor ``planned`` (``(env, seed)`` pairs this experiment runs): it is
    rewritten from the folders, which would lose them."""
    from ..continuous_control import read_control_table

    path = root / "continuous_control.csv"
    if force or not path.exists():
        return
    try:
        table = read_control_table(path)
    except ValidationError:
        raise ValidationError(f"out: {path} exists and is not this experiment's table; give "
                              "another folder, or force=True (--force) to replace it") from None
    missing = [r for r in table.itertuples()
               if (r.env, r.seed) not in planned
               and not (_run_dir(root, r.env, _label(r.filter_taps, r.noise == "on"), r.seed)
                        / "done.json").exists()]
    if missing:
        r = missing[0]
        raise ValidationError(f"out: {path} lists {len(missing)} run(s) that are not in {root} "
                              f"(first: {r.env} {r.variant} noise {r.noise} seed {r.seed}); "
                              "rewriting it would drop them: give another folder, or "
                              "force=True (--force)")


def _label(taps: int, noise: bool) -> str:
    return ("plain" if not taps else f"bandlimited-K{int(taps)}") + ("+noise" if noise else "")


def _check_env(env: str, config: SACConfig) -> None:
    """A task the experiment can run: a plain gymnasium id (it names a folder) with a
    continuous (Box) action space."""
    import gymnasium as gym

    if "/" in env or ":" in env or env in (".", ".."):
        raise ValidationError(f"envs: {env!r} cannot name a task folder (ids with '/' or ':', "
                              "such as tabular: lifts, are not supported here; use "
                              "fourier-sac sac for them)")
    from .envs import make_env

    try:   # make_env checks the spaces (a 1-D Box of actions)
        make_env(config.replace(reward_noise=0.0, eval_episodes=0)).close()
    except (gym.error.Error, ImportError) as exc:
        raise ValidationError(f"envs: {env!r} cannot be made ({exc})") from None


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
        ``out/<env>/experiment.json`` (steps, preset, seeds, budget). After each finished
        run the per-run table of every finished run under ``out`` is rewritten to
        ``out/continuous_control.csv``. Finished runs are skipped (their configuration
        must be the experiment's), interrupted ones resume from their last checkpoint; a
        task folder of another length or preset is refused, as is a
        ``continuous_control.csv`` listing runs that are not in ``out``. One experiment
        at a time in a folder (a lock on it).
    envs : sequence of str
        Gymnasium ids with continuous actions.
    budget : {"small", "paper"} or Budget
        The budget's steps and seeds are the defaults; an experiment with fewer is
        recorded as ``"custom"``.
    seeds : int or iterable of int, optional
        The seeds (an int ``n`` means ``0 .. n - 1``); default the budget's.
    steps : int, optional
        Overrides the budget's steps per run (must exceed the warm-up steps).
    preset_name : str
        Hyper-parameter preset (default ``paper``).
    executor : concurrent.futures.Executor, optional
        Where runs execute (``dask.distributed.Client(...).get_executor()`` for a
        cluster); by default a pool of ``max_workers`` spawned processes.
    max_workers : int, optional
    force : bool
        Replace the runs of a task folder that holds another experiment (and a table
        that lists other runs).
    progress : bool
        A progress bar over runs on stderr.

    Returns
    -------
    pandas.DataFrame
        :func:`control_table` of ``out``.
    """
    import fcntl
    import shutil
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
        seeds = sorted({int(s) for s in seeds})
        if not seeds or min(seeds) < 0:
            raise ValidationError(f"seeds must be non-negative integers, got {seeds!r}")
    if steps is not None and (not isinstance(steps, (int, np.integer)) or steps < 1):
        raise ValidationError(f"steps must be an integer >= 1, got {steps!r}")
    envs = [check_env_id(env) for env in ([envs] if isinstance(envs, str) else envs)]
    if not envs:
        raise ValidationError("envs must name at least one environment")
    root = Path(out)
    n_steps = b.steps if steps is None else int(steps)
    variants = {env: control_configs(env, b, steps=n_steps, preset_name=preset_name)
                for env in envs}
    for env, cfgs in variants.items():
        plain = cfgs["plain"]
        if plain.steps <= plain.learning_starts:
            raise ValidationError(f"steps must exceed the {plain.learning_starts} warm-up steps "
                                  f"of the {preset_name} preset (random actions, no update: "
                                  f"the variants would not differ), got {plain.steps}")
        _check_env(env, plain)
    root.mkdir(parents=True, exist_ok=True)
    lock = os.open(root, os.O_RDONLY)           # a lock on the folder itself: no file
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(lock)
        raise ValidationError(f"out: another fourier-sac control is running in {root}; wait "
                              "for it, or give another folder") from None
    try:
        record = dict(steps=n_steps, preset=preset_name)
        clear = [env for env in envs if _check_task_folder(root / env, record, force)]
        _check_table_file(root, force, {(env, seed) for env in envs for seed in seeds})
        jobs = []
        for env in envs:
            if env in clear:
                shutil.rmtree(root / env)
            stored = _read_record(root / env) or {}
            known = set(stored.get("seeds", [])) | set(seeds)
            (root / env).mkdir(parents=True, exist_ok=True)
            (root / env / "experiment.json").write_text(json.dumps(dict(
                record, seeds=sorted(known), budget=_budget_name(b, n_steps, len(known)))))
        # seed-major within a task, so that whole seeds (all four cells) finish first
        for env, cfgs in variants.items():
            for seed in seeds:
                for label, cfg in cfgs.items():
                    run = _run_dir(root, env, label, seed)
                    want = cfg.replace(seed=seed, name=label)
                    if (run / "done.json").exists():
                        saved = run / "config.json"
                        try:
                            same = SACConfig.load(saved).same_as(want)
                        except (OSError, ValueError) as exc:
                            raise ValidationError(f"out: {saved} is damaged "
                                                  f"({type(exc).__name__}); delete {run} to "
                                                  "rerun it") from None
                        if not same:
                            raise ValidationError(
                                f"out: {run} is a finished run of another configuration; "
                                "delete it to rerun it, or give another folder")
                        continue
                    jobs.append((want, run))
        if not jobs:
            return write_control_table(root)
        own = executor is None
        pool = _default_executor(max_workers) if own else executor
        interrupted = False
        try:
            futures = [pool.submit(_run_one, cfg.to_dict(), str(run)) for cfg, run in jobs]
            it = as_completed(futures)
            if progress:
                from tqdm.auto import tqdm

                it = tqdm(it, total=len(futures), desc="runs", file=sys.stderr)
            for fut in it:
                fut.result()  # re-raise a failed run here
                write_control_table(root)
        except KeyboardInterrupt:
            interrupted = True
            raise
        finally:
            if own:
                # on an interrupt, do not wait for the runs in flight (they stop at the
                # same interrupt and resume from their last checkpoint)
                pool.shutdown(wait=not interrupted, cancel_futures=True)
            if interrupted:
                write_control_table(root)
        return write_control_table(root)
    finally:
        fcntl.flock(lock, fcntl.LOCK_UN)
        os.close(lock)


def run_row(run_dir) -> dict:
    """The per-run statistics of one finished run folder.

    ``mean_return`` / ``max_return``: mean and max over the run's training episodes that
    end after the warm-up (``learning_starts``: uniformly random actions, the same in
    both variants of a seed, which at 30 000 steps would otherwise be most of the
    episodes) of the noise-free return (the environment's own reward, without the reward
    noise the agent learns from), as the paper's tables over its 1M-step runs;
    ``final_eval_return``: the deterministic policy's mean return at the last evaluation
    (``nan`` without evaluations);
    ``steps_per_s``: mean environment steps per second of the episodes after the
    warm-up (updates included, evaluations not).
    """
    run_dir = Path(run_dir)
    cfg = SACConfig.load(run_dir / "config.json")
    m = pd.read_csv(run_dir / "metrics.csv")
    train = m[m.event == "train"]
    evals = m[m.event == "eval"].dropna(subset=["eval_return"])
    learned = train.step.to_numpy() > cfg.learning_starts
    clean = train["episode_return_noiseless"].to_numpy(dtype=float)[learned]
    sps = train["sps"].to_numpy(dtype=float)
    updating = train.step.to_numpy() > cfg.learning_starts + cfg.max_episode_steps
    label = _label(cfg.filter_taps, bool(cfg.reward_noise))
    if (run_dir.parent.name, run_dir.name) != (label, f"seed-{cfg.seed}"):
        raise ValueError(f"its configuration is run {label}/seed-{cfg.seed}")
    record = _read_record(run_dir.parent.parent) or {}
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
    rows = []
    for done in sorted(root.glob("*/*/seed-*/done.json")):
        try:
            rows.append(run_row(done.parent))
        except (OSError, ValueError, KeyError, pd.errors.EmptyDataError) as exc:
            raise ValidationError(f"out: the finished run {done.parent} is damaged "
                                  f"({type(exc).__name__}); delete the folder to rerun "
                                  "it") from None
    df = pd.DataFrame(rows, columns=CONTROL_COLUMNS)
    return df.sort_values(["env", "noise", "variant", "seed"]).reset_index(drop=True)


def write_control_table(out) -> pd.DataFrame:
    """Rewrite ``out/continuous_control.csv`` from the finished runs under ``out``
    (atomically, the package's provenance in its first line) and return it."""
    from ..provenance import write_csv

    df = control_table(out)
    path = Path(out) / "continuous_control.csv"
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    write_csv(df, tmp, dict(what="continuous_control",
                            experiments={p.parent.name: json.loads(p.read_text())
                                         for p in sorted(Path(out).glob("*/experiment.json"))}))
    os.replace(tmp, path)
    return df


