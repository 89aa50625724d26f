"""Experiments over configs x seeds through executors, statistics, plots and the CLI."""

import json
from concurrent.futures import Executor

import numpy as np
import pandas as pd
import pytest

import fourier_sac as fs

pytest.importorskip("torch")
pytest.importorskip("gymnasium")

from fourier_sac.deep import (  # noqa: E402
    Trainer,
    compare_variants,
    plot_learning_curves,
    preset,
    run_experiments,
    run_statistics,
)
from fourier_sac.deep.cli import main  # noqa: E402


def _tiny(**kw):
    base = dict(steps=400, learning_starts=200, hidden=16, batch_size=32)
    base.update(kw)
    return preset("fast", **base)


class NoSubmit(Executor):
    """Fails the test if anything is submitted (all runs must be skipped)."""

    def submit(self, fn, /, *args, **kwargs):
        raise AssertionError(f"unexpected submission of {args}")


def test_process_pool_runs_variants_and_skips_finished_runs(tmp_path):
    configs = [_tiny(), _tiny(filter_taps=2)]
    df = run_experiments(configs, seeds=[0, 1], out=tmp_path, max_workers=2, progress=False)
    assert set(df.variant) == {"plain", "bandlimited-K2"} and set(df.seed) == {0, 1}
    assert df.groupby(["variant", "seed"]).size().tolist() == [2, 2, 2, 2]
    for label in ("plain", "bandlimited-K2"):
        for seed in (0, 1):
            run = tmp_path / label / f"seed-{seed}"
            assert json.loads((run / "config.json").read_text())["seed"] == seed
            assert (run / "done.json").exists()
    # seeds matter, variants with the same seed share the warm-up episode
    a = df[(df.variant == "plain")].set_index(["seed", "step"]).episode_return
    assert a[(0, 400)] != a[(1, 400)]
    again = run_experiments(configs, seeds=[0, 1], out=tmp_path, executor=NoSubmit(),
                            progress=False)
    pd.testing.assert_frame_equal(df, again)


def test_dask_local_cluster_executor_resumes_an_interrupted_run(tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    cfg = _tiny(steps=600, checkpoint_every=200, name="v")
    # an interrupted run: checkpoint at step 200, stopped at 300
    Trainer(cfg.replace(seed=3), tmp_path / "v" / "seed-3").run(until=300)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        df = run_experiments({"v": cfg}, seeds=[3], out=tmp_path,
                             executor=client.get_executor(), progress=False)
    assert df.step[df.event == "train"].tolist() == [200, 400, 600]
    uninterrupted = Trainer(cfg.replace(seed=3)).run()
    np.testing.assert_array_equal(df.episode_return.dropna().to_numpy(),
                                  uninterrupted.episode_return.dropna().to_numpy())


def _fake_metrics():
    rng = np.random.default_rng(0)
    rows = []
    for variant, shift in (("plain", 0.0), ("filtered", 50.0)):
        for seed in range(5):
            for step in range(200, 2001, 200):
                rows.append(dict(variant=variant, seed=seed, event="train", step=step,
                                 episode_return=-1000 + step / 2 + shift + rng.normal(0, 20)))
    return pd.DataFrame(rows)


def test_statistics_follow_the_papers_tables():
    from scipy import stats as st

    m = _fake_metrics()
    s = run_statistics(m)
    assert len(s) == 10
    one = m[(m.variant == "plain") & (m.seed == 2)].episode_return
    row = s[(s.variant == "plain") & (s.seed == 2)].iloc[0]
    assert row.max_return == one.max() and row.mean_return == pytest.approx(one.mean())
    table = compare_variants(s, baseline="plain").set_index("variant")
    a = s[s.variant == "filtered"].mean_return
    b = s[s.variant == "plain"].mean_return
    assert table.loc["filtered", "t_stat"] == pytest.approx(st.ttest_ind(a, b, equal_var=False)[0])
    assert table.loc["filtered", "delta"] == pytest.approx(a.mean() - b.mean())
    assert table.loc["filtered", "std"] == pytest.approx(a.std(ddof=1))
    assert table.loc["filtered", "t_stat"] > 3  # a 50-point shift with 20-point noise
    with pytest.raises(ValueError, match="baseline must be one of the variants"):
        compare_variants(s, baseline="nope")


def test_learning_curve_plot_is_written(tmp_path):
    fig = plot_learning_curves(_fake_metrics(), tmp_path / "curves.png")
    assert (tmp_path / "curves.png").stat().st_size > 1000
    assert len(fig.axes[0].lines) == 2


def test_cli_writes_metrics_csv(tmp_path, capsys):
    rc = main(["sac", "--env", "Pendulum-v1", "--steps", "300", "--seed", "0", "--filter-taps",
               "3", "--out", str(tmp_path), "--eval-episodes", "1", "--preset", "fast",
               "--learning-starts", "100", "--hidden", "16"])
    assert rc == 0
    df = pd.read_csv(tmp_path / "metrics.csv")
    assert {"step", "episode_return", "eval_return"} <= set(df.columns)
    assert df.episode_return.dropna().size == 1 and df.eval_return.dropna().size == 1
    assert df.step.max() == 300
    cfg = json.loads((tmp_path / "config.json").read_text())
    assert (cfg["filter_taps"], cfg["hidden"], cfg["learning_starts"]) == (3, 16, 100)
    # the run directory records what produced it
    import torch

    record = cfg["provenance"]
    assert record["fourier_sac"] == fs.__version__ and record["torch"] == torch.__version__
    assert record["settings"]["filter_taps"] == 3 and record["settings"]["env"] == "Pendulum-v1"
    assert "metrics in" in capsys.readouterr().out


def test_cli_help_and_errors(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "--filter-taps" in out and "band-limiting sinc filter" in out
    assert main(["--steps", "10", "--discount", "1.5"]) == 2
    err = capsys.readouterr().err
    assert "discount must be in [0, 1), got 1.5" in err and err.count("\n") == 1
