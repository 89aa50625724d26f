"""The continuous-control verdicts (fourier_sac.continuous_control) and the committed table."""

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats as st

from fourier_sac.continuous_control import (
    CONTROL_COLUMNS,
    claim_verdict,
    control_markdown,
    control_verdicts,
    detectable_effect,
    read_control_table,
)
from fourier_sac.errors import ValidationError

ROOT = Path(__file__).resolve().parents[1]
TABLE = ROOT / "figures" / "continuous_control.csv"


def _table(plain, band, *, env="E", noise="off", steps=100, budget="small"):
    """A per-run table with these mean returns (max return = mean + 1)."""
    plain, band = np.asarray(plain, float), np.asarray(band, float)
    return pd.DataFrame(dict(
        env=env, noise=noise, variant=["plain"] * plain.size + ["bandlimited"] * band.size,
        seed=list(range(plain.size)) + list(range(band.size)), steps=steps, budget=budget,
        mean_return=np.r_[plain, band], max_return=np.r_[plain, band] + 1.0))


@pytest.mark.parametrize("n_a, std_a, n_b, std_b", [(5, 1.0, 5, 1.0), (5, 1.0, 5, 3.0),
                                                    (10, 2.0, 10, 1.0), (6, 1.0, 12, 2.0)])
def test_detectable_effect_has_the_stated_power(n_a, std_a, n_b, std_b):
    """At the quoted shift a Welch test at 5 % rejects in about 80 % of normal samples
    (20 000 Monte Carlo trials: standard error 0.003; the t-quantile formula is an
    approximation that runs 1-3 points under 0.8 at these sizes)."""
    delta = detectable_effect(std_a, n_a, std_b, n_b)
    rng = np.random.default_rng(n_a + 7 * n_b)
    a = rng.normal(0.0, std_a, (20_000, n_a))
    b = rng.normal(delta, std_b, (20_000, n_b))
    _, p = st.ttest_ind(b, a, axis=1, equal_var=False)
    assert 0.75 <= (p < 0.05).mean() <= 0.83
    # a quarter of the shift is rarely detected
    b = rng.normal(delta / 4, std_b, (20_000, n_b))
    _, p = st.ttest_ind(b, a, axis=1, equal_var=False)
    assert (p < 0.05).mean() < 0.2


def test_detectable_effect_edge_cases():
    assert math.isnan(detectable_effect(1.0, 1, 1.0, 5))
    assert detectable_effect(0.0, 5, 0.0, 5) == 0.0
    # more seeds detect smaller effects, about as 1/sqrt(n)
    ratio = detectable_effect(1.0, 20, 1.0, 20) / detectable_effect(1.0, 80, 1.0, 80)
    assert ratio == pytest.approx(2.0, rel=0.05)


def test_verdicts_are_welch_t_computed_by_hand():
    rng = np.random.default_rng(3)
    plain, band = rng.normal(10, 2, 5), rng.normal(12, 4, 7)
    v = control_verdicts(_table(plain, band), seeds=5).set_index("statistic")
    va, vb = plain.var(ddof=1) / 5, band.var(ddof=1) / 7
    t = (band.mean() - plain.mean()) / math.sqrt(va + vb)
    nu = (va + vb) ** 2 / (va**2 / 4 + vb**2 / 6)
    p = 2 * st.t.sf(abs(t), nu)
    for stat in ("mean_return", "max_return"):   # max = mean + 1: the same test
        assert v.t_stat[stat] == pytest.approx(t, rel=1e-12)
        assert v.p_value[stat] == pytest.approx(p, rel=1e-10)
        assert v.delta[stat] == pytest.approx(band.mean() - plain.mean(), rel=1e-12)
        assert (v.n_plain[stat], v.n_bandlimited[stat]) == (5, 7)


def test_verdict_words_follow_the_test():
    plain = [0.0, 1.0, 2.0, 1.0, 0.5]
    higher = control_verdicts(_table(plain, np.add(plain, 10)), seeds=5)
    assert set(higher.verdict) == {"band-limited higher"}
    lower = control_verdicts(_table(plain, np.subtract(plain, 10)), seeds=5)
    assert set(lower.verdict) == {"plain higher"}
    same = control_verdicts(_table(plain, plain[::-1]), seeds=5)
    assert set(same.verdict) == {"no difference detected"}
    few = control_verdicts(_table(plain[:3], plain[:2]), seeds=5)
    assert few.verdict.str.startswith("undecided (2 of 5").all()
    assert few.t_stat.isna().all()
    # the budget's seeds are the default requirement
    assert control_verdicts(_table(plain[:4], plain[:4])).verdict.str.startswith(
        "undecided (4 of 5").all()


