"""Coupling sweeps: agreement with the solver, limits, resumability, executors."""

import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import random_mdp

import fourier_sac as fs
from fourier_sac.analysis.sweeps import aggregate_quantiles, coupling_sweep, point_metrics
from fourier_sac.provenance import read_csv

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def setup():
    mdp = fs.garnet(12, 16, rng=1, discount=0.9)
    basis = fs.FourierBasis(16, cutoff=2, max_frequency=5)
    return mdp, basis


def test_high_temperature_coupling_vanishes_and_targets_agree(setup):
    mdp, basis = setup
    df = coupling_sweep(mdp, basis, temperatures=[0.3, 1e3, 1e5], progress=False)
    hot = df[df.value == 1e5]
    assert (hot.coupling_norm < 1e-3).all()
    assert (hot.v_lh_norm < 1e-6).all() and (hot.delta_lh_norm < 1e-6).all()
    assert abs(hot.error.iloc[0] - hot.error.iloc[1]) < 1e-6
    # coupling decreases with temperature (entropy) for both targets
    for _, g in df.groupby("target"):
        assert np.all(np.diff(g.coupling_norm.to_numpy()) < 0)
        assert np.all(np.diff(g.entropy.to_numpy()) > 0)


def test_sweep_norms_equal_solver_and_dense_blocks(setup):
    mdp, basis = setup
    T = 0.4
    df = coupling_sweep(mdp, basis, temperatures=[T], density=["on-policy", "behaviour"],
                        progress=False)
    pi = fs.soft_value_iteration(mdp, T).policy
    for dname in ("on-policy", "behaviour"):
        if dname == "on-policy":
            n = fs.stationary_density(mdp, pi)
        else:
            n = fs.stationary_density(mdp, fs.boltzmann_policy(np.log(pi), 4.0))
        for target in ("classic", "bandlimited"):
            row = df[(df.density == dname) & (df.target == target)].iloc[0]
            fp = fs.solve_fixed_point(mdp, pi, basis, T, target, n)
            assert row.coupling_norm == pytest.approx(np.linalg.norm(fp.coupling, 2), rel=1e-7)
            blk = fs.projected_blocks(mdp, pi, basis, T, target, n)
            assert row.v_lh_norm == pytest.approx(np.linalg.norm(blk.block("V", "LH")), rel=1e-9)
            assert row.u_lh_norm == pytest.approx(np.linalg.norm(blk.block("U", "LH")), rel=1e-9)
            assert row.delta_lh_norm == pytest.approx(
                np.linalg.norm(blk.block("Delta", "LH")), rel=1e-9)
            assert row.mll_condition == pytest.approx(np.linalg.cond(blk.block("M", "LL")),
                                                      rel=1e-8)
            assert row.radius == pytest.approx(fp.radius, rel=1e-12)
            exact = fs.exact_soft_q(mdp, pi, T)
            err = np.sqrt((n * (fp.q - exact) ** 2).sum() / (n * exact**2).sum())
            assert row.error == pytest.approx(err, rel=1e-9)
    # on-policy the classic target is the N-projection: its error is the best achievable
    on = df[(df.density == "on-policy") & (df.target == "classic")].iloc[0]
    assert on.error == pytest.approx(on.best_error, rel=1e-6)
    bl = df[(df.density == "on-policy") & (df.target == "bandlimited")].iloc[0]
    assert bl.error >= on.best_error * (1 - 1e-9)


