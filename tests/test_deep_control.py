"""The continuous-control experiment (fourier_sac.deep.control, fourier-sac control)."""

import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("torch")

from conftest import run_cli  # noqa: E402

from fourier_sac.continuous_control import CONTROL_COLUMNS, read_control_table  # noqa: E402
from fourier_sac.deep.control import (  # noqa: E402
    control_configs,
    control_experiment,
    control_table,
    reward_noise_std,
)
from fourier_sac.errors import ValidationError  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# the small network from step 1000: 210 updates and one training episode (200 steps) past
# the warm-up per run, a few seconds for the 8 runs
TINY = dict(envs=["Pendulum-v1"], seeds=2, steps=1210, preset_name="fast", max_workers=2,
            progress=False)


run = run_cli


def test_configs_are_the_papers_cells():
    for env, taps in (("Hopper-v5", 3), ("HalfCheetah-v5", 4), ("Pendulum-v1", 2)):
        cfgs = control_configs(env)
        assert list(cfgs) == ["plain", f"bandlimited-K{taps}", "plain+noise",
                              f"bandlimited-K{taps}+noise"]
        plain, band = cfgs["plain"], cfgs[f"bandlimited-K{taps}"]
        assert (plain.filter_taps, band.filter_taps) == (0, taps)
        assert cfgs["plain+noise"].reward_noise == reward_noise_std(env) > 0
        assert plain.reward_noise == 0
        # the paper's Appendix A in every cell, differing only in filter and noise
        for c in cfgs.values():
            assert (c.q_lr, c.batch_size, c.learning_starts, c.actor_q, c.steps) == (
                0.003, 256, 5000, "mean", 30_000)
        assert band.replace(filter_taps=0) == plain


@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    out = tmp_path_factory.mktemp("control")
    table = control_experiment(out, **TINY)
    return out, table


def test_table_has_one_row_per_run_with_noise_free_returns(experiment):
    out, table = experiment
    assert list(table.columns) == CONTROL_COLUMNS
    assert len(table) == 8
    assert (table.groupby(["variant", "noise"]).seed.apply(sorted).map(tuple)
            == (0, 1)).all()
    assert (table.steps == 1210).all() and (table.preset == "fast").all()
    for r in table.itertuples():
        label = ("plain" if r.variant == "plain" else "bandlimited-K2") + (
            "+noise" if r.noise == "on" else "")
        m = pd.read_csv(out / "Pendulum-v1" / label / f"seed-{r.seed}" / "metrics.csv")
        train = m[m.event == "train"]
        learned = train[train.step > 1000]           # past the fast preset's warm-up
        assert len(learned) >= 1 and len(learned) < len(train)
        # recomputed from the run's own metrics: the environment's reward, not the noisy one
        assert r.mean_return == pytest.approx(learned.episode_return_noiseless.mean())
        assert r.max_return == pytest.approx(learned.episode_return_noiseless.max())
        assert r.final_eval_return == pytest.approx(
            m[m.event == "eval"].eval_return.iloc[-1])
        if r.noise == "on":
            assert not np.allclose(train.episode_return, train.episode_return_noiseless)
    written = read_control_table(out / "continuous_control.csv")
    pd.testing.assert_frame_equal(written.reset_index(drop=True), table, check_dtype=False)
    # fewer steps and seeds than the small budget: recorded as a custom budget
    assert written.attrs["provenance"]["settings"]["experiments"]["Pendulum-v1"] == dict(
        budget="custom", steps=1210, preset="fast", seeds=[0, 1])
    assert (table.budget == "custom").all()


def test_rerun_keeps_finished_runs_and_finishes_the_rest(experiment, tmp_path):
    src, table = experiment
    out = tmp_path / "copy"
    shutil.copytree(src, out)
    lost = out / "Pendulum-v1" / "plain+noise" / "seed-1"
    shutil.rmtree(lost)                       # a run that never finished
    kept = out / "Pendulum-v1" / "plain" / "seed-0" / "metrics.csv"
    before = kept.stat().st_mtime_ns
    again = control_experiment(out, **TINY)
    assert kept.stat().st_mtime_ns == before  # finished runs are not trained again
    assert (lost / "done.json").exists()
    # the same seed gives the same run
    pd.testing.assert_frame_equal(again.drop(columns="steps_per_s"),
                                  table.drop(columns="steps_per_s"))


