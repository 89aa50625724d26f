"""Mean-path and sampled TD(0) against the closed-form projected fixed points."""

import numpy as np
import pandas as pd
import pytest

import fourier_sac as fs
from fourier_sac.analysis.dynamics import (
    DIVERGENCE_FACTOR,
    mean_path_td,
    sampled_td,
    td_rates,
    td_step_size,
)


@pytest.fixture(scope="module")
def problem():
    mdp = fs.garnet(8, 8, rng=0)
    basis = fs.FourierBasis(8, 1, 3)
    pi = fs.boltzmann_policy(np.random.default_rng(0).standard_normal((8, 8)), 1.0)
    return mdp, basis, pi


def _summary(rates):
    return rates.groupby(["target", "block"]).first()


def test_structured_step_equals_dense_richardson(problem):
    """The per-state update is omega + eta (r_soft - M omega) with projected_blocks' M."""
    mdp, basis, pi = problem
    S, L = mdp.n_states, basis.n_low
    eta = 7.0
    for target in ("classic", "bandlimited", fs.gaussian_kernel_filter(8, 0.2)):
        blk = fs.projected_blocks(mdp, pi, basis, 0.4, target)
        x = np.zeros(S * basis.n_columns)
        for _ in range(3):
            x = x + eta * (blk.r_soft - blk.M @ x)
        omega3 = blk.to_state_major(x)
        fp = fs.solve_fixed_point(mdp, pi, basis, 0.4, target)
        df = mean_path_td(mdp, pi, basis, 0.4, targets=[target], step_size=eta, n_iter=3)
        last = df.iloc[-1]
        d = omega3 - fp.omega
        assert last.iteration == 3
        assert last.error_low == pytest.approx(np.linalg.norm(d[:, :L]), rel=1e-10)
        assert last.error_high == pytest.approx(np.linalg.norm(d[:, L:]), rel=1e-10)
        q3 = omega3 @ basis.matrix.T
        n = fp.system.n
        assert last.error_q == pytest.approx(np.sqrt((n * (q3 - fp.q) ** 2).sum()), rel=1e-10)


def test_mean_path_converges_to_closed_form_when_stable(problem):
    mdp, basis, pi = problem
    rates = _summary(td_rates(mdp, pi, basis))
    assert rates.loc[("classic", "full"), "stable"]
    assert rates.loc[("bandlimited", "full"), "stable"]
    df = mean_path_td(mdp, pi, basis, 0.3, n_iter=3000, record_every=500)
    assert not df.diverged.any()
    final = df.groupby("target").last()
    for t in ("classic", "bandlimited"):
        assert final.loc[t, "error"] < 1e-8
        assert final.loc[t, "error_low"] < 1e-8 and final.loc[t, "error_high"] < 1e-8
        # the critic error against the exact soft Q tends to the fixed point's own error
        fp = fs.solve_fixed_point(mdp, pi, basis, 0.3, t)
        q_exact = fs.exact_soft_q(mdp, pi, 0.3)
        gap = np.sqrt((fp.system.n * (fp.q - q_exact) ** 2).sum())
        assert final.loc[t, "error_exact"] == pytest.approx(gap, rel=1e-6)
    # the common step size is recorded and is the classic-stable default
    assert df.step_size.nunique() == 1
    assert df.step_size.iloc[0] == pytest.approx(td_step_size(mdp, pi, basis))


def test_observed_rate_matches_contraction_factor(problem):
    mdp, basis, pi = problem
    rates = _summary(td_rates(mdp, pi, basis))
    df = mean_path_td(mdp, pi, basis, 0.3, n_iter=800)
    for t in ("classic", "bandlimited"):
        e = df[df.target == t].set_index("iteration").error
        assert e.loc[800] > 1e-10  # still far above rounding
        observed = (e.loc[800] / e.loc[400]) ** (1 / 400)
        predicted = rates.loc[(t, "full"), "contraction"]
        assert observed == pytest.approx(predicted, rel=0.05)
        assert observed == pytest.approx(predicted, rel=1e-3)  # in fact much closer


def test_rates_low_block_is_shared_and_factors_consistent(problem):
    mdp, basis, pi = problem
    r = td_rates(mdp, pi, basis, step_size=5.0)
    lam = r.real + 1j * r.imag
    low_c = lam[(r.target == "classic") & (r.block == "low")].to_numpy()
    low_b = lam[(r.target == "bandlimited") & (r.block == "low")].to_numpy()
    # M_LL = Delta_LL for both targets (the paper's WL_1 and WL_1_classic)
    np.testing.assert_allclose(low_c, low_b, atol=1e-12)
    np.testing.assert_allclose(r.factor, np.abs(1 - 5.0 * lam), rtol=1e-12)
    assert set(r.block) == {"full", "low", "schur"}
    assert (r.groupby(["target", "block"]).size().loc[("classic", "full")]
            == mdp.n_states * basis.n_columns)