def test_other_grids_and_densities(setup):
    mdp, basis = setup
    pi = fs.soft_value_iteration(mdp, 0.5).policy
    df = coupling_sweep(mdp, basis, stds=[0.2, 0.5], temperature=0.1, progress=False,
                        density=["on-policy", "mixed", "replay"])
    assert set(df.density) == {"on-policy", "mixed", "replay"}
    assert len(df) == 2 * 3 * 2 and (~df.singular).all()
    dc = coupling_sweep(mdp, basis, cutoffs=[0, 1, 2, 3], policy=pi, temperature=0.5,
                        progress=False)
    # the cutoff moves columns between bands but the classic fixed point is unchanged
    c = dc[dc.target == "classic"]
    assert np.allclose(c.error, c.error.iloc[0], rtol=1e-9)
    ft = coupling_sweep(mdp, basis, filter_taps=[2, 3], policy=pi, temperature=0.5,
                        progress=False)
    assert {"sinc K=2", "sinc K=3"} <= set(ft.target)
    with pytest.raises(ValueError, match="exactly one of temperatures"):
        coupling_sweep(mdp, basis, temperatures=[1.0], stds=[0.1])
    with pytest.raises(ValueError, match="density: unknown name 'buffer'; known: on-policy, "
                                         "discounted, mixed, behaviour, replay"):
        coupling_sweep(mdp, basis, temperatures=[1.0], density="buffer")
    with pytest.raises(ValueError, match=r"'on-polcy' \(did you mean 'on-policy'\?\)"):
        coupling_sweep(mdp, basis, temperatures=[1.0], density="on-polcy")


def test_greedy_policy_is_flagged_singular(setup):
    mdp, basis = setup
    df = coupling_sweep(mdp, basis, temperatures=[0.0], progress=False)
    assert df.singular.all() and df.coupling_norm.isna().all()


def test_point_metrics_flags_singular_target():
    mdp = fs.TabularMDP(np.full((2, 4, 2), 0.5), np.ones((2, 4)), 0.5)
    basis = fs.FourierBasis(4, 0, 1)
    pi = fs.uniform_policy(2, 4)
    rows = point_metrics(mdp, basis, pi, 0.1, ["classic", 2.0 * np.eye(4)], np.ones((2, 4)))
    assert not rows[0]["singular"] and rows[1]["singular"]


def test_temperature_points_warm_start_and_agree_with_cold_solves(monkeypatch):
    from fourier_sac.analysis import sweeps

    mdp = fs.garnet(30, 16, rng=3, discount=0.95)
    basis = fs.FourierBasis(16, 2, 5)
    temps = [0.2, 0.4, 0.8, 0.8]
    starts = []
    real = sweeps.soft_value_iteration

    def spy(mdp_, T, **kw):
        starts.append(kw.get("q0") is not None)
        return real(mdp_, T, **kw)

    monkeypatch.setattr(sweeps, "soft_value_iteration", spy)
    df = coupling_sweep(mdp, basis, temperatures=temps, progress=False, workers=1)
    # the first point starts cold, the next from the previous Q*, a repeat is reused
    assert starts == [False, True, True]
    for T in temps[:3]:
        pi = real(mdp, T).policy
        for target in ("classic", "bandlimited"):
            row = df[(df.value == T) & (df.target == target)].iloc[0]
            fp = fs.solve_fixed_point(mdp, pi, basis, T, target)
            # soft policy iteration stops at a relative Bellman residual of 1e-10
            assert row.coupling_norm == pytest.approx(fp.coupling_norm, rel=1e-7)


def test_warm_start_never_crosses_seeds():
    basis = fs.FourierBasis(8, 1, 3)
    df = coupling_sweep(lambda seed: random_mdp(6, 8, rng=seed), basis, temperatures=[0.5],
                        seeds=[0, 1], progress=False, workers=1)
    for seed in (0, 1):
        mdp = random_mdp(6, 8, rng=seed)
        pi = fs.soft_value_iteration(mdp, 0.5).policy
        fp = fs.solve_fixed_point(mdp, pi, basis, 0.5, "classic")
        row = df[(df.seed == seed) & (df.target == "classic")].iloc[0]
        assert row.coupling_norm == pytest.approx(fp.coupling_norm, rel=1e-7)
    # (two different MDPs: their couplings differ far beyond that tolerance)
    a, b = df[df.target == "classic"].coupling_norm
    assert abs(a - b) > 1e-3 * max(a, b)


def test_a_temperature_near_the_float_range_gives_finite_metrics():
    # soft values ~ temperature log A / (1 - discount) = 4e300: finite, and so must be
    # every metric (sums of their squares would overflow)
    mdp = fs.garnet(6, 8, rng=0)
    df = coupling_sweep(mdp, fs.FourierBasis(8, 1, 3), temperatures=[1e300], progress=False)
    numeric = df.select_dtypes("number")
    assert np.isfinite(numeric.to_numpy()).all() and not df.singular.any()
    assert (df.error < 1e-12).all() and (df.value_error < 1e-12).all()