def test_another_experiment_in_the_folder_is_refused_then_replaced_on_request(experiment,
                                                                            tmp_path):
    src, _ = experiment
    out = tmp_path / "copy"
    shutil.copytree(src, out)
    with pytest.raises(ValidationError, match=r"another experiment \(steps: 1210 there, "
                                              r"1220 here\)"):
        control_experiment(out, **dict(TINY, steps=1220))
    assert len(control_table(out)) == 8       # nothing was touched
    table = control_experiment(out, **dict(TINY, steps=1220, seeds=1, force=True))
    assert len(table) == 4 and (table.steps == 1220).all()


def test_cli_runs_draws_and_writes_the_appendix(experiment, tmp_path):
    src, _ = experiment
    out = tmp_path / "run"
    shutil.copytree(src, out)
    code, stdout, _ = run(["control", "--env", "Pendulum-v1", "--preset", "fast", "--steps",
                           "1210", "--seeds", "2", "--out", str(out), "--quiet"])
    assert code == 0 and stdout == ""
    png = out / "continuous_control.png"
    from fourier_sac.provenance import read_provenance

    assert read_provenance(png)["settings"]["figure"] == "continuous_control"
    # --write replaces the control section and rows C19-C20 only
    appendix = tmp_path / "appendix.md"
    original = (ROOT / "paper_appendix.md").read_text()
    appendix.write_text(original)
    code, stdout, _ = run(["control", "--from", str(out / "continuous_control.csv"),
                           "--write", str(appendix)])
    assert code == 0 and "Pendulum-v1" in stdout
    new = appendix.read_text()

    def outside(text):
        """The appendix without the control section and rows C19-C20."""
        head, rest = text.split("<!-- control:start -->", 1)
        tail = rest.split("<!-- control:end -->", 1)[1]
        return [ln for ln in (head + tail).splitlines()
                if not ln.startswith(("| C19 ", "| C20 "))]

    assert outside(new) == outside(original)          # everything else byte for byte
    from fourier_sac.continuous_control import control_markdown, control_verdicts

    section = new.split("<!-- control:start -->", 1)[1].split("<!-- control:end -->", 1)[0]
    table = read_control_table(out / "continuous_control.csv")
    assert section.strip() == control_markdown(control_verdicts(table))
    lines = new.splitlines()
    c19 = next(ln for ln in lines if ln.startswith("| C19 "))
    # the experiment asked for 2 seeds, so 2 decide it; the verdict names that budget
    assert "Pendulum-v1 (2 seeds x 1210 steps): mean t " in c19


@pytest.mark.parametrize("argv, message", [
    (["control"], "--out: required"),
    (["control", "--from", "nope.csv"], "--from: nope.csv does not exist"),
    (["control", "--env", "Hoper-v5", "--out", "OUT"], "unknown environment 'Hoper-v5'"),
    (["control", "--from", "BAD", "--out", "OUT"], "--from: give either --out"),
    (["control", "--from", "BAD"], "is not a per-run table (missing columns env"),
    (["control", "--seeds", "0", "--out", "OUT"], "--seeds: must be > 0"),
])
def test_cli_bad_input_is_one_line(tmp_path, argv, message):
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    argv = [str(tmp_path / "out") if a == "OUT" else str(bad) if a == "BAD" else a
            for a in argv]
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        code, _, err = run(argv)
    finally:
        os.chdir(cwd)
    assert code == 2 and message in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_cli_on_a_dask_scheduler_gives_the_same_runs(experiment, tmp_path):
    """--scheduler ADDRESS: the runs execute on the cluster's workers, and a run is the
    same wherever it runs (seeded)."""
    distributed = pytest.importorskip("dask.distributed")
    _, table = experiment
    out = tmp_path / "cluster"
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        code, _, err = run(["control", "--env", "Pendulum-v1", "--preset", "fast", "--steps",
                            "1210", "--seeds", "1", "--out", str(out), "--scheduler",
                            cluster.scheduler_address, "--quiet"])
    assert code == 0, err
    got = read_control_table(out / "continuous_control.csv").drop(columns="steps_per_s")
    want = table[table.seed == 0].drop(columns="steps_per_s").reset_index(drop=True)
    pd.testing.assert_frame_equal(got, want, check_dtype=False)


def test_a_table_of_other_runs_is_not_rewritten(experiment, tmp_path):
    """An --out whose continuous_control.csv lists runs that are not in its folders (the
    committed figures/ table, say) is refused: rewriting it would drop them."""
    out = tmp_path / "figs"
    out.mkdir()
    shutil.copy(ROOT / "figures" / "continuous_control.csv", out)
    before = (out / "continuous_control.csv").read_bytes()
    with pytest.raises(ValidationError, match=r"lists \d+ run\(s\) that are not in"):
        control_experiment(out, **TINY)
    assert (out / "continuous_control.csv").read_bytes() == before
    assert not (out / "Pendulum-v1").exists()


