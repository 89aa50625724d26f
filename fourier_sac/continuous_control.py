"""The paper's continuous-control claim, decided from a per-run table.

The experiment itself (:func:`fourier_sac.deep.control.control_experiment`, the
``fourier-sac control`` command) needs the ``deep`` extra; this module holds what reads
its results: the budgets, the per-run table's columns, :func:`detectable_effect` and
:func:`control_verdicts` (the paper's Welch t on the per-run mean and max return), with
numpy, scipy and pandas alone, so that the claims table can be made without torch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._lazy import pandas as pd
from .errors import ValidationError

__all__ = ["Budget", "BUDGETS", "CONTROL_COLUMNS", "detectable_effect", "control_verdicts",
           "read_control_table", "claim_verdict", "control_markdown"]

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


def _budget(budget) -> Budget:
    if isinstance(budget, Budget):
        return budget
    if budget not in BUDGETS:
        raise ValidationError(f"budget must be one of {', '.join(BUDGETS)}, got {budget!r}")
    return BUDGETS[budget]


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


def _required_seeds(table: pd.DataFrame, env: str, cell: pd.DataFrame) -> int:
    """Runs per variant a cell needs: the seeds its experiment asked for (the record of a
    table read from a file), else its budget's, else 2."""
    record = table.attrs.get("provenance", {}).get("settings", {}).get("experiments", {})
    seeds = record.get(env, {}).get("seeds")
    if seeds:
        return len(seeds)
    name = str(cell["budget"].iloc[0]) if "budget" in cell else ""
    return BUDGETS[name].seeds if name in BUDGETS else 2