def test_an_adaptive_target_spec_follows_each_points_policy():
    mdp = fs.chain_world(8, 8, rng=0)
    basis = fs.FourierBasis(8, cutoff=1, max_frequency=3)
    df = coupling_sweep(mdp, basis, temperatures=[0.0, 0.5], targets=["classic", "sinc:2"],
                        progress=False, workers=1)
    assert list(df.target) == ["classic", "sinc:2"] * 2
    assert df[df.value == 0.0].singular.all()            # the greedy chain: named rows
    pi = fs.soft_value_iteration(mdp, 0.5).policy
    fp = fs.solve_fixed_point(mdp, pi, basis, 0.5, fs.Target.sinc(pi, mdp.grid, 2))
    row = df[(df.value == 0.5) & (df.target == "sinc:2")].iloc[0]
    assert row.coupling_norm == pytest.approx(fp.coupling_norm, rel=1e-7)


def test_seeds_and_quantiles():
    basis = fs.FourierBasis(8, 1, 3)
    df = coupling_sweep(lambda seed: random_mdp(5, 8, rng=seed), basis, temperatures=[0.5, 2.0],
                        seeds=[0, 1, 2], progress=False)
    assert sorted(df.seed.unique()) == [0, 1, 2]
    q = aggregate_quantiles(df, columns=["coupling_norm"], quantiles=[0.0, 0.5, 1.0])
    g = df[(df.value == 0.5) & (df.target == "classic")].coupling_norm
    row = q[(q.value == 0.5) & (q.target == "classic")]
    assert np.allclose(row.coupling_norm, [g.min(), g.median(), g.max()])


def test_executor_matches_serial(setup, tmp_path):
    from concurrent.futures import ProcessPoolExecutor

    mdp, basis = setup
    temps = [0.2, 0.6, 2.0]
    serial = coupling_sweep(mdp, basis, temperatures=temps, progress=False)
    with ProcessPoolExecutor(2) as ex:
        par = coupling_sweep(mdp, basis, temperatures=temps, executor=ex, progress=False)
    pd.testing.assert_frame_equal(serial, par)


def test_dask_local_cluster(setup):
    distributed = pytest.importorskip("distributed")
    mdp, basis = setup
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        df = coupling_sweep(mdp, basis, temperatures=[0.5, 1.0], executor=client.get_executor(),
                            progress=False)
    ref = coupling_sweep(mdp, basis, temperatures=[0.5, 1.0], progress=False)
    pd.testing.assert_frame_equal(df, ref)


def test_killed_sweep_resumes_to_the_same_table(tmp_path):
    script = textwrap.dedent(f"""
        import sys; sys.path.insert(0, {str(ROOT)!r})
        import fourier_sac as fs
        from fourier_sac.analysis.sweeps import coupling_sweep
        mdp = fs.garnet(30, 32, rng=2)
        basis = fs.FourierBasis(32, 2, 6)
        coupling_sweep(mdp, basis, temperatures=[0.1 * (i + 1) for i in range(8)],
                       results=sys.argv[1], progress=False, workers=1)
    """)
    part = tmp_path / "part.csv"
    proc = subprocess.Popen([sys.executable, "-c", script, str(part)])
    deadline = time.time() + 120
    while time.time() < deadline:
        if part.exists() and len(part.read_text().splitlines()) >= 5:  # header + 2 points
            break
        time.sleep(0.01)
    proc.kill()
    proc.wait()
    lines = len(part.read_text().splitlines())
    assert 5 <= lines < 1 + 2 * 8, "the sweep was not interrupted mid-way"
    mdp = fs.garnet(30, 32, rng=2)
    basis = fs.FourierBasis(32, 2, 6)
    temps = [0.1 * (i + 1) for i in range(8)]
    resumed = coupling_sweep(mdp, basis, temperatures=temps, results=part, progress=False)
    full = coupling_sweep(mdp, basis, temperatures=temps, results=tmp_path / "full.csv",
                          progress=False)
    pd.testing.assert_frame_equal(resumed, full)
    assert len(resumed) == 16