def test_claim_verdict_over_tasks():
    plain = [0.0, 1.0, 2.0, 1.0, 0.5]
    up = _table(plain, np.add(plain, 10), env="A")
    flat = _table(plain, plain[::-1], env="B")
    down = _table(plain, np.subtract(plain, 10), env="C")
    value, text = claim_verdict(control_verdicts(up, seeds=5), "off")
    assert (value, text.split(":")[0]) == (1.0, "holds")
    value, text = claim_verdict(control_verdicts(pd.concat([up, flat]), seeds=5), "off")
    assert (value, text.split(":")[0]) == (0.5, "mixed")
    assert "B (5 seeds x 100 steps)" in text and "at 80 % power" in text
    value, text = claim_verdict(control_verdicts(pd.concat([up, down]), seeds=5), "off")
    assert text.startswith("contradicted")
    value, text = claim_verdict(control_verdicts(_table(plain[:2], plain[:2]), seeds=5), "off")
    assert math.isnan(value) and text.startswith("undecided")
    # a noise setting without runs is undecided, not an error
    value, text = claim_verdict(control_verdicts(up, seeds=5), "on")
    assert math.isnan(value) and text == "undecided (no runs)"


def test_read_control_table_rejects_other_files(tmp_path):
    with pytest.raises(ValidationError, match="does not exist"):
        read_control_table(tmp_path / "missing.csv")
    other = tmp_path / "other.csv"
    other.write_text("a,b\n1,2\n")
    with pytest.raises(ValidationError, match="missing columns env"):
        read_control_table(other)
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(ValidationError, match="not a per-run table"):
        read_control_table(empty)


def _damaged(tmp_path, name, first_line=None, column=None, value=None, row=0):
    """A copy of the committed table with its record line or one cell replaced."""
    lines = TABLE.read_text().splitlines(keepends=True)
    if first_line is not None:
        lines[0] = first_line + "\n"
    if column is not None:
        header = lines[1].rstrip("\n").split(",")
        cells = lines[2 + row].rstrip("\n").split(",")
        cells[header.index(column)] = value
        lines[2 + row] = ",".join(cells) + "\n"
    path = tmp_path / name
    path.write_text("".join(lines))
    return path


@pytest.mark.parametrize(("damage", "message"), [
    (dict(first_line="# fourier_sac: {not json"), "first line is not a fourier_sac record"),
    (dict(first_line="# fourier_sac: [1, 2]"), "record is not a JSON object"),
    (dict(first_line='# fourier_sac: {"settings": "x"}'), "settings are not an object"),
    (dict(column="mean_return", value="abc"), r"column mean_return must hold numbers, "
                                               r"got 'abc' in row 1"),
    (dict(column="seed", value="x", row=3), r"column seed must hold whole numbers, got 'x' "
                                            r"in row 4"),
    (dict(column="seed", value="1.5"), r"whole numbers, got 1.5 in row 1"),
    (dict(column="steps", value="100"), r"runs of HalfCheetah-v5 have different lengths "
                                        r"\(100, 30000 steps\)"),
    (dict(column="variant", value="plainn"), "variant must be one of plain, bandlimited"),
    (dict(column="noise", value="maybe"), "noise must be one of off, on"),
])
def test_read_control_table_refuses_damaged_tables_in_one_line(tmp_path, damage, message):
    path = _damaged(tmp_path, "t.csv", **damage)
    with pytest.raises(ValidationError, match=message) as err:
        read_control_table(path)
    assert "\n" not in str(err.value) and str(path) in str(err.value)


def test_read_control_table_keeps_a_missing_return_and_types_the_columns(tmp_path):
    table = read_control_table(_damaged(tmp_path, "t.csv", column="max_return", value=""))
    assert math.isnan(table.max_return.iloc[0]) and table.seed.dtype.kind == "i"
    assert table.steps.dtype.kind == "i" and table.mean_return.dtype.kind == "f"