def test_finished_runs_must_be_the_experiments(experiment, tmp_path):
    src, _ = experiment
    out = tmp_path / "copy"
    shutil.copytree(src, out)
    cfg = out / "Pendulum-v1" / "plain" / "seed-0" / "config.json"
    import json

    d = json.loads(cfg.read_text())
    d["hidden"] = 17
    cfg.write_text(json.dumps(d))
    with pytest.raises(ValidationError, match="finished run of another configuration"):
        control_experiment(out, **TINY)
    # a damaged finished run is named, not a traceback
    cfg.write_text("{")
    with pytest.raises(ValidationError, match=r"config.json is damaged"):
        control_experiment(out, **TINY)
    (out / "Pendulum-v1" / "plain" / "seed-0" / "metrics.csv").write_text("")
    with pytest.raises(ValidationError, match="finished run .* is damaged"):
        control_table(out)


def test_a_damaged_record_is_replaced_with_force(experiment, tmp_path):
    src, table = experiment
    out = tmp_path / "copy"
    shutil.copytree(src, out)
    (out / "Pendulum-v1" / "experiment.json").write_text("{bad")
    with pytest.raises(ValidationError, match="experiment.json is damaged"):
        control_experiment(out, **TINY)
    again = control_experiment(out, **dict(TINY, seeds=1, force=True))
    assert len(again) == 4


@pytest.mark.parametrize("envs, message", [
    (["CartPole-v1"], "must have a 1-D Box action space, got Discrete"),
    (["phys2d/Pendulum-v0"], "cannot name a task folder"),
])
def test_tasks_that_cannot_run_are_refused_before_anything_is_written(tmp_path, envs,
                                                                       message):
    with pytest.raises(ValidationError, match=message):
        control_experiment(tmp_path / "o", **dict(TINY, envs=envs))
    assert not (tmp_path / "o").exists()


def test_no_updates_is_refused(tmp_path):
    with pytest.raises(ValidationError, match="steps must exceed the 1000 warm-up steps"):
        control_experiment(tmp_path / "o", **dict(TINY, steps=1000))


def test_one_experiment_at_a_time_in_a_folder(tmp_path):
    import fcntl

    out = tmp_path / "o"
    out.mkdir()
    held = os.open(out, os.O_RDONLY)
    try:
        fcntl.flock(held, fcntl.LOCK_EX)
        with pytest.raises(ValidationError, match="another fourier-sac control is running"):
            control_experiment(out, **TINY)
    finally:
        os.close(held)
    assert list(out.iterdir()) == []


MARKERS = ("<!-- claims:start -->\n<!-- claims:end -->\n"
           "<!-- control:end --> <!-- control:start -->\n")


@pytest.mark.parametrize("argv, message", [
    (["--figure", "x.svg"], "--figure: must be a .png file"),
    (["--env", "Hopper-v5"], "--env applies to running the experiment"),
    (["--write", "APPX"], "has <!-- control:end --> before <!-- control:start -->"),
])
def test_cli_from_options(experiment, tmp_path, argv, message):
    src, _ = experiment
    appendix = tmp_path / "a.md"
    appendix.write_text(MARKERS)
    argv = [str(appendix) if a == "APPX" else a for a in argv]
    code, _, err = run(["control", "--from", str(src / "continuous_control.csv"), *argv])
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert appendix.read_text() == MARKERS


def test_cli_from_an_empty_table(tmp_path):
    from fourier_sac.provenance import write_csv

    empty = tmp_path / "e.csv"
    write_csv(pd.DataFrame(columns=CONTROL_COLUMNS), empty)
    code, _, err = run(["control", "--from", str(empty)])
    assert code == 2 and "holds no finished run" in err


def test_cli_from_a_folder_or_a_damaged_table(tmp_path):
    code, _, err = run(["control", "--from", str(tmp_path)])
    assert code == 2 and "is a folder; give the continuous_control.csv in it" in err
    bad = tmp_path / "bad.csv"
    bad.write_text("# fourier_sac: {not json\n" + ",".join(CONTROL_COLUMNS) + "\n")
    code, _, err = run(["control", "--from", str(bad)])
    assert code == 2 and "first line is not a fourier_sac record" in err
    assert len(err.strip().splitlines()) == 1