def test_unpicklable_factory_on_an_executor_is_refused(setup):
    from concurrent.futures import ThreadPoolExecutor

    _, basis = setup
    with ThreadPoolExecutor(1) as ex, pytest.raises(ValueError, match="must be picklable"):
        coupling_sweep(lambda s: random_mdp(4, 16, rng=s), basis, temperatures=[1.0],
                       seeds=[0], executor=ex)


def test_results_file_keeps_columns_when_a_singular_point_comes_first(tmp_path):
    mdp = fs.garnet(20, 8, rng=0)
    basis = fs.FourierBasis(8, 1, 3)
    mem = coupling_sweep(mdp, basis, temperatures=[0.0, 0.5], progress=False)
    disk = coupling_sweep(mdp, basis, temperatures=[0.0, 0.5], progress=False,
                          results=tmp_path / "s.csv")
    assert mem.singular.iloc[0] and not mem.singular.iloc[2]
    pd.testing.assert_frame_equal(mem, disk, check_exact=False, rtol=1e-12)


def test_results_file_is_not_resumed_with_another_configuration(tmp_path):
    mdp = fs.garnet(10, 8, rng=0)
    path = tmp_path / "x.csv"
    first = coupling_sweep(mdp, fs.FourierBasis(8, 1, 3), temperatures=[0.5], results=path,
                           progress=False)
    before = path.read_bytes()
    with pytest.raises(fs.ValidationError, match=r"cutoff: 1 there, 2 here"):
        coupling_sweep(mdp, fs.FourierBasis(8, 2, 4), temperatures=[0.5], results=path,
                       progress=False)
    with pytest.raises(fs.ValidationError, match=r"discount: 0.9 there, 0.8 here"):
        coupling_sweep(fs.garnet(10, 8, discount=0.8, rng=0), fs.FourierBasis(8, 1, 3),
                       temperatures=[0.5], results=path, progress=False)
    with pytest.raises(fs.ValidationError, match=r"targets: \['classic', 'bandlimited'\] "
                                                 r"there, \['classic'\] here"):
        coupling_sweep(mdp, fs.FourierBasis(8, 1, 3), temperatures=[0.5], results=path,
                       targets=["classic"], progress=False)
    assert path.read_bytes() == before          # refused runs leave the file untouched
    other = coupling_sweep(mdp, fs.FourierBasis(8, 2, 4), temperatures=[0.5], results=path,
                           overwrite=True, progress=False)
    fresh = coupling_sweep(mdp, fs.FourierBasis(8, 2, 4), temperatures=[0.5], progress=False)
    assert not np.allclose(first.coupling_norm, fresh.coupling_norm)
    assert np.allclose(other.coupling_norm, fresh.coupling_norm, rtol=1e-12)
    assert len(read_csv(path)) == len(fresh)    # replaced, not mixed
    assert (other.cutoff == 2).all() and (other.max_frequency == 4).all()


def test_results_file_without_a_record_is_refused(tmp_path):
    path = tmp_path / "foreign.csv"
    path.write_text("point_key,target\nx,classic\n")
    with pytest.raises(fs.ValidationError, match="no fourier_sac configuration record"):
        coupling_sweep(fs.garnet(6, 8, rng=0), fs.FourierBasis(8, 1, 3), temperatures=[0.5],
                       results=path, progress=False)
    assert path.read_text() == "point_key,target\nx,classic\n"


def test_a_larger_grid_resumes_the_shared_points(tmp_path):
    mdp, basis = fs.garnet(8, 8, rng=1), fs.FourierBasis(8, 1, 3)
    path = tmp_path / "grow.csv"
    coupling_sweep(mdp, basis, temperatures=[0.5, 1.0], results=path, progress=False)
    grown = coupling_sweep(mdp, basis, temperatures=[0.2, 0.5, 1.0], results=path,
                           progress=False)
    fresh = coupling_sweep(mdp, basis, temperatures=[0.2, 0.5, 1.0], progress=False)
    assert grown["value"].tolist() == fresh["value"].tolist()
    np.testing.assert_allclose(grown.coupling_norm, fresh.coupling_norm, rtol=1e-12)