def control_verdicts(table: pd.DataFrame, *, level: float = 0.05, power: float = 0.8,
                     seeds: int | None = None) -> pd.DataFrame:
    """The paper's statistics per ``(env, noise)`` cell and statistic.

    Parameters
    ----------
    table : DataFrame
        :func:`control_table` rows (or ``figures/continuous_control.csv``); one row per
        ``(env, variant, noise, seed)``.
    level, power : float
        Welch test level (two-sided) and the power at which the detectable effect is
        quoted.
    seeds : int, optional
        Runs a cell needs per variant to be decided. Default: the seeds the experiment
        asked for (in the record of a table read by :func:`read_control_table`), else
        the budget's, else 2.

    Returns
    -------
    DataFrame
        One row per ``(env, noise, statistic)`` with ``statistic`` in ``mean_return``,
        ``max_return``: ``n_plain``, ``n_bandlimited``, ``plain_mean``, ``plain_std``,
        ``bandlimited_mean``, ``bandlimited_std``, ``delta`` (band-limited minus plain),
        ``t_stat`` and ``p_value`` (``scipy.stats.ttest_ind(..., equal_var=False)``),
        ``detectable`` (:func:`detectable_effect`), ``decided``, ``steps``, ``budget`` and
        ``verdict``: ``band-limited higher`` / ``plain higher`` when ``p < level``, else
        ``no difference detected``; ``undecided`` while a cell has too few finished runs
        or a run without a finite return.

    Raises
    ------
    ValidationError
        If a column is missing, or a run appears twice.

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
    twice = table.duplicated(["env", "variant", "noise", "seed"])
    if twice.any():
        r = table[twice].iloc[0]
        raise ValidationError(f"table: run {r.env} {r.variant} noise {r.noise} seed {r.seed} "
                              "appears more than once (a run counts once in a test)")
    rows = []
    for (env, noise), cell in table.groupby(["env", "noise"], sort=False):
        need = seeds if seeds is not None else _required_seeds(table, env, cell)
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
            finite = bool(np.isfinite(a).all() and np.isfinite(b).all())
            enough = min(a.size, b.size) >= max(need, 2)
            row["decided"] = finite and enough
            if row["decided"]:
                if np.ptp(a) == 0 and np.ptp(b) == 0:   # both samples constant: the sign
                    t = math.copysign(math.inf, row["delta"]) if row["delta"] else 0.0
                    p = 0.0 if row["delta"] else 1.0
                else:
                    t, p = st.ttest_ind(b, a, equal_var=False)
                row.update(t_stat=float(t), p_value=float(p),
                           detectable=detectable_effect(row["plain_std"], a.size,
                                                        row["bandlimited_std"], b.size,
                                                        level=level, power=power))
                row["verdict"] = ("no difference detected" if not p < level else
                                  "band-limited higher" if t > 0 else "plain higher")
            else:
                why = (f"{min(a.size, b.size)} of {need} runs per variant finished" if finite
                       else "a run has no finite return")
                row.update(t_stat=math.nan, p_value=math.nan, detectable=math.nan,
                           verdict=f"undecided ({why})")
            row["steps"] = int(cell["steps"].min()) if "steps" in cell else 0
            row["budget"] = str(cell["budget"].iloc[0]) if "budget" in cell else ""
            rows.append(row)
    # tasks of the experiment without a finished run yet are cells too (undecided)
    record = table.attrs.get("provenance", {}).get("settings", {}).get("experiments", {})
    for env, rec in record.items():
        for noise in ("off", "on"):
            if ((table.env == env) & (table.noise == noise)).any():
                continue
            need = seeds if seeds is not None else len(rec.get("seeds", [])) or 2
            for statistic in ("mean_return", "max_return"):
                rows.append(dict(env=env, noise=noise, statistic=statistic, n_plain=0,
                                 n_bandlimited=0, plain_mean=math.nan, plain_std=math.nan,
                                 bandlimited_mean=math.nan, bandlimited_std=math.nan,
                                 delta=math.nan, decided=False, t_stat=math.nan,
                                 p_value=math.nan, detectable=math.nan,
                                 verdict=f"undecided (0 of {need} runs per variant finished)",
                                 steps=int(rec.get("steps", 0)),
                                 budget=str(rec.get("budget", ""))))
    return pd.DataFrame(rows)


#: Columns of the per-run table that hold numbers (a return may be missing: NaN), and
#: those of them that hold whole numbers.
_NUMERIC_COLUMNS = ("seed", "steps", "mean_return", "max_return", "final_eval_return",
                    "episodes", "filter_taps", "reward_noise", "steps_per_s")
_INTEGER_COLUMNS = ("seed", "steps", "episodes", "filter_taps")
_LABELS = {"variant": ("plain", "bandlimited"), "noise": ("off", "on")}


def read_control_table(path) -> pd.DataFrame:
    """Read a ``continuous_control.csv`` (record in ``attrs``), checking what the
    statistics rely on: its columns, numbers where numbers belong (whole ones for
    ``seed``, ``steps``, ``episodes``, ``filter_taps``), the variant and noise labels,
    one run length per task (runs of several budgets are never pooled), and a record
    whose settings are an object. Each refusal is one line naming the file, the column
    and the first offending row (counted from 1 after the header)."""
    from .provenance import read_table

    df = read_table(path, CONTROL_COLUMNS, arg="control", what="a per-run table",
                    written_by="fourier-sac control")

    def refuse(why: str):
        raise ValidationError(f"control: {path} is not a per-run table ({why})")

    def shown(col: str, row: int) -> str:
        value = df[col].iloc[row]
        return repr(value.item() if isinstance(value, np.generic) else value)

    record = df.attrs.get("provenance")
    settings = record.get("settings", {}) if isinstance(record, dict) else {}
    if not isinstance(settings, dict) or not isinstance(settings.get("experiments", {}),
                                                         dict):
        refuse("its fourier_sac record's settings are not an object")
    for col in _NUMERIC_COLUMNS:
        values = pd.to_numeric(df[col], errors="coerce")
        bad = values.isna() & df[col].notna()
        if col in _INTEGER_COLUMNS:
            bad |= values.isna() | (values != values.round()) | ~np.isfinite(values)
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])
            refuse(f"column {col} must hold {'whole ' if col in _INTEGER_COLUMNS else ''}"
                   f"numbers, got {shown(col, row)} in row {row + 1}")
        df[col] = values.astype(int) if col in _INTEGER_COLUMNS else values.astype(float)
    for col, allowed in _LABELS.items():
        bad = ~df[col].isin(allowed)
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])
            refuse(f"column {col} must be one of {', '.join(allowed)}, got "
                   f"{shown(col, row)} in row {row + 1}")
    lengths = df.groupby("env")["steps"].unique()
    mixed = lengths[lengths.map(len) > 1]
    if len(mixed):
        env = mixed.index[0]
        refuse(f"the runs of {env} have different lengths "
               f"({', '.join(str(int(v)) for v in sorted(mixed.iloc[0]))} steps); runs of "
               "one task are compared at one budget, so keep one length per task")
    return df


def _cell_budget(verdicts: pd.DataFrame, env: str) -> str:
    """``"<n> seeds x <steps> steps"`` of one task at one noise setting."""
    g = verdicts[verdicts.env == env]
    n = int(min(g.n_plain.min(), g.n_bandlimited.min()))
    return f"{n} seeds x {int(g.steps.min())} steps"


def claim_verdict(verdicts: pd.DataFrame, noise: str, *, level: float = 0.05
                  ) -> tuple[float, str]:
    """The verdict of "band-limited SAC returns more than SAC" over the tasks of a
    :func:`control_verdicts` table, at one noise setting (``"off"`` / ``"on"``).

    Returns
    -------
    value : float
        The share of the Welch tests (task x {mean, max return}) in which the
        band-limited agent returns significantly more (``p < level``); ``nan`` while a
        task is undecided.
    text : str
        ``undecided`` while any task has too few finished runs (the decided tasks are
        still listed), else ``holds`` (every test significantly higher),
        ``contradicted`` (some test significantly lower), ``mixed``, or ``not detected``
        (no significant test), with each task's budget, its Welch t (p) on the mean and
        max return, and the smallest effect its seeds could detect at 80 % power, which
        bounds what the budget can exclude.

    Examples
    --------
    >>> t = pd.DataFrame(dict(env="E", noise="off", variant=["plain"] * 3 + ["bandlimited"] * 3,
    ...     seed=[0, 1, 2] * 2, steps=100, budget="small",
    ...     mean_return=[1.0, 2, 3, 3, 4, 5], max_return=[2.0, 3, 4, 4, 5, 6]))
    >>> value, text = claim_verdict(control_verdicts(t, seeds=3), "off")
    >>> value, text.split(":")[0]
    (0.0, 'not detected')
    """
    v = verdicts[verdicts.noise == noise]
    if v.empty:
        return math.nan, "undecided (no runs)"
    decided = v[v.decided.astype(bool)]
    open_tasks = [env for env in pd.unique(v.env) if not v[v.env == env].decided.all()]
    higher = (decided.p_value < level) & (decided.t_stat > 0)
    lower = (decided.p_value < level) & (decided.t_stat < 0)
    if open_tasks:
        word = "undecided"
    elif lower.any():
        word = "contradicted"
    elif higher.all():
        word = "holds"
    elif higher.any():
        word = "mixed"
    else:
        word = "not detected"
    parts = []
    for env in pd.unique(v.env):
        if env in open_tasks:
            r = v[v.env == env].iloc[0]
            parts.append(f"{env}: {r.verdict}")
            continue
        g = decided[decided.env == env].set_index("statistic")
        tests = ", ".join(f"{s.split('_')[0]} t {g.t_stat[s]:+.2f} (p {g.p_value[s]:.2f})"
                          for s in ("mean_return", "max_return") if s in g.index)
        mde = " / ".join(f"{g.detectable[s]:.3g} ({s.split('_')[0]})"
                         for s in ("mean_return", "max_return") if s in g.index)
        parts.append(f"{env} ({_cell_budget(v, env)}): {tests}; would detect "
                     f"{mde} at 80 % power")
    value = math.nan if open_tasks or decided.empty else float(higher.mean())
    return value, f"{word}: " + "; ".join(parts)


def control_markdown(verdicts: pd.DataFrame) -> str:
    """The per-cell statistics as a Markdown table (4 significant digits)."""
    lines = ["| task | reward noise | statistic | runs (plain / band-limited) | plain | "
             "band-limited | delta | Welch t (p) | smallest detectable delta | verdict |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    def spread(mean, std):  # "-" where no run, no "+- std" where one run
        if not np.isfinite(mean):
            return "-"
        return f"{mean:.4g}" + (f" +- {std:.3g}" if np.isfinite(std) else "")

    for r in verdicts.itertuples():
        t = f"{r.t_stat:+.3g} ({r.p_value:.2g})" if np.isfinite(r.t_stat) else "-"
        mde = f"{r.detectable:.4g}" if np.isfinite(r.detectable) else "-"
        delta = f"{r.delta:+.4g}" if np.isfinite(r.delta) else "-"
        lines.append(f"| {r.env} ({int(r.steps)} steps) | {r.noise} | "
                     f"{r.statistic.replace('_', ' ')} | {r.n_plain} / {r.n_bandlimited} | "
                     f"{spread(r.plain_mean, r.plain_std)} | "
                     f"{spread(r.bandlimited_mean, r.bandlimited_std)} | {delta} | "
                     f"{t} | {mde} | {r.verdict} |")
    return "\n".join(lines)
