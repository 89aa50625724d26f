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
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ValidationError
from .config import PRESETS, SACConfig, paper_filter_taps, preset

__all__ = ["Budget", "BUDGETS", "CONTROL_ENVS", "CONTROL_COLUMNS", "control_configs",
           "control_experiment", "control_table", "control_verdicts", "detectable_effect",
           "reward_noise_std"]

#: The paper's two MuJoCo tasks tested here (3 and 6 action dimensions).
CONTROL_ENVS = ("Hopper-v5", "HalfCheetah-v5")

#: Columns of the per-run table, in order.
CONTROL_COLUMNS = ["env", "variant", "noise", "seed", "steps", "mean_return", "max_return",
                   "final_eval_return", "episodes", "filter_taps", "reward_noise", "preset",
                   "budget", "steps_per_s"]


@dataclass(frozen=True)
class Budget:
    """How much experience a comparison gets.

    Attributes
    ----------
    name : str
    steps : int
        Environment steps per run (one gradient update per step after the paper's
        5 000 warm-up steps).
    seeds : int
        Runs per cell (the same seeds ``0 .. seeds - 1`` in every cell).
    eval_every, eval_episodes : int
        Deterministic evaluations of the policy (noise-free environment); every run ends
        with one.
    """

    name: str
    steps: int
    seeds: int
    eval_every: int
    eval_episodes: int


#: ``small``: the floor this project commits results at; ``paper``: the paper's length.
BUDGETS = {
    "small": Budget("small", steps=30_000, seeds=5, eval_every=5_000, eval_episodes=5),
    "paper": Budget("paper", steps=1_000_000, seeds=30, eval_every=10_000, eval_episodes=10),
}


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


def _budget(budget) -> Budget:
    if isinstance(budget, Budget):
        return budget
    if budget not in BUDGETS:
        raise ValidationError(f"budget must be one of {', '.join(BUDGETS)}, got {budget!r}")
    return BUDGETS[budget]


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


def detectable_effect(std_a: float, n_a: int, std_b: float, n_b: int, *,
                      level: float = 0.05, power: float = 0.8) -> float:
    """The smallest difference of means a two-sided Welch test at ``level`` detects with
    probability ``power``, for samples of these sizes and standard deviations.

    ``(t_{1 - level/2, nu} + t_{power, nu}) sqrt(std_a^2/n_a + std_b^2/n_b)`` with ``nu`` the
    Welch-Satterthwaite degrees of freedom (the usual normal-shift approximation with the
    t quantiles). ``nan`` with fewer than 2 runs in a sample.

    Examples
    --------
    >>> round(detectable_effect(1.0, 5, 1.0, 5), 2)  # 5 seeds each: about 2 std
    2.02
    """
    from scipy import stats as st

    if n_a < 2 or n_b < 2:
        return math.nan
    va, vb = std_a**2 / n_a, std_b**2 / n_b
    se = math.sqrt(va + vb)
    if se == 0:
        return 0.0
    nu = (va + vb) ** 2 / (va**2 / (n_a - 1) + vb**2 / (n_b - 1))
    return float((st.t.ppf(1 - level / 2, nu) + st.t.ppf(power, nu)) * se)


def control_verdicts(table: pd.DataFrame, *, level: float = 0.05, power: float = 0.8,
                     seeds: int | None = None) -> pd.DataFrame:
    """The paper's statistics per ``(env, noise)`` cell and statistic.

    Parameters
    ----------
    table : DataFrame
        :func:`control_table` rows (or ``figures/continuous_control.csv``).
    level, power : float
        Welch test level (two-sided) and the power at which the detectable effect is
        quoted.
    seeds : int, optional
        Runs a cell needs per variant to be decided (default: the budget's, or 2).

    Returns
    -------
    DataFrame
        One row per ``(env, noise, statistic)`` with ``statistic`` in ``mean_return``,
        ``max_return``: ``n_plain``, ``n_bandlimited``, ``plain_mean``, ``plain_std``,
        ``bandlimited_mean``, ``bandlimited_std``, ``delta`` (band-limited minus plain),
        ``t_stat`` and ``p_value`` (``scipy.stats.ttest_ind(..., equal_var=False)``),
        ``detectable`` (:func:`detectable_effect`), ``steps``, ``budget`` and ``verdict``:
        ``band-limited higher`` / ``plain higher`` when ``p < level``, else ``no
        difference detected``, or ``undecided`` while a cell has too few finished runs.

    Examples
    --------
    >>> t = pd.DataFrame(dict(env="E", noise="off", variant=["plain"] * 3 + ["bandlimited"] * 3,
    ...     seed=[0, 1, 2] * 2, steps=100, budget="small",
    ...     mean_return=[1.0, 2, 3, 3, 4, 5], max_return=[2.0, 3, 4, 4, 5, 6]))
    >>> v = control_verdicts(t, seeds=3)
    >>> v[["statistic", "delta", "t_stat", "verdict"]]
        statistic  delta    t_stat                  verdict
    0  mean_return    2.0  2.44949  no difference detected
    1   max_return    2.0  2.44949  no difference detected
    """
    from scipy import stats as st

    missing = [c for c in ("env", "noise", "variant", "seed", "mean_return", "max_return")
               if c not in table.columns]
    if missing:
        raise ValidationError(f"table: missing columns {', '.join(missing)} (a per-run table "
                              "of control_table)")
    rows = []
    for (env, noise), cell in table.groupby(["env", "noise"], sort=False):
        need = seeds
        if need is None:
            name = str(cell["budget"].iloc[0]) if "budget" in cell else ""
            need = BUDGETS[name].seeds if name in BUDGETS else 2
        for statistic in ("mean_return", "max_return"):
            a = cell.loc[cell.variant == "plain", statistic].to_numpy(dtype=float)
            b = cell.loc[cell.variant == "bandlimited", statistic].to_numpy(dtype=float)
            row = dict(env=env, noise=noise, statistic=statistic, n_plain=a.size,
                       n_bandlimited=b.size,
                       plain_mean=a.mean() if a.size else math.nan,
                       plain_std=a.std(ddof=1) if a.size > 1 else math.nan,
                       bandlimited_mean=b.mean() if b.size else math.nan,
                       bandlimited_std=b.std(ddof=1) if b.size > 1 else math.nan)
            row["delta"] = row["bandlimited_mean"] - row["plain_mean"]
            decided = min(a.size, b.size) >= max(need, 2)
            if decided:
                t, p = st.ttest_ind(b, a, equal_var=False)
                row.update(t_stat=float(t), p_value=float(p),
                           detectable=detectable_effect(row["plain_std"], a.size,
                                                        row["bandlimited_std"], b.size,
                                                        level=level, power=power))
                row["verdict"] = ("no difference detected" if not p < level else
                                  "band-limited higher" if t > 0 else "plain higher")
            else:
                row.update(t_stat=math.nan, p_value=math.nan, detectable=math.nan,
                           verdict=f"undecided ({min(a.size, b.size)} of {need} runs per "
                           "variant finished)")
            row["steps"] = int(cell["steps"].min()) if "steps" in cell else 0
            row["budget"] = str(cell["budget"].iloc[0]) if "budget" in cell else ""
            rows.append(row)
    return pd.DataFrame(rows)