def test_several_closed_classes_at_low_temperature_are_flagged_not_raised():
    S, A = 4, 8
    P = np.zeros((S, A, S))
    R = np.zeros((S, A))
    for s in range(S):  # action 0 stays put (reward 1): the greedy chain has 4 closed classes
        P[s, 0, s], R[s, 0] = 1.0, 1.0
        P[s, 1:, :] = 1.0 / S
    mdp = fs.TabularMDP(P, R, 0.9)
    df = coupling_sweep(mdp, fs.FourierBasis(8, 1, 3), temperatures=[0.0, 1.0], progress=False)
    assert df.singular.tolist() == [True, True, False, False]


def test_sweep_on_a_product_grid():
    """An N-D MDP through the sweep: the coupling vanishes at the uniform limit, the std
    grid builds product Gaussians, and the rows name the band."""
    base = fs.garnet(8, 16, rng=0)
    mdp = fs.TabularMDP(base.transitions, base.rewards, base.discount, action_shape=(4, 4))
    basis = fs.FourierBasis((4, 4), 1, 2, band="l1")
    df = coupling_sweep(mdp, basis, temperatures=[0.3, 1e4], progress=False)
    assert df[df.value == 1e4].coupling_norm.max() < 1e-3
    assert (df.band == "l1").all() and (df.n_actions == 16).all()
    stds = coupling_sweep(mdp, basis, stds=[0.2, 0.5], temperature=0.3, progress=False)
    assert stds[stds.value == 0.5].entropy.min() > stds[stds.value == 0.2].entropy.max()


def test_a_record_cut_short_by_a_kill_resumes_and_a_damaged_one_is_refused(tmp_path):
    mdp, basis = fs.garnet(8, 8, rng=2), fs.FourierBasis(8, 1, 3)
    path = tmp_path / "cut.csv"
    full = coupling_sweep(mdp, basis, temperatures=[0.3, 1.0, 3.0], results=path,
                          progress=False)
    raw = path.read_bytes()
    path.write_bytes(raw[:-40])                  # the last row half written
    again = coupling_sweep(mdp, basis, temperatures=[0.3, 1.0, 3.0], results=path,
                           progress=False)
    np.testing.assert_allclose(again.coupling_norm, full.coupling_norm, rtol=1e-12)
    assert len(read_csv(path)) == len(full)
    # damage that is not a cut-off last line is reported, not parsed
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:2]) + "not,a,row\n" + "".join(lines[2:]))
    with pytest.raises(fs.ValidationError, match="is damaged"):
        coupling_sweep(mdp, basis, temperatures=[0.3], results=path, progress=False)


def test_another_density_is_another_configuration(tmp_path):
    mdp, basis = fs.garnet(8, 8, rng=2), fs.FourierBasis(8, 1, 3)
    path = tmp_path / "d.csv"
    coupling_sweep(mdp, basis, temperatures=[0.5], results=path, progress=False)
    with pytest.raises(fs.ValidationError, match=r"densities: \['on-policy'\] there, "
                                                 r"\['discounted'\] here"):
        coupling_sweep(mdp, basis, temperatures=[0.5], density="discounted", results=path,
                       progress=False)