def test_committed_table_is_whole_and_is_the_appendix():
    """figures/continuous_control.csv: one row per finished run, the same seeds in the
    cells of a task, and the appendix's per-cell table is what the file gives."""
    table = read_control_table(TABLE)
    assert list(table.columns) == CONTROL_COLUMNS
    assert (table.mean_return <= table.max_return + 1e-9).all()
    assert not table.duplicated(["env", "variant", "noise", "seed"]).any()
    assert set(table.variant) <= {"plain", "bandlimited"} and set(table.noise) <= {"off", "on"}
    record = table.attrs["provenance"]["settings"]
    assert record["what"] == "continuous_control"
    assert set(table.env) <= set(record["experiments"])
    pendulum = table[table.env == "Pendulum-v1"]
    assert len(pendulum) == 40 and (pendulum.steps == 10_000).all()   # the 10-seed row
    text = (ROOT / "paper_appendix.md").read_text()
    section = text.split("<!-- control:start -->", 1)[1].split("<!-- control:end -->", 1)[0]
    assert section.strip() == control_markdown(control_verdicts(table))


def test_a_run_counts_once():
    t = _table([0.0, 1.0, 2.0], [1.0, 2.0, 3.0])
    with pytest.raises(ValidationError, match="appears more than once"):
        control_verdicts(pd.concat([t, t.iloc[:1]]), seeds=3)


def test_a_claim_waits_for_every_task():
    plain = [0.0, 1.0, 2.0, 1.0, 0.5]
    done = _table(plain, np.add(plain, 10), env="A")
    running = _table(plain[:2], plain[:3], env="B")
    value, text = claim_verdict(control_verdicts(pd.concat([done, running]), seeds=5), "off")
    assert math.isnan(value)
    assert text.startswith("undecided: A (5 seeds x 100 steps): mean t ")
    assert "B: undecided (2 of 5 runs per variant finished)" in text


def test_non_finite_and_constant_samples():
    plain = [0.0, 1.0, 2.0]
    nan = control_verdicts(_table(plain, [1.0, np.nan, 2.0]), seeds=3)
    assert set(nan.verdict) == {"undecided (a run has no finite return)"}
    assert not nan.decided.any()
    flat = control_verdicts(_table([1.0, 1.0, 1.0], [2.0, 2.0, 2.0]), seeds=3)
    assert flat.decided.all() and set(flat.verdict) == {"band-limited higher"}
    assert (flat.t_stat == np.inf).all() and (flat.p_value == 0).all()
    value, text = claim_verdict(flat, "off")
    assert value == 1.0 and text.startswith("holds")


def test_required_seeds_come_from_the_experiment_record():
    t = _table([0.0, 1.0, 2.0], [1.0, 2.0, 3.0])
    t.attrs["provenance"] = {"settings": {"experiments": {"E": {"seeds": [0, 1, 2, 3]}}}}
    off = control_verdicts(t).query("noise == 'off'")
    assert off.verdict.str.startswith("undecided (3 of 4").all()
    t.attrs["provenance"]["settings"]["experiments"]["E"]["seeds"] = [0, 1, 2]
    v = control_verdicts(t)
    assert v.query("noise == 'off'").decided.all()
    # the noise-on cells of the experiment have no run yet
    assert set(v.query("noise == 'on'").verdict) == {"undecided (0 of 3 runs per variant "
                                                     "finished)"}


def test_a_task_without_finished_runs_is_an_undecided_cell():
    plain = [0.0, 1.0, 2.0, 1.0, 0.5]
    t = _table(plain, np.add(plain, 10), env="A")
    t.attrs["provenance"] = {"settings": {"experiments": {
        "A": {"seeds": list(range(5)), "steps": 100},
        "B": {"seeds": list(range(5)), "steps": 300, "budget": "small"}}}}
    v = control_verdicts(t)
    b = v[v.env == "B"]
    assert len(b) == 4 and not b.decided.any()
    assert set(b.verdict) == {"undecided (0 of 5 runs per variant finished)"}
    value, text = claim_verdict(v, "off")
    assert np.isnan(value) and text.startswith("undecided: A (5 seeds x 100 steps)")
    assert "B: undecided (0 of 5" in text


def test_markdown_shows_no_spread_for_one_run_and_dashes_for_none():
    """A cell with one run has no standard deviation, one with none no mean: the table
    says so instead of printing NaN."""
    two = _table([1.0, 3.0], [5.0])
    lines = control_markdown(control_verdicts(two)).splitlines()[2:]
    mean_row = next(line for line in lines if "mean return" in line).split(" | ")
    assert mean_row[4] == "2 +- 1.41" and mean_row[5] == "5" and mean_row[6] == "+3"
    none = control_verdicts(_table([1.0, 3.0], []))
    row = control_markdown(none).splitlines()[2].split(" | ")
    assert row[5] == "-" and row[6] == "-" and "nan" not in control_markdown(none)