def test_diverges_when_eigenvalues_forbid_it(problem):
    """A filter with DC gain 1.5 > 1/discount puts eigenvalues of M in Re < 0."""
    mdp, basis, pi = problem
    H = fs.Target("filtered", 1.5 * np.eye(8), label="gain1.5")
    r = td_rates(mdp, pi, basis, targets=["classic", H])
    full = r[(r.target == "gain1.5") & (r.block == "full")]
    assert full.real.min() < 0  # no step size can make |1 - eta lambda| < 1
    assert not full.stable.iloc[0]
    # the fixed point still exists (M is nonsingular) but TD cannot reach it
    fp = fs.solve_fixed_point(mdp, pi, basis, 0.3, H)
    assert fp.residual < 1e-8
    df = mean_path_td(mdp, pi, basis, 0.3, targets=["classic", H], n_iter=5000,
                      record_every=100)
    bad = df[df.target == "gain1.5"]
    good = df[df.target == "classic"]
    assert bad.diverged.all() and not good.diverged.any()
    assert bad.iteration.max() < 5000  # stopped at detection
    assert np.isfinite(df.drop(columns=["target"]).to_numpy(float)).all()
    assert bad.error.iloc[-1] > DIVERGENCE_FACTOR * bad.error.iloc[0]


def test_diverges_when_step_too_large(problem):
    mdp, basis, pi = problem
    r = td_rates(mdp, pi, basis, targets=["classic"])
    full = r[r.block == "full"]
    lam = (full.real + 1j * full.imag).to_numpy()
    eta = 1.2 * (2 * lam.real / np.abs(lam) ** 2).min()  # beyond the stability limit
    assert not _summary(td_rates(mdp, pi, basis, ["classic"], step_size=eta)).loc[
        ("classic", "full"), "stable"]
    df = mean_path_td(mdp, pi, basis, 0.3, targets=["classic"], step_size=eta, n_iter=20000,
                      record_every=1000)
    assert df.diverged.all()
    assert np.isfinite(df.error).all()


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_default_step_size_is_classic_stable(seed):
    mdp = fs.garnet(10, 8, rng=seed)
    basis = fs.FourierBasis(8, 2, 4)
    pi = fs.boltzmann_policy(np.random.default_rng(seed).standard_normal((10, 8)), 0.7)
    for method in ("eigen", "bound"):
        eta = td_step_size(mdp, pi, basis, method=method)
        s = _summary(td_rates(mdp, pi, basis, ["classic"], step_size=eta))
        assert s.loc[("classic", "full"), "stable"], method
    # the Gershgorin bound really bounds the spectrum: eta_bound <= 1 / max|lambda|
    lam = td_rates(mdp, pi, basis, ["classic"]).query("block == 'full'").modulus
    assert td_step_size(mdp, pi, basis, method="bound") <= 1 / lam.max() * (1 + 1e-12)


def test_mean_path_on_sparse_mdp_matches_dense():
    mdp = fs.garnet(12, 8, rng=4)
    basis = fs.FourierBasis(8, 1, 3)
    pi = fs.boltzmann_policy(np.random.default_rng(4).standard_normal((12, 8)), 1.0)
    a = mean_path_td(mdp, pi, basis, 0.2, n_iter=50, step_size=5.0, record_every=10)
    b = mean_path_td(mdp.to_sparse(), pi, basis, 0.2, n_iter=50, step_size=5.0,
                     record_every=10)
    pd.testing.assert_frame_equal(a, b, rtol=1e-9)


def test_bad_inputs(problem):
    mdp, basis, pi = problem
    with pytest.raises(ValueError, match="step_size"):
        mean_path_td(mdp, pi, basis, 0.3, step_size=-1.0)
    with pytest.raises(ValueError, match="n_iter"):
        mean_path_td(mdp, pi, basis, 0.3, n_iter=-1)
    with pytest.raises(ValueError, match="targets"):
        mean_path_td(mdp, pi, basis, 0.3, targets=[])
    with pytest.raises(ValueError, match="power"):
        sampled_td(mdp, pi, basis, 0.3, n_steps=10, power=0.4)
    with pytest.raises(ValueError, match="next_action"):
        sampled_td(mdp, pi, basis, 0.3, n_steps=10, next_action="greedy")
    with pytest.raises(ValueError, match="method"):
        td_step_size(mdp, pi, basis, method="fast")