def test_metrics_computes_only_the_columns_asked_for_with_the_same_values(setup, tmp_path,
                                                                          monkeypatch):
    mdp, basis = setup
    temps = [0.3, 3.0]
    full = coupling_sweep(mdp, basis, temperatures=temps, progress=False)
    some = coupling_sweep(mdp, basis, temperatures=temps, progress=False,
                          metrics=["coupling_norm", "error"])
    metric_cols = [c for c in some.columns if c in fs.analysis.METRIC_COLUMNS]
    assert metric_cols == ["entropy", "coupling_norm", "error", "singular"]
    pd.testing.assert_frame_equal(some, full[some.columns])
    # what is not asked for is not computed: the spectral radius, the condition of M_LL
    # and the exact Q^pi (no error column asked for) are never called
    from fourier_sac import fixed_point
    from fourier_sac.analysis import sweeps

    def forbidden(*a, **k):
        raise AssertionError("computed a metric that was not asked for")

    monkeypatch.setattr(fixed_point.FixedPoint, "radius", property(forbidden))
    monkeypatch.setattr(fixed_point.ProjectedSystem, "mll_condition", forbidden)
    monkeypatch.setattr(sweeps, "exact_soft_q", forbidden)
    only = coupling_sweep(mdp, basis, temperatures=temps, progress=False,
                          metrics=("coupling_norm", "m_lh_norm"))
    pd.testing.assert_frame_equal(only, full[only.columns])
    monkeypatch.undo()
    # a results file records the list: resumed by the same metrics, refused for others
    path = tmp_path / "s.csv"
    first = coupling_sweep(mdp, basis, temperatures=temps, progress=False, results=path,
                           metrics=["radius", "diverges"])
    assert list(first.columns[-3:]) == ["radius", "singular", "diverges"]
    again = coupling_sweep(mdp, basis, temperatures=temps, progress=False, results=path,
                           metrics=["radius", "diverges"])
    pd.testing.assert_frame_equal(first, again)
    with pytest.raises(ValueError, match="metrics"):
        coupling_sweep(mdp, basis, temperatures=temps, progress=False, results=path)


@pytest.mark.parametrize("bad, says", [
    (["coupling", "radius"], "unknown: 'coupling'$"), ([], "at least one"),
    ("radius,error", "unknown: 'radius,error'"), (["radius", 3], "unknown: 3"),
    (5, "a sequence of metric column names, got 5")])
def test_bad_metrics_are_named(setup, bad, says):
    mdp, basis = setup
    with pytest.raises(ValueError, match=says):
        coupling_sweep(mdp, basis, temperatures=[1.0], progress=False, metrics=bad)


def test_all_metrics_named_is_the_default(setup, tmp_path):
    """Every column asked for by name is the default sweep: it resumes the default's file."""
    mdp, basis = setup
    path = tmp_path / "d.csv"
    default = coupling_sweep(mdp, basis, temperatures=[0.5], progress=False, results=path)
    named = coupling_sweep(mdp, basis, temperatures=[0.5], progress=False, results=path,
                           metrics=list(fs.analysis.METRIC_COLUMNS))
    pd.testing.assert_frame_equal(default, named)


def test_metrics_of_a_singular_point(setup):
    """A greedy policy's density empties Gram blocks: the asked-for columns are NaN."""
    mdp, basis = setup
    df = coupling_sweep(mdp, basis, temperatures=[0.0], progress=False,
                        metrics=["coupling_norm", "diverges"])
    assert df.singular.all() and df.coupling_norm.isna().all() and df.diverges.all()


def test_warm_started_coupling_norms_are_each_points_own(monkeypatch):
    """A sweep starts each point's Lanczos from the previous point's top coupling vector:
    the later points are started warm, and every norm equals the one computed cold for
    that point alone (to the stopping rule)."""
    from fourier_sac import spectral

    mdp = fs.garnet(80, 32, 5, discount=0.9, rng=3)
    basis = fs.FourierBasis(32, 2, 8)
    assert mdp.n_states * basis.n_high > fs._limits.DENSE_SPECTRAL_MAX   # Lanczos runs
    temps = [0.4, 0.45, 0.5, 0.55]
    starts, found = [], []
    real = spectral.top_singular_pair

    def recording(op, **kw):
        starts.append(kw.get("start"))
        found.append(real(op, **kw))
        return found[-1]

    monkeypatch.setattr(spectral, "top_singular_pair", recording)
    df = coupling_sweep(mdp, basis, temperatures=temps, progress=False,
                        metrics=["coupling_norm"])
    # (one Lanczos run a point: the classic coupling is local) the first point from the
    # structured start, each later one from the previous point's vector
    assert len(starts) == len(temps) and starts[0] is not None
    assert all(np.array_equal(start, before[1])
               for start, before in zip(starts[1:], found[:-1], strict=True))
    for T in temps:
        pi = fs.soft_value_iteration(mdp, T).policy
        for target in ("classic", "bandlimited"):
            cold = fs.solve_fixed_point(mdp, pi, basis, T, target).coupling_norm
            got = df[(df.temperature == T) & (df.target == target)].coupling_norm.item()
            assert got == pytest.approx(cold, rel=1e-6)