# ----------------------------------------------------------------- sampled TD
@pytest.fixture(scope="module")
def sampled_problem():
    mdp = fs.garnet(6, 8, rng=0, discount=0.7)
    basis = fs.FourierBasis(8, 1, 2)
    pi = fs.boltzmann_policy(np.random.default_rng(0).standard_normal((6, 8)), 2.0)
    return mdp, basis, pi


def test_sampled_td_converges_at_monte_carlo_rate(sampled_problem):
    mdp, basis, pi = sampled_problem
    seeds = range(6)
    rms, spreads, bias_ratio = [], [], None
    for n_steps in (1000, 4000, 16000):
        runs = [sampled_td(mdp, pi, basis, 0.3, n_steps=n_steps, rng=s, batch=16)
                for s in seeds]
        star = runs[0].fixed_point.omega
        om = np.array([r.omega for r in runs])
        rms.append(np.sqrt(((om - star) ** 2).sum(axis=(1, 2)).mean()))
        mean = om.mean(axis=0)
        spread = ((om - mean) ** 2).sum(axis=(1, 2)).sum() / (len(om) - 1)
        spreads.append(spread)
        # unbiased: |mean over seeds - omega*|^2 is of the order of tr(Cov) / n_seeds
        bias_ratio = ((mean - star) ** 2).sum() / (spread / len(om))
        assert bias_ratio < 9.0
    ratios = np.array(rms[:-1]) / np.array(rms[1:])
    # 4x the samples halves the error (1/sqrt(n)); seeds give some slack
    assert np.all((ratios > 1.5) & (ratios < 2.7)), ratios
    # the closed form lies within a Monte-Carlo bound of every seed's estimate
    assert rms[-1] < 3 * np.sqrt(spreads[-1])
    assert rms[-1] < 0.005 * np.linalg.norm(star)


def test_sampled_td_sampled_next_action_and_targets(sampled_problem):
    mdp, basis, pi = sampled_problem
    for target in ("classic", "bandlimited"):
        for next_action in ("expected", "sample"):
            res = sampled_td(mdp, pi, basis, 0.3, target, n_steps=6000, rng=11,
                             next_action=next_action)
            assert not res.diverged
            assert res.error < 0.01 * np.linalg.norm(res.fixed_point.omega)
            assert res.fixed_point.target.name == target
    # the averaged iterate is far better than the last one
    assert res.error < res.error_last


def test_sampled_td_reproducible_and_history(sampled_problem):
    mdp, basis, pi = sampled_problem
    a = sampled_td(mdp, pi, basis, 0.3, n_steps=300, rng=5, batch=8, record_every=50)
    b = sampled_td(mdp, pi, basis, 0.3, n_steps=300, rng=np.random.default_rng(5), batch=8,
                   record_every=50)
    np.testing.assert_array_equal(a.omega, b.omega)
    assert a.n_samples == 300 * 8 and a.average_start == 150
    assert a.history.step.tolist() == [50, 100, 150, 200, 250, 300]
    assert a.history.error.iloc[:3].isna().all() and a.history.error.iloc[3:].notna().all()
    assert (np.diff(a.history.step_size) < 0).all()
    assert a.q.shape == (mdp.n_states, mdp.n_actions)


def test_sampled_td_reports_divergence(sampled_problem):
    mdp, basis, pi = sampled_problem
    res = sampled_td(mdp, pi, basis, 0.3, n_steps=2000, step_size=500.0, rng=0, decay=1e9,
                     record_every=10)
    assert res.diverged
    assert np.isfinite(res.omega).all() and np.isfinite(res.omega_last).all()


def test_sampled_td_repr_is_one_line():
    from conftest import assert_one_line_repr, random_mdp

    mdp = random_mdp(5, 8)
    res = sampled_td(mdp, fs.uniform_policy(5, 8), fs.FourierBasis(8, 1, 3), 0.5, n_steps=50,
                     rng=0)
    assert_one_line_repr(res, "target='classic'", "S=5", "K=7", f"n_samples={res.n_samples}",
                         "diverged=False")


def test_mean_path_td_on_a_product_grid_converges_to_its_fixed_points():
    base = fs.garnet(6, 16, rng=1)
    mdp = fs.TabularMDP(base.transitions, base.rewards, base.discount, action_shape=(4, 4))
    basis = fs.FourierBasis((4, 4), 1, 2)
    pi = fs.soft_value_iteration(mdp, 0.5).policy
    df = mean_path_td(mdp, pi, basis, 0.5, n_iter=3000, record_every=3000)
    last = df[df.iteration == 3000]
    assert (last.error < 1e-6 * df[df.iteration == 0].error.values).all()
