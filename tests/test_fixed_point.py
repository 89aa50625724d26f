"""Projected fixed points: structured S x S solver against the paper's dense matrices."""

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp
from conftest import random_mdp, random_policy
from hypothesis import given, settings
from hypothesis import strategies as st

import fourier_sac as fs

# Tolerances: the systems here have condition numbers below ~1e4, so agreement of two
# routes in double precision is expected to ~1e-11 relative; 1e-9 leaves margin.
TOL = 1e-9

sizes = st.tuples(st.integers(2, 7), st.sampled_from([8, 9, 12, 16]))
kinds = st.sampled_from(["dft", "dct"])


def _basis(A, kind, cutoff, extra):
    top = fs.FourierBasis.top_frequency(A, kind)
    kmax = min(cutoff + extra, top)
    return fs.FourierBasis(A, min(cutoff, kmax), kmax, kind)


@settings(max_examples=25, deadline=None)
@given(sizes, kinds, st.integers(0, 3), st.integers(1, 4), st.integers(0, 10_000),
       st.floats(0.0, 2.0))
def test_uniform_policy_orthogonality(size, kind, cutoff, extra, seed, temperature):
    S, A = size
    mdp = random_mdp(S, A, rng=seed, grid="periodic" if kind == "dft" else "interval")
    basis = _basis(A, kind, cutoff, extra)
    pi = fs.uniform_policy(S, A)
    on = fs.projected_blocks(mdp, pi, basis, temperature)
    assert np.abs(on.block("V", "LH")).max() < 1e-12
    assert np.abs(on.block("Delta", "LH")).max() < 1e-12
    # U_{:,H} = 0 for any density: P_pi Phi^H = 0 because high modes have zero mean.
    dens = np.random.default_rng(seed + 1).random((S, A)) + 0.01
    off = fs.projected_blocks(mdp, pi, basis, temperature, density=dens)
    assert np.abs(off.block("U", "LH")).max() < 1e-12
    assert np.abs(off.block("U", "HH")).max() < 1e-12
    c = fs.solve_fixed_point(mdp, pi, basis, temperature, "classic")
    b = fs.solve_fixed_point(mdp, pi, basis, temperature, "bandlimited")
    scale = 1 + np.abs(c.q).max()
    assert np.abs(c.omega - b.omega).max() < TOL * scale
    # On-policy at the uniform policy the coupling vanishes for both targets.
    assert np.abs(c.coupling).max() < 1e-10
    assert np.abs(b.coupling).max() < 1e-10


def _low_band_policy(S, A, basis, rng):
    """Policies whose rows have no content in the high band (positive perturbations of 1/A)."""
    coef = rng.standard_normal((S, basis.n_low - 1)) if basis.n_low > 1 else np.zeros((S, 0))
    pert = coef @ basis.low[:, 1:].T
    scale = 0.5 / A / max(np.abs(pert).max(), 1e-12)
    return 1.0 / A + scale * pert


@settings(max_examples=20, deadline=None)
@given(sizes, kinds, st.integers(1, 3), st.integers(0, 10_000))
def test_no_high_band_content_means_identical_targets(size, kind, cutoff, seed):
    S, A = size
    rng = np.random.default_rng(seed)
    mdp = random_mdp(S, A, rng=seed)
    basis = _basis(A, kind, cutoff, 2)
    pi = _low_band_policy(S, A, basis, rng)
    assert np.abs(pi @ basis.high).max() < 1e-12
    c = fs.solve_fixed_point(mdp, pi, basis, 0.4, "classic")
    b = fs.solve_fixed_point(mdp, pi, basis, 0.4, "bandlimited")
    assert np.abs(c.q - b.q).max() < TOL * (1 + np.abs(c.q).max())


def test_policies_with_high_band_content_differ():
    mdp = random_mdp(6, 16, rng=2)
    basis = fs.FourierBasis(16, 2, 6)
    pi = random_policy(6, 16, temperature=0.3)
    assert np.abs(pi @ basis.high).max() > 1e-2
    c = fs.solve_fixed_point(mdp, pi, basis, 0.4, "classic")
    b = fs.solve_fixed_point(mdp, pi, basis, 0.4, "bandlimited")
    assert np.abs(c.q - b.q).max() > 1e-3


def _targets(S, A, rng):
    H = fs.gaussian_policy(fs.action_grid(A), np.full(A, 0.3), A)  # rows: Gaussian kernels
    Hs = np.stack([fs.gaussian_policy(fs.action_grid(A), np.full(A, s), A)
                   for s in rng.uniform(0.1, 0.5, S)])
    return ["classic", "bandlimited", H, Hs]


@pytest.mark.parametrize("sparse", [False, True])
@pytest.mark.parametrize("on_policy", [True, False])
def test_structured_equals_dense_reference_and_closed_forms(sparse, on_policy):
    S, A = 6, 12
    rng = np.random.default_rng(5)
    mdp = random_mdp(S, A, rng=11, sparse=sparse, sparsity=3)
    basis = fs.FourierBasis(A, 2, 5)
    pi = random_policy(S, A, 0.7)
    dens = None if on_policy else rng.random((S, A)) + 0.05
    for target in _targets(S, A, rng):
        fp = fs.solve_fixed_point(mdp, pi, basis, 0.25, target, dens)
        blk = fs.projected_blocks(mdp, pi, basis, 0.25, target, dens)
        ref = fs.dense_fixed_point(blk)
        scale = 1 + np.abs(ref).max()
        assert np.abs(fp.omega - ref).max() < TOL * scale
        wl, wh = fs.block_closed_form(blk)
        assert np.abs(fp.omega_low - wl).max() < TOL * scale
        assert np.abs(fp.omega_high - wh).max() < TOL * scale
        # coupling: lazy operator vs M_LL^{-1} M_LH from the dense blocks
        gamma_ref = np.linalg.solve(blk.block("M", "LL"), blk.block("M", "LH"))
        assert np.abs(fp.coupling - gamma_ref).max() < TOL * (1 + np.abs(gamma_ref).max())
        assert abs(fp.coupling_norm - np.linalg.norm(gamma_ref, 2)) < 1e-8 * (
            1 + np.linalg.norm(gamma_ref, 2))
        # omega^L = omega^lowres - Gamma^LH omega^H  (eq. WL_1_OLS)
        recon = fp.omega_lowres.ravel() - fp.coupling @ fp.omega_high.ravel()
        assert np.abs(recon - fp.omega_low.ravel()).max() < TOL * scale
        # the low-resolution solution is the same target on the low band alone
        low = fs.dense_fixed_point(fs.projected_blocks(
            mdp, pi, basis.low_band(), 0.25,
            target if not isinstance(target, str) else "classic", dens))
        assert np.abs(fp.omega_lowres - low).max() < TOL * scale


def test_paper_closed_forms_use_the_papers_blocks():
    """Classic uses Delta_LH / Delta_HH, band-limited V_LH / V_HH (eqs. WL_1 ... WH_2_classic)."""
    S, A = 5, 8
    mdp = random_mdp(S, A, rng=4)
    basis = fs.FourierBasis(A, 1, 3)
    pi = random_policy(S, A, 0.5)
    for target, lh, hh in [("classic", "Delta", "Delta"), ("bandlimited", "V", "V")]:
        blk = fs.projected_blocks(mdp, pi, basis, 0.3, target)
        assert np.allclose(blk.block("M", "LH"), blk.block(lh, "LH"), atol=1e-14)
        assert np.allclose(blk.block("M", "HH"), blk.block(hh, "HH"), atol=1e-14)
        assert np.allclose(blk.block("M", "LL"), blk.block("Delta", "LL"), atol=1e-14)


def test_sparse_gmres_equals_dense_path():
    S, A = 40, 16
    dense = random_mdp(S, A, rng=8, sparsity=4)
    sparse = random_mdp(S, A, rng=8, sparsity=4, sparse=True)
    basis = fs.FourierBasis(A, 2, 5)
    pi = random_policy(S, A, 0.5)
    a = fs.solve_fixed_point(dense, pi, basis, 0.3, "bandlimited")
    b = fs.solve_fixed_point(sparse, pi, basis, 0.3, "bandlimited", method="krylov")
    assert b.solve_info.method in ("bicgstab", "gmres")
    g = fs.solve_fixed_point(sparse, pi, basis, 0.3, "bandlimited", method="gmres")
    assert g.solve_info.method == "gmres"
    assert np.abs(a.q - g.q).max() < 1e-8 * (1 + np.abs(a.q).max())
    assert np.abs(a.q - b.q).max() < 1e-8 * (1 + np.abs(a.q).max())


@pytest.mark.parametrize("temperature", [0.0, 0.3, 5.0])
def test_complete_basis_gives_exact_soft_q(temperature):
    S, A = 6, 10
    mdp = random_mdp(S, A, rng=1)
    pi = random_policy(S, A, 0.6)
    exact = fs.exact_soft_q(mdp, pi, temperature)
    basis = fs.FourierBasis(A, 2, A // 2)
    assert basis.is_complete
    dens = np.random.default_rng(0).random((S, A)) + 0.1
    for d in (None, dens):
        fp = fs.solve_fixed_point(mdp, pi, basis, temperature, "classic", d)
        assert np.abs(fp.q - exact).max() < TOL * (1 + np.abs(exact).max())


@settings(max_examples=15, deadline=None)
@given(sizes, kinds, st.integers(0, 2), st.integers(0, 10_000))
def test_on_policy_classic_is_the_N_projection(size, kind, cutoff, seed):
    S, A = size
    mdp = random_mdp(S, A, rng=seed)
    basis = _basis(A, kind, cutoff, 2)
    pi = random_policy(S, A, 1.0, rng=seed + 1)
    exact = fs.exact_soft_q(mdp, pi, 0.5)
    fp = fs.solve_fixed_point(mdp, pi, basis, 0.5, "classic")
    n = fs.stationary_density(mdp, pi)

    def project(phi):
        V = np.einsum("ak,sa,al->skl", phi, n, phi)
        return np.linalg.solve(V, ((n * exact) @ phi)[..., None])[..., 0]

    scale = 1 + np.abs(exact).max()
    assert np.abs(fp.omega - project(basis.matrix)).max() < 1e-8 * scale
    assert np.abs(fp.omega_lowres - project(basis.low)).max() < 1e-8 * scale


@settings(max_examples=15, deadline=None)
@given(sizes, st.integers(0, 10_000), st.floats(0.3, 3.0), st.sampled_from([0.5, 0.9, 0.99]))
def test_on_policy_delta_positive_definite(size, seed, temp, discount):
    S, A = size
    mdp = random_mdp(S, A, rng=seed, discount=discount)
    basis = fs.FourierBasis(A, 1, min(3, A // 2))
    pi = random_policy(S, A, temp, rng=seed)
    blk = fs.projected_blocks(mdp, pi, basis, 0.1)
    sym = 0.5 * (blk.Delta + blk.Delta.T)
    ratio = sla.eigh(sym, blk.V, eigvals_only=True).min()
    assert ratio >= (1 - discount) - 1e-9


def test_projected_value_iteration_matches_radius():
    S, A = 8, 12
    mdp = random_mdp(S, A, rng=6)
    basis = fs.FourierBasis(A, 2, 5)
    pi = random_policy(S, A, 0.8)
    for target in ("classic", "bandlimited"):
        fp = fs.solve_fixed_point(mdp, pi, basis, 0.2, target)
        blk = fs.projected_blocks(mdp, pi, basis, 0.2, target)
        # PVI: omega <- V^{-1} (r_soft + (V - M) omega); its spectral radius is rho(discount P_G)
        it = np.linalg.solve(blk.V, blk.V - blk.M)
        rho = np.abs(np.linalg.eigvals(it)).max()
        assert abs(rho - fp.radius) < 1e-9
        assert fp.diverges == (rho >= 1)


def test_value_is_policy_expectation_of_q(small_mdp):
    pi = random_policy(7, 12)
    fp = fs.solve_fixed_point(small_mdp, pi, fs.FourierBasis(12, 1, 4), 0.1)
    assert np.allclose(fp.value, (pi * fp.q).sum(1))


# ----------------------------------------------------------------- bad input
def test_bad_inputs_raise_clear_errors(small_mdp):
    mdp = small_mdp
    basis = fs.FourierBasis(12, 2, 4)
    pi = fs.uniform_policy(7, 12)
    with pytest.raises(ValueError, match=r"basis has 10 actions but the MDP has 12"):
        fs.solve_fixed_point(mdp, pi, fs.FourierBasis(10, 1, 3), 0.1)
    with pytest.raises(ValueError, match=r"policy must have shape \(7, 12\)"):
        fs.solve_fixed_point(mdp, pi[:, :5], basis, 0.1)
    bad = pi.copy()
    bad[2, 0] += 0.1
    with pytest.raises(ValueError, match=r"policy\[2\] sums to 1.1, expected 1"):
        fs.solve_fixed_point(mdp, bad, basis, 0.1)
    with pytest.raises(ValueError, match=r"temperature must be finite and >= 0, got -1"):
        fs.solve_fixed_point(mdp, pi, basis, -1.0)
    with pytest.raises(ValueError, match=r"temperature must be finite and >= 0, got nan"):
        fs.solve_fixed_point(mdp, pi, basis, float("nan"))
    with pytest.raises(ValueError, match=r"unknown target 'lowpass'; known: classic, bandlimited"):
        fs.solve_fixed_point(mdp, pi, basis, 0.1, target="lowpass")
    with pytest.raises(ValueError, match=r"target filter must act on 12 actions"):
        fs.solve_fixed_point(mdp, pi, basis, 0.1, target=np.eye(5))
    dens = np.ones((7, 12))
    dens[[1, 4]] = 0
    with pytest.raises(ValueError, match=r"density is zero on 2 state\(s\) \[1, 4\]"):
        fs.solve_fixed_point(mdp, pi, basis, 0.1, density=dens)
    neg = np.ones((7, 12))
    neg[3, 5] = -0.1
    with pytest.raises(ValueError, match=r"density\[3, 5\] is -0.1, expected >= 0"):
        fs.solve_fixed_point(mdp, pi, basis, 0.1, density=neg)
    with pytest.raises(ValueError, match=r"density must have shape \(7, 12\)"):
        fs.solve_fixed_point(mdp, pi, basis, 0.1, density=np.ones((7, 3)))


def test_density_with_too_little_support_is_singular(small_mdp):
    basis = fs.FourierBasis(12, 2, 4)  # 9 columns
    pi = fs.uniform_policy(7, 12)
    dens = np.ones((7, 12))
    dens[2, 4:] = 0.0  # state 2 weighs only 4 actions < 9 columns
    with pytest.raises(fs.SingularSystemError, match=r"singular at 1 state\(s\) \[2\]"):
        fs.solve_fixed_point(small_mdp, pi, basis, 0.1, density=dens)


def test_singular_system_is_reported():
    """A target that makes I - discount P_G singular must raise, not return garbage."""
    S, A = 2, 4
    mdp = fs.TabularMDP(np.full((S, A, S), 0.5), np.ones((S, A)), 0.5)
    basis = fs.FourierBasis(A, 0, 1)
    pi = fs.uniform_policy(S, A)
    fp = fs.solve_fixed_point(mdp, pi, basis, 0.0)  # classic: K = P_pi, regular
    assert np.isfinite(fp.q).all()
    # A filter with DC gain 2 doubles P_G: discount * rho(P_G) = 1, a singular system.
    with pytest.raises(fs.SingularSystemError, match=r"singular.*condition"):
        fs.solve_fixed_point(mdp, pi, basis, 0.0, target=2.0 * np.eye(A))


def test_sharp_policy_warns_with_the_condition_number(small_mdp):
    """A nearly greedy on-policy density makes V_s ill-conditioned: warn, name the figure."""
    basis = fs.FourierBasis(12, 2, 4)
    q = np.random.default_rng(0).standard_normal((7, 12))
    pi = fs.boltzmann_policy(q, 0.1)
    with pytest.warns(fs.IllConditionedWarning, match=r"ill-conditioned: condition \d"):
        fp = fs.solve_fixed_point(small_mdp, pi, basis, 0.1)
    assert fp.condition_blocks > 1e9 and np.isfinite(fp.q).all()
    greedy = fs.boltzmann_policy(q, 0.0)
    # one action per state carries all the density: V_s has rank 1 < 9 columns
    with pytest.raises(fs.SingularSystemError, match=r"singular at 7 state\(s\).*condition inf"):
        fs.solve_fixed_point(small_mdp, greedy, basis, 0.0)


def test_sparse_radius_of_a_non_normal_chain_matches_dense(monkeypatch):
    """ARPACK alone got this wrong (the all-ones start is an eigenvector of K)."""
    import fourier_sac._limits as limits

    S, A = 300, 16
    mdp = fs.chain_world(S, A, ring=True, slip=0.0, sparse=True, grid="periodic", max_step=3)
    pi = fs.gaussian_policy(np.full(S, 0.4), np.full(S, 0.05), A)
    fp = fs.solve_fixed_point(mdp, pi, fs.FourierBasis(A, 1, 8), 0.5, "bandlimited",
                              np.full((S, A), 1.0))
    dense = 0.9 * np.abs(np.linalg.eigvals(fp.system.chain.toarray())).max()
    monkeypatch.setattr(limits, "RADIUS_DENSE_MAX", 50)  # force the large-S route
    assert fs.spectral.chain_radius(fp.system.chain, 0.9) == pytest.approx(dense, rel=2e-3)


def test_density_scale_does_not_matter(small_mdp):
    pi = random_policy(7, 12)
    basis = fs.FourierBasis(12, 2, 4)
    n = fs.stationary_density(small_mdp, pi)
    ref = fs.solve_fixed_point(small_mdp, pi, basis, 0.2, "classic", n)
    for scale in (1e-250, 1e200):
        fp = fs.solve_fixed_point(small_mdp, pi, basis, 0.2, "classic", n * scale)
        assert np.abs(fp.q - ref.q).max() < 1e-10 * np.abs(ref.q).max()


@pytest.mark.parametrize("sparse", [False, True])
@pytest.mark.parametrize("target", ["classic", "bandlimited", "sinc:3"])
def test_mll_one_norms_from_the_structure_equal_the_dense_ones(sparse, target):
    # 150 states x 5 low columns: above DENSE_SPECTRAL_MAX, within the low-rank form
    mdp = fs.garnet(150, 16, rng=0, sparse=sparse)
    pi = fs.soft_value_iteration(mdp, 0.3).policy
    n = fs.resolve_density(mdp, pi, "behaviour")
    sys_ = fs.projected_system(mdp, pi, fs.FourierBasis(16, 2, 5), 0.3, target, n)
    M = sys_.dense_low_blocks()[0]
    # exact in exact arithmetic; both sides are sums of ~10^3 rounded terms
    assert sys_.mll_norm_1() == pytest.approx(np.linalg.norm(M, 1), rel=1e-12)
    assert sys_.mll_inv_norm_1() == pytest.approx(np.linalg.norm(np.linalg.inv(M), 1),
                                                  rel=1e-10)
    assert sys_.mll_condition() == pytest.approx(np.linalg.cond(M, 1), rel=1e-10)


def test_mll_condition_without_a_high_band_is_exact():
    mdp = fs.garnet(130, 8, rng=1)      # 130 x 5 rows: above DENSE_SPECTRAL_MAX
    pi = fs.soft_value_iteration(mdp, 0.3).policy
    sys_ = fs.projected_system(mdp, pi, fs.FourierBasis(8, 2, 2), 0.3)
    assert sys_.basis.n_high == 0
    M = sys_.dense_low_blocks()[0]
    assert sys_.mll_condition() == pytest.approx(np.linalg.cond(M, 1), rel=1e-10)


def test_mll_condition_estimate_above_the_low_rank_form_is_reproducible():
    from fourier_sac._limits import COUPLING_LOWRANK_MAX

    S = COUPLING_LOWRANK_MAX + 10
    mdp = fs.garnet(S, 8, 4, rng=0, sparse=True)
    pi = fs.soft_value_iteration(mdp, 0.3).policy
    sys_ = fs.projected_system(mdp, pi, fs.FourierBasis(8, 1, 3), 0.3)
    with pytest.raises(ValueError, match=f"S = {S} exceeds {COUPLING_LOWRANK_MAX}"):
        sys_.mll_inv_norm_1()
    M = sys_.dense_low_blocks()[0]
    assert sys_.mll_norm_1() == pytest.approx(np.linalg.norm(M, 1), rel=1e-12)
    est = [sys_.mll_condition() for _ in range(3)]
    exact = np.linalg.cond(M, 1)
    # |M_LL|_1 exact times a lower-bound estimate of |M_LL^-1|_1 (onenormest, t = 4),
    # whose columns come from solves of I - discount P to a relative residual
    # CONDITION_SOLVE_RTOL (2-norm): in the 1-norm, through that system's condition
    # (1 + discount) / (1 - discount), each column carries up to sqrt(S) times that
    from fourier_sac.spectral import CONDITION_SOLVE_RTOL

    g = mdp.discount
    slack = np.sqrt(S) * (1 + g) / (1 - g) * CONDITION_SOLVE_RTOL
    assert est[0] == est[1] == est[2] and 0.3 * exact <= est[0] <= exact * (1 + slack)


def test_reprs_are_one_line_and_compute_nothing_lazy():
    from conftest import assert_one_line_repr

    mdp = random_mdp(40, 16, rng=2, discount=0.99)
    basis = fs.FourierBasis(16, 2, 6)
    fp = fs.solve_fixed_point(mdp, random_policy(40, 16), basis, 0.5, "bandlimited")
    assert_one_line_repr(fp, "target='bandlimited'", "S=40", "K=13", "n_low=5",
                         "residual=", "method=")
    assert_one_line_repr(fp.system, "target='bandlimited'", "S=40", "A=16", "K=13",
                         "temperature=0.5", "discount=0.99", "chain=(40, 40)")
    assert_one_line_repr(fp.solve_info, f"method={fp.solve_info.method!r}", "residual=")
    lazy = ("omega_lowres", "coupling", "coupling_operator", "coupling_norm", "radius")
    assert not set(lazy) & set(vars(fp)), "repr computed a lazy quantity"
    assert "gram_low_solved" not in vars(fp.system) and "chain_low" not in vars(fp.system)
    # once computed, the radius and the coupling norm are shown
    _ = fp.radius, fp.coupling_norm
    assert_one_line_repr(fp, f"radius={fp.radius:.6g}", "coupling_norm=")

    blk = fs.projected_blocks(random_mdp(5, 8), fs.uniform_policy(5, 8), fs.FourierBasis(8, 1, 3),
                              0.5, "classic")
    assert_one_line_repr(blk, "target='classic'", "S=5", "n_low=3", "n_high=4", "M=(35, 35)",
                         "r_soft=(35,)")


# ------------------------------------------- the projected system and its dense twin
def _filter_targets(S, A, rng):
    """An (A, A) and an (S, A, A) row-stochastic filter."""
    shared = rng.random((A, A)) + np.eye(A)
    per_state = rng.random((S, A, A)) + np.eye(A)
    return (shared / shared.sum(axis=1, keepdims=True),
            per_state / per_state.sum(axis=2, keepdims=True))


@settings(max_examples=30, deadline=None)
@given(sizes, kinds, st.integers(0, 10_000), st.sampled_from(["classic", "bandlimited",
                                                              "shared", "per-state"]),
       st.sampled_from(["on-policy", "behaviour", "array"]), st.booleans(),
       st.sampled_from(["auto", "krylov", "splu"]), st.sampled_from([0.5, 0.9, 0.99]))
def test_structured_operators_equal_the_dense_twin(size, kind, seed, target, density, sparse,
                                                   method, discount):
    """apply_m, apply_m_t, apply_m_inv, apply_m_inv_t and the low/high blocks of the
    structured system agree with the explicit matrices of projected_blocks, for every
    transition form, target, density, discount and S x S solver."""
    S, A = size
    rng = np.random.default_rng(seed)
    mdp = random_mdp(S, A, rng=seed, discount=discount, sparse=sparse)
    basis = _basis(A, kind, 1, 2)
    pi = random_policy(S, A, rng=seed + 1)
    shared, per_state = _filter_targets(S, A, rng)
    tgt = {"classic": "classic", "bandlimited": "bandlimited", "shared": shared,
           "per-state": per_state}[target]
    dens = rng.random((S, A)) + 0.1 if density == "array" else density
    system = fs.projected_system(mdp, pi, basis, 0.4, tgt, dens, method=method)
    twin = system.dense()
    K, L = basis.n_columns, basis.n_low
    scale = np.abs(twin.M).max()
    for shape in [(S, K), (S, K, 3)]:
        y = rng.standard_normal(shape)
        for name in ("apply_m", "apply_m_t"):
            np.testing.assert_allclose(getattr(system, name)(y), getattr(twin, name)(y),
                                       atol=TOL * scale * np.abs(y).max())
        for name in ("apply_m_inv", "apply_m_inv_t"):
            ref = getattr(twin, name)(y)
            np.testing.assert_allclose(getattr(system, name)(y), ref,
                                       atol=TOL * np.abs(ref).max() * 1e2)
    # the low/high blocks behind the coupling
    yl, yh = rng.standard_normal((S, L)), rng.standard_normal((S, K - L))
    for name, arg in (("apply_mll", yl), ("apply_mll_t", yl), ("apply_mlh", yh),
                      ("apply_mlh_t", yl), ("apply_mll_inv", yl), ("apply_mll_inv_t", yl)):
        ref = getattr(twin, name)(arg)
        np.testing.assert_allclose(getattr(system, name)(arg), ref,
                                   atol=TOL * 1e2 * max(np.abs(ref).max(), scale))
    # the fixed point is M^{-1} r_soft in both
    np.testing.assert_allclose(system.reward_features, twin.reward_features,
                               atol=TOL * np.abs(twin.reward_features).max())


def test_operator_identities_on_a_large_sparse_system():
    """Past the dense size: M M^{-1} = I and <M x, y> = <x, M^T y> (no dense twin here)."""
    mdp = fs.garnet(900, 16, 4, discount=0.95, rng=3)
    assert mdp.n_states > fs._limits.DENSE_SOLVE_MAX
    mdp = mdp.to_sparse()
    basis = fs.FourierBasis(16, 2, 4)
    pi = fs.soft_value_iteration(mdp, 0.5).policy
    system = fs.projected_system(mdp, pi, basis, 0.5, "bandlimited")
    rng = np.random.default_rng(0)
    x, y = rng.standard_normal((2, 900, basis.n_columns))
    assert np.isclose((system.apply_m(x) * y).sum(), (x * system.apply_m_t(y)).sum(),
                      rtol=1e-12)
    back = system.apply_m(system.apply_m_inv(y))
    np.testing.assert_allclose(back, y, atol=1e-9 * np.abs(y).max())
    back_t = system.apply_m_t(system.apply_m_inv_t(y))
    np.testing.assert_allclose(back_t, y, atol=1e-9 * np.abs(y).max())
    assert system.solver.method == "krylov"
    # the fixed point solved through the system equals M^{-1} r_soft by the operator
    fp = fs.solve_fixed_point(mdp, pi, basis, 0.5, "bandlimited")
    np.testing.assert_allclose(system.apply_m_inv(system.reward_features), fp.omega,
                               atol=1e-9 * np.abs(fp.omega).max())


def test_perron_radius_of_a_nonnegative_chain_with_equal_row_sums():
    """The classic target in a complete basis: P_G = P_pi, radius exactly the discount."""
    mdp = random_mdp(30, 8, rng=4, discount=0.95, sparse=True)
    pi = random_policy(30, 8)
    complete = fs.FourierBasis.complete(8, 2)
    system = fs.projected_system(mdp, pi, complete, 0.3, "classic")
    chain = system.chain.toarray()
    assert chain.min() >= -1e-15
    dense = 0.95 * np.abs(np.linalg.eigvals(chain)).max()
    assert fs.spectral.chain_radius(system.chain, 0.95) == pytest.approx(dense, rel=1e-12)
    # not nonnegative: falls back to eigenvalues, and agrees with them
    signed = np.array([[0.5, -0.7], [0.4, 0.9]])
    assert fs.spectral.chain_radius(signed, 1.0) == pytest.approx(
        np.abs(np.linalg.eigvals(signed)).max(), rel=1e-12)


# ------------------------------------------------------------- product action grids
shapes_nd = st.sampled_from([(4, 4), (3, 5), (2, 3, 2), (3, 2, 2), (8,)])


def _nd_problem(S, shape, seed, kind="dft", band="max", sparse=False):
    """A random MDP on the product grid ``shape`` and a basis on it (cutoff 1, top 2)."""
    base = random_mdp(S, int(np.prod(shape)), rng=seed, sparse=sparse,
                      grid="periodic" if kind == "dft" else "interval")
    mdp = fs.TabularMDP(base.transitions, base.rewards, base.discount, grid=base.grid,
                        action_shape=shape)
    tops = fs.FourierBasis.top_frequency(shape, kind)
    kmax = tuple(min(2, t) for t in tops)
    basis = fs.FourierBasis(shape if len(shape) > 1 else shape[0], tuple(min(1, m) for m in
                            kmax) if len(shape) > 1 else min(1, kmax[0]),
                            kmax if len(shape) > 1 else kmax[0], kind,
                            band if len(shape) > 1 else "max")
    return mdp, basis


@settings(max_examples=25, deadline=None)
@given(st.integers(2, 5), shapes_nd, kinds, st.sampled_from(["max", "l1", "l2"]),
       st.integers(0, 10_000))
def test_nd_uniform_and_low_band_policies_make_the_targets_coincide(S, shape, kind, band,
                                                                     seed):
    mdp, basis = _nd_problem(S, shape, seed, kind, band)
    rng = np.random.default_rng(seed)
    A = mdp.n_actions
    dens = rng.random((S, A)) + 0.05
    for pi in (fs.uniform_policy(S, A), _low_band_policy(S, A, basis, rng)):
        assert np.abs(pi @ basis.high).max(initial=0.0) < 1e-12
        for density in (None, dens):
            c = fs.solve_fixed_point(mdp, pi, basis, 0.3, "classic", density)
            b = fs.solve_fixed_point(mdp, pi, basis, 0.3, "bandlimited", density)
            assert np.abs(c.q - b.q).max() < TOL * (1 + np.abs(c.q).max())


@settings(max_examples=20, deadline=None)
@given(st.integers(2, 5), shapes_nd, kinds, st.sampled_from(["max", "l1", "l2"]),
       st.integers(0, 10_000))
def test_nd_on_policy_classic_is_the_N_projection_of_the_exact_soft_q(S, shape, kind, band,
                                                                       seed):
    mdp, basis = _nd_problem(S, shape, seed, kind, band)
    pi = random_policy(S, mdp.n_actions, 1.0, rng=seed + 1)
    exact = fs.exact_soft_q(mdp, pi, 0.5)
    fp = fs.solve_fixed_point(mdp, pi, basis, 0.5, "classic")
    n = fs.stationary_density(mdp, pi)
    phi = basis.matrix
    V = np.einsum("ak,sa,al->skl", phi, n, phi)
    proj = np.linalg.solve(V, ((n * exact) @ phi)[..., None])[..., 0]
    assert np.abs(fp.omega - proj).max() < 1e-8 * (1 + np.abs(exact).max())


@pytest.mark.parametrize("shape, kind, band", [((4, 4), "dft", "max"), ((3, 4), "dct", "l1"),
                                               ((2, 3, 2), "dct", "l2"), ((4, 2, 2), "dft",
                                                                          "max")])
@pytest.mark.parametrize("target", ["classic", "bandlimited"])
def test_nd_structured_equals_dense_reference_and_closed_forms(shape, kind, band, target):
    mdp, basis = _nd_problem(5, shape, 7, kind, band, sparse=True)
    pi = random_policy(5, mdp.n_actions, 0.7, rng=3)
    for density in (None, np.random.default_rng(1).random((5, mdp.n_actions)) + 0.1):
        fp = fs.solve_fixed_point(mdp, pi, basis, 0.4, target, density)
        blk = fs.projected_blocks(mdp, pi, basis, 0.4, target, density)
        ref = fs.dense_fixed_point(blk)
        wl, wh = fs.block_closed_form(blk)
        scale = np.abs(ref).max()
        assert np.abs(fp.omega - ref).max() < TOL * scale
        assert np.abs(np.hstack([wl, wh]) - ref).max() < TOL * scale


def test_one_axis_through_the_product_path_gives_the_1d_answers_bit_for_bit():
    flat = random_mdp(6, 12, rng=5)
    tup = fs.TabularMDP(flat.transitions, flat.rewards, flat.discount, action_shape=(12,))
    pi = random_policy(6, 12, rng=2)
    for target in ("classic", "bandlimited"):
        a = fs.solve_fixed_point(flat, pi, fs.FourierBasis(12, 2, 4), 0.3, target)
        b = fs.solve_fixed_point(tup, pi, fs.FourierBasis((12,), 2, 4), 0.3, target)
        assert np.array_equal(a.omega, b.omega) and np.array_equal(a.q, b.q)
        assert a.coupling_norm == b.coupling_norm and a.radius == b.radius


def test_policy_adaptive_target_specs_are_understood_by_the_solver():
    mdp = random_mdp(6, 16, rng=1)
    pi = random_policy(6, 16, rng=2)
    basis = fs.FourierBasis(16, 2, 5)
    by_name = fs.solve_fixed_point(mdp, pi, basis, 0.4, "sinc:3")
    by_filter = fs.solve_fixed_point(mdp, pi, basis, 0.4, fs.Target.sinc(pi, mdp.grid, 3))
    assert np.array_equal(by_name.omega, by_filter.omega) and by_name.target.name == "sinc:3"
    with pytest.raises(fs.ValidationError, match="target must name one target"):
        fs.solve_fixed_point(mdp, pi, basis, 0.4, "sinc:3,gaussian")


def test_dense_reference_takes_the_policy_adaptive_specs_too():
    mdp = random_mdp(5, 8, rng=3)
    pi = random_policy(5, 8, rng=4)
    basis = fs.FourierBasis(8, 1, 3)
    for spec in ("sinc:3", "gaussian"):
        blk = fs.projected_blocks(mdp, pi, basis, 0.3, spec)
        fp = fs.solve_fixed_point(mdp, pi, basis, 0.3, spec)
        assert np.abs(fs.dense_fixed_point(blk) - fp.omega).max() < TOL * np.abs(fp.omega).max()


def test_a_system_built_like_another_targets_is_the_same_system():
    """projected_system(..., like=other): the Gram blocks, factors and X_L are lent by the
    other target's system, and the fixed point and every metric are unchanged."""
    mdp = random_mdp(15, 12, rng=2, sparse=True, sparsity=3)
    basis = fs.FourierBasis(12, 2, 5)
    pi = random_policy(15, 12, 0.6)
    dens = np.random.default_rng(1).random((15, 12)) + 0.1
    first = fs.projected_system(mdp, pi, basis, 0.4, "classic", dens)
    first.lh_norms()
    for target in ("bandlimited", "sinc:2"):
        alone = fs.projected_system(mdp, pi, basis, 0.4, target, dens)
        lent = fs.projected_system(mdp, pi, basis, 0.4, target, dens, like=first)
        assert lent.chol_t is first.chol_t and lent.gram_diag is first.gram_diag
        assert lent.shared is first.shared
        assert lent._x_low_matrix is first._x_low_matrix
        a, b = fs.fixed_point._solve(alone), fs.fixed_point._solve(lent)
        np.testing.assert_array_equal(a.omega, b.omega)
        assert a.coupling_norm == b.coupling_norm and a.radius == b.radius
        assert alone.lh_norms() == lent.lh_norms()
    with pytest.raises(fs.ValidationError, match="like: a system of the same"):
        fs.projected_system(mdp, pi, basis, 0.5, "bandlimited", dens, like=first)
    with pytest.raises(fs.ValidationError, match="like: its density differs"):
        fs.projected_system(mdp, pi, basis, 0.4, "bandlimited", dens + 0.1, like=first)


@pytest.mark.parametrize("sparse", [False, True])
@pytest.mark.parametrize("target", ["classic", "bandlimited"])
def test_coupling_lowrank_form_is_the_dense_coupling(sparse, target):
    """Gamma^LH = D + F G^T (block diagonal plus rank S, by Woodbury) equals the dense
    M_LL^{-1} M_LH, and the operator built on it (used up to COUPLING_LOWRANK_MAX states)
    gives the products and the norm of the dense matrix, for vectors and blocks."""
    S = 40
    mdp = fs.garnet(S, 16, 4, rng=3, sparse=sparse)
    basis = fs.FourierBasis(16, 1, 5)
    pi = fs.boltzmann_policy(np.random.default_rng(3).standard_normal((S, 16)), 0.8)
    system = fs.solve_fixed_point(mdp, pi, basis, 0.5, target).system
    G = system.coupling()
    D, F, g = system.coupling_lowrank()
    L = basis.n_low
    rebuilt = np.einsum("slt,th->slth", F, g).reshape(S * L, S * basis.n_high)
    for s in range(S):
        rebuilt[s * L:(s + 1) * L, s * basis.n_high:(s + 1) * basis.n_high] += D[s]
    scale = np.abs(G).max()
    np.testing.assert_allclose(rebuilt, G, rtol=0, atol=1e-12 * scale)
    op = system.coupling_operator()
    rng = np.random.default_rng(4)
    x, z = rng.standard_normal((G.shape[1], 3)), rng.standard_normal((G.shape[0], 3))
    np.testing.assert_allclose(op.matmat(x), G @ x, rtol=0, atol=1e-12 * scale * 10)
    np.testing.assert_allclose(op.rmatmat(z), G.T @ z, rtol=0, atol=1e-12 * scale * 10)
    np.testing.assert_allclose(op.matvec(x[:, 0]), G @ x[:, 0], rtol=0,
                               atol=1e-12 * scale * 10)
    norm = np.linalg.norm(G, 2)
    assert abs(fs.spectral.top_singular_value(op, tol=1e-10) - norm) < 1e-9 * norm


@pytest.mark.parametrize("held", [True, False])
@pytest.mark.parametrize("target,density", [("classic", "replay"), ("bandlimited", None),
                                            ("sinc:3", None), ("bandlimited", "behaviour")])
def test_coupling_operator_by_solves_is_the_dense_coupling(monkeypatch, target, density,
                                                            held):
    """Above COUPLING_LOWRANK_MAX each product applies the Woodbury form with one solve of
    the low system: the products equal the dense M_LL^{-1} M_LH and M_LL^{-1} applied to
    M_LH x (the blocks taken apart), for vectors and blocks, with the Gram blocks held or
    rebuilt from the density."""
    from fourier_sac import fixed_point

    S, A = 36, 16
    if not held:
        monkeypatch.setattr(fixed_point, "GRAM_HOLD_MAX_BYTES", 0)
    mdp = fs.garnet(S, A, 4, rng=8, sparse=True)
    basis = fs.FourierBasis(A, 2, 6)
    pi = fs.boltzmann_policy(np.random.default_rng(8).standard_normal((S, A)), 0.7)
    system = fs.solve_fixed_point(mdp, pi, basis, 0.5, target, density).system
    assert system.holds_gram is held
    G = system.coupling()
    monkeypatch.setattr(fixed_point, "COUPLING_LOWRANK_MAX", 0)
    assert not system.uses_lowrank
    op = system.coupling_operator()
    L, n_high = basis.n_low, basis.n_high
    rng = np.random.default_rng(9)
    x, z = rng.standard_normal((G.shape[1], 3)), rng.standard_normal((G.shape[0], 3))
    scale = np.abs(G).max() * 1e-10      # (per unit of |x|_1: solves meet 1e-12 relative)
    np.testing.assert_allclose(op.matmat(x), G @ x, rtol=0, atol=scale * np.abs(x).sum(0).max())
    np.testing.assert_allclose(op.rmatmat(z), G.T @ z, rtol=0, atol=scale * np.abs(z).sum(0).max())
    np.testing.assert_allclose(op.matvec(x[:, 0]), G @ x[:, 0], rtol=0,
                               atol=scale * np.abs(x[:, 0]).sum())
    np.testing.assert_allclose(op.rmatvec(z[:, 0]), G.T @ z[:, 0], rtol=0,
                               atol=scale * np.abs(z[:, 0]).sum())
    apart = system.apply_mll_inv(system.apply_mlh(x.reshape(S, n_high, 3)))
    np.testing.assert_allclose(op.matmat(x), apart.reshape(S * L, 3), rtol=0,
                               atol=scale * np.abs(x).sum(0).max())
    apart_t = system.apply_mlh_t(system.apply_mll_inv_t(z.reshape(S, L, 3)))
    np.testing.assert_allclose(op.rmatmat(z), apart_t.reshape(S * n_high, 3), rtol=0,
                               atol=scale * np.abs(z).sum(0).max())


@pytest.mark.parametrize("kind", ["dft", "dct"])
@pytest.mark.parametrize("density", [None, "replay", "behaviour"])
@pytest.mark.parametrize("shape, held", [(16, True), (16, False), ((6, 6), True)])
def test_coupling_start_is_the_image_of_the_constant(monkeypatch, kind, density, shape,
                                                     held):
    """coupling_start is V_LL^{-1} X_L 1 (from the assembled X_L), which is e_0 / phi_0 in
    every state when the basis holds the constant, on one axis and a product grid, with
    the Gram blocks held or not; None when the low side is longer."""
    from fourier_sac import fixed_point

    if not held:
        monkeypatch.setattr(fixed_point, "GRAM_HOLD_MAX_BYTES", 0)
    S, A = 25, int(np.prod(shape))
    mdp = fs.garnet(S, shape, 3, rng=2, sparse=True,
                    grid="periodic" if kind == "dft" else "interval")
    basis = (fs.FourierBasis(A, 1, 5, kind) if shape == 16
             else fs.FourierBasis(shape, 1, 3, kind))
    pi = fs.boltzmann_policy(np.random.default_rng(2).standard_normal((S, A)), 0.6)
    system = fs.projected_system(mdp, pi, basis, 0.5, "bandlimited", density)
    assert system.holds_gram is held
    L = basis.n_low
    image = system._x_low(np.ones(S))                      # X_L 1, (S, L)
    expected = np.linalg.solve(system.gram_ll, image[..., None])[..., 0]
    start = system.coupling_start()
    np.testing.assert_allclose(start, expected.ravel(), rtol=0, atol=1e-12)
    constant = np.zeros((S, L))
    constant[:, 0] = 1.0 / basis.low[0, 0]
    np.testing.assert_allclose(start, constant.ravel(), rtol=0, atol=1e-10)
    wide = fs.FourierBasis(A, 5, 6, kind) if shape == 16 else fs.FourierBasis(shape, 1, 1,
                                                                              kind)
    assert wide.n_low > wide.n_high
    assert fs.projected_system(mdp, pi, wide, 0.5, "bandlimited").coupling_start() is None


def test_coupling_operator_without_high_band():
    """A basis whose columns are all low: Gamma^LH has no columns, its products are empty."""
    mdp = fs.garnet(10, 8, rng=1)
    basis = fs.FourierBasis(8, 3, 3)
    assert basis.n_high == 0
    fp = fs.solve_fixed_point(mdp, fs.uniform_policy(10, 8), basis, 0.5, "classic")
    op = fp.system.coupling_operator()
    assert op.shape == (10 * basis.n_low, 0)
    assert op.matvec(np.zeros(0)).shape == (10 * basis.n_low,)
    assert not op.matvec(np.zeros(0)).any()
    assert op.rmatvec(np.ones(10 * basis.n_low)).shape == (0,)
    assert fp.coupling_norm == 0.0


@pytest.mark.parametrize("target", ["classic", "bandlimited"])
def test_mll_inverse_by_the_lowrank_form_equals_the_solves(target):
    """Once coupling_lowrank is computed, M_LL^{-1} and M_LL^{-T} go through it
    (V^{-1} + F T V^{-1}): the same products as the Woodbury solves, vectors and blocks."""
    S = 30
    mdp = fs.garnet(S, 16, 4, rng=6, sparse=True)
    basis = fs.FourierBasis(16, 1, 5)
    pi = fs.boltzmann_policy(np.random.default_rng(6).standard_normal((S, 16)), 0.8)
    system = fs.solve_fixed_point(mdp, pi, basis, 0.5, target).system
    L = basis.n_low
    rng = np.random.default_rng(7)
    ys = [rng.standard_normal((S, L)), rng.standard_normal((S, L, 3))]
    before = [(system.apply_mll_inv(y), system.apply_mll_inv_t(y)) for y in ys]
    assert system.uses_lowrank
    system.coupling_lowrank()
    for y, (fwd, adj) in zip(ys, before, strict=True):
        np.testing.assert_allclose(system.apply_mll_inv(y), fwd, rtol=0, atol=1e-11)
        np.testing.assert_allclose(system.apply_mll_inv_t(y), adj, rtol=0, atol=1e-11)
        # and they invert M_LL, M_LL^T
        np.testing.assert_allclose(system.apply_mll(system.apply_mll_inv(y)), y, atol=1e-11)
        np.testing.assert_allclose(system.apply_mll_t(system.apply_mll_inv_t(y)), y,
                                   atol=1e-11)


@pytest.fixture
def gram_rebuilt(monkeypatch):
    """Systems that hold no Gram blocks and rebuild them in blocks of 5 states."""
    import fourier_sac.fixed_point as fixed_point

    monkeypatch.setattr(fixed_point, "GRAM_HOLD_MAX_BYTES", 0)
    monkeypatch.setattr(fixed_point, "GRAM_BLOCK_STATES", 5)


@pytest.mark.parametrize("sparse", [True, False])
@pytest.mark.parametrize("target", ["classic", "bandlimited"])
@pytest.mark.parametrize("factored", [False, True])
def test_systems_that_rebuild_their_gram_blocks_equal_those_that_hold_them(
        sparse, target, factored, monkeypatch):
    """Above GRAM_HOLD_MAX_BYTES the Gram blocks are rebuilt per block of states, and
    above DENSITY_HOLD_MAX_BYTES the on-policy density is kept as d and pi: every piece
    and result agrees with the held system's to rounding."""
    import fourier_sac.fixed_point as fixed_point

    mdp = random_mdp(23, 12, rng=4, discount=0.9, sparse=sparse)
    basis = fs.FourierBasis(12, 2, 4)
    pi = random_policy(23, 12, rng=5)
    held = fs.solve_fixed_point(mdp, pi, basis, 0.4, target)
    monkeypatch.setattr(fixed_point, "GRAM_HOLD_MAX_BYTES", 0)
    monkeypatch.setattr(fixed_point, "GRAM_BLOCK_STATES", 5)
    if factored:
        monkeypatch.setattr(fixed_point, "DENSITY_HOLD_MAX_BYTES", 0)
    rebuilt = fs.solve_fixed_point(mdp, pi, basis, 0.4, target)
    a, b = held.system, rebuilt.system
    assert a.holds_gram and not b.holds_gram and b.chol_t is None
    assert b.density.factored == factored and not a.density.factored
    tol = 1e-12
    np.testing.assert_allclose(b.n, a.n, rtol=1e-14, atol=0)
    assert b.density.norm() == pytest.approx(np.linalg.norm(a.n), rel=1e-14)
    other = fs.projected_system(mdp, pi, basis, 0.4, "bandlimited", like=b)
    assert other.density is b.density
    fs.projected_system(mdp, pi, basis, 0.4, "bandlimited", "on-policy", like=b)
    with pytest.raises(ValueError, match="like: its density differs"):
        fs.projected_system(mdp, pi, basis, 0.4, "bandlimited", "mixed", like=b)
    for name in ("gram_solved", "gram_t", "gram_lh", "gram_ll", "gram_low_solved"):
        ref = np.asarray(getattr(a, name))
        np.testing.assert_allclose(getattr(b, name), ref, rtol=0,
                                   atol=tol * np.abs(ref).max())
    np.testing.assert_allclose(b.gram_factor()[0], a.gram_factor()[0], rtol=0,
                               atol=tol * np.abs(a.gram_factor()[0]).max())
    assert b.condition_blocks == pytest.approx(a.condition_blocks, rel=1e-10)
    scale = np.abs(held.omega).max()
    np.testing.assert_allclose(rebuilt.omega, held.omega, rtol=0, atol=tol * scale)
    np.testing.assert_allclose(rebuilt.omega_lowres, held.omega_lowres, rtol=0,
                               atol=tol * np.abs(held.omega_lowres).max())
    assert rebuilt.coupling_norm == pytest.approx(held.coupling_norm, rel=1e-9)
    y = np.random.default_rng(0).standard_normal((23, basis.n_columns))
    np.testing.assert_allclose(b.apply_m_inv(y), a.apply_m_inv(y), rtol=0,
                               atol=tol * np.abs(a.apply_m_inv(y)).max())
    np.testing.assert_allclose(b.apply_m_t(y), a.apply_m_t(y), rtol=0,
                               atol=tol * np.abs(a.apply_m_t(y)).max())


def test_rebuilt_gram_blocks_name_the_singular_state(small_mdp, gram_rebuilt):
    """The per-block check names the state in the whole MDP (block offset added)."""
    basis = fs.FourierBasis(12, 2, 4)  # 9 columns
    pi = fs.uniform_policy(7, 12)
    dens = np.ones((7, 12))
    dens[6, 4:] = 0.0          # state 6 (the second block of 5) weighs only 4 actions
    with pytest.raises(fs.SingularSystemError, match=r"singular at 1 state\(s\) \[6\]"):
        fs.solve_fixed_point(small_mdp, pi, basis, 0.1, density=dens)
    dens[1, 4:] = 0.0          # and state 1, in the first block: both are named
    with pytest.raises(fs.SingularSystemError, match=r"singular at 2 state\(s\) \[1, 6\]"):
        fs.solve_fixed_point(small_mdp, pi, basis, 0.1, density=dens)
    q = np.random.default_rng(0).standard_normal((7, 12))
    with pytest.warns(fs.IllConditionedWarning, match=r"ill-conditioned: condition \d"):
        fs.solve_fixed_point(small_mdp, fs.boltzmann_policy(q, 0.1), basis, 0.1)


def test_targets_with_the_same_low_band_share_the_low_problem():
    """The classic and band-limited targets have the same low mean features: systems built
    alike share P_G^low, its solver, cond(M_LL) and omega^lowres (each caller its own copy),
    which equal those of a system built alone; a target with another low band (sinc) and
    another solver method get their own."""
    mdp = random_mdp(40, 16, rng=3, sparse=True, sparsity=4)
    basis = fs.FourierBasis(16, 2, 6)
    pi = random_policy(40, 16, 0.5)
    c = fs.projected_system(mdp, pi, basis, 0.3, "classic", "replay")
    b = fs.projected_system(mdp, pi, basis, 0.3, "bandlimited", like=c)
    L = basis.n_low
    assert np.array_equal(c.mean_features[:, :L], b.mean_features[:, :L])
    assert b.chain_low is c.chain_low and b.solver_low is c.solver_low
    lc, lb = c.lowres_solution(), b.lowres_solution()
    assert lb is not lc and np.array_equal(lb, lc)
    assert b.mll_condition() == c.mll_condition()
    alone = fs.projected_system(mdp, pi, basis, 0.3, "bandlimited", "replay")
    np.testing.assert_allclose(alone.lowres_solution(), lb, rtol=1e-12, atol=1e-14)
    assert alone.mll_condition() == pytest.approx(b.mll_condition(), rel=1e-12)
    sinc = fs.projected_system(mdp, pi, basis, 0.3, "sinc:2", like=c)
    assert sinc.chain_low is not c.chain_low and sinc.solver_low is not c.solver_low
    gm = fs.projected_system(mdp, pi, basis, 0.3, "bandlimited", like=c, method="gmres")
    assert gm.solver_low is not c.solver_low and gm.solver_low.method == "gmres"


@pytest.mark.parametrize("factored", [False, True])
def test_x_low_from_p_pi_equals_the_passes_for_a_policy_within_the_row_sum_tolerance(
        monkeypatch, factored):
    """On-policy, X_L's constant-column block is built from the kept P_pi; for a policy
    whose rows sum to 1 only within the accepted 1e-8 it still equals the per-column
    passes (and M_LL M_LL^{-1} is the identity through the low system), held or factored
    density."""
    from fourier_sac import fixed_point

    if factored:
        monkeypatch.setattr(fixed_point, "DENSITY_HOLD_MAX_BYTES", 0)
    mdp = random_mdp(30, 16, rng=6, sparse=True, sparsity=4)
    basis = fs.FourierBasis(16, 2, 6)
    pi = random_policy(30, 16, 0.7) * (1 + 9e-9 * np.random.default_rng(2).random((30, 1)))
    system = fs.projected_system(mdp, pi, basis, 0.3, "bandlimited")
    assert "state_chain" in system.shared and system.density.factored is factored
    low, n = basis.low, system.n
    passes = sp.vstack([mdp.state_matrix(n * low[:, k]) for k in range(system.n_low)])
    X = system._x_low_matrix
    assert abs(X - passes).max() <= 1e-14 * abs(passes).max()
    y = np.random.default_rng(3).standard_normal((30, system.n_low))
    np.testing.assert_allclose(system.apply_mll(system.apply_mll_inv(y)), y, atol=1e-12)


def test_alternating_low_bands_keep_each_low_problem():
    """Systems alike with two different low bands, built in turns, each find their own low
    problem again (keyed by the low mean features), not a rebuilt one."""
    mdp = random_mdp(25, 16, rng=8, sparse=True, sparsity=4)
    basis = fs.FourierBasis(16, 2, 6)
    pi = random_policy(25, 16, 0.5)
    c = fs.projected_system(mdp, pi, basis, 0.3, "classic", "replay")
    s = fs.projected_system(mdp, pi, basis, 0.3, "sinc:2", like=c)
    b = fs.projected_system(mdp, pi, basis, 0.3, "bandlimited", like=s)
    s2 = fs.projected_system(mdp, pi, basis, 0.3, "sinc:2", like=b)
    assert s.solver_low is not c.solver_low
    assert b.solver_low is c.solver_low and s2.solver_low is s.solver_low
    assert len(c.shared["low_problems"]) == 2


@pytest.mark.parametrize("factored", [False, True])
@pytest.mark.parametrize("kind, shape", [("dft", 16), ("dct", 16), ("dft", (4, 4))])
def test_policy_chain_told_from_the_features_agrees_with_the_weights(monkeypatch, factored,
                                                                     kind, shape):
    """On-policy, the chain weights n_s(a) (phi(a) . x_s) are told to be the policy from x
    alone (O(S K)): for the classic target's chain and the low chain of the classic and
    band-limited targets (whose low mean features are the policy's) it says so, the chain
    is the kept P_pi, and the weights formed whole are within the bound it uses; for the
    band-limited and sinc chains, the sinc target's low chain, and x moved by 1e-9, it
    does not (and the chain is then a pass equal to the weights' state matrix)."""
    from fourier_sac import fixed_point

    if factored:
        monkeypatch.setattr(fixed_point, "DENSITY_HOLD_MAX_BYTES", 0)
    S = 30
    A = int(np.prod(shape))
    mdp = fs.garnet(S, shape, 4, rng=7, sparse=True,
                    grid="periodic" if kind == "dft" else "interval")
    basis = (fs.FourierBasis(A, 2, 6, kind) if shape == 16
             else fs.FourierBasis(shape, 1, 2, kind))
    pi = random_policy(S, A, 0.6, rng=8) * (1 + 9e-9 * np.random.default_rng(9).random((S, 1)))
    phi = basis.matrix
    for target, same, same_low in (("classic", True, True), ("bandlimited", False, True),
                                   ("sinc:2", False, False)):
        system = fs.projected_system(mdp, pi, basis, 0.3, target)
        assert system.density.factored is factored
        shared, n = system.shared, system.density
        told = fixed_point._weights_are_policy(mdp, system.gram_solved, phi, n, pi, shared)
        assert told is same
        assert (system.chain is shared["state_chain"]) is same
        weights = system.n * (system.gram_solved @ phi.T)
        if same:
            assert np.abs(weights - pi).max() <= fixed_point._SAME_AS_POLICY
        else:
            exact = mdp.state_matrix(weights)
            assert abs(system.chain - exact).max() <= 1e-14
        low = fixed_point._weights_are_policy(mdp, system.gram_low_solved, basis.low, n, pi,
                                              shared)
        assert low is same_low
        assert (system.chain_low is shared["state_chain"]) is same_low
        if not same_low:
            low_weights = system.n * (system.gram_low_solved @ basis.low.T)
            assert abs(system.chain_low - mdp.state_matrix(low_weights)).max() <= 1e-14
        moved = system.gram_solved + 1e-9
        assert not fixed_point._weights_are_policy(mdp, moved, phi, n, pi, shared)


@pytest.mark.parametrize("factored", [False, True])
def test_weights_told_by_their_values_where_the_bound_fails(factored):
    """Where the O(k) bound fails on a few states because x_s is off along an action the
    policy hardly takes, those states are decided by their weights: told the policy when
    the weights n_s(a) phi(a) . x_s are within the tolerance of it there, not told when
    they are not or x_s is NaN, and left to the whole comparison when the bound fails on
    more than the share checked; for a held density and a factored one."""
    from fourier_sac import fixed_point

    S, A = 12, 8
    mdp = fs.garnet(S, A, 3, rng=4, sparse=True)
    rng = np.random.default_rng(5)
    # orthonormal features with the constant first: phi x moves one action only
    q, _ = np.linalg.qr(np.column_stack([np.ones(A), rng.standard_normal((A, A - 1))]))
    phi = q * np.sign(q[0, 0])
    pi = rng.random((S, A)) + 0.1
    pi[:, 3] = 1e-6
    pi /= pi.sum(axis=1, keepdims=True)
    d = rng.random(S) + 0.5
    d /= d.sum()
    density = (fixed_point._Density(state=d, policy=pi) if factored
               else fixed_point._Density(d[:, None] * pi))
    exact = np.zeros((S, A))
    exact[:, 0] = 1.0 / (phi[0, 0] * d)

    def told(eps, states):
        x = exact.copy()
        x[states] += eps * phi[3]            # phi x_s moves by eps at action 3 alone
        verdict = fixed_point._weights_are_policy(mdp, x, phi, density, pi, {})
        off = np.abs(density.whole() * (x @ phi.T) - pi).max()
        return verdict, off

    bound = d[0] * np.abs(phi).max() * np.abs(1e-8 * phi[3]).sum()
    assert bound > 1e2 * fixed_point._SAME_AS_POLICY        # the bound alone says no ...
    verdict, off = told(1e-8, [0])       # ... the weights, off by 1e-6 d_0 1e-8, say yes
    assert verdict is True and off <= fixed_point._SAME_AS_POLICY
    verdict, off = told(1e-3, [0])       # off by 1e-9 d_0: not the policy
    assert verdict is False and off > fixed_point._SAME_AS_POLICY
    assert told(np.nan, [0])[0] is False
    assert told(1e-8, list(range(S)))[0] is False       # every state fails the bound
    verdict, off = told(0.0, [])
    assert verdict is True and off <= fixed_point._SAME_AS_POLICY


@pytest.mark.parametrize("p, q", [(3, 5), (5, 3), (2, 0), (0, 3)])
def test_block_diagonal_products_are_the_blockwise_products(p, q):
    """The block-diagonal form of per-state blocks times one and many right-hand sides
    (one or two trailing axes) is each block times its state's part, to rounding; empty
    blocks give zeros."""
    from fourier_sac import fixed_point

    rng = np.random.default_rng(2)
    blocks = rng.standard_normal((7, p, q))
    for x in (rng.standard_normal((7, q)), rng.standard_normal((7, q, 4)),
              rng.standard_normal((7, q, 2, 3))):
        want = np.stack([blocks[s] @ x[s].reshape(q, int(np.prod(x.shape[2:])))
                         for s in range(7)]).reshape((7, p) + x.shape[2:])
        got = fixed_point._times_block_diagonal(fixed_point._block_diagonal(blocks), x)
        assert got.shape == want.shape
        np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-14)
        if q == 0:
            assert not got.any()
    view = np.swapaxes(rng.standard_normal((7, q, p)), 1, 2)[:, ::-1]   # not contiguous
    x = rng.standard_normal((7, q))
    np.testing.assert_allclose(
        fixed_point._times_block_diagonal(fixed_point._block_diagonal(view), x),
        np.einsum("skl,sl->sk", view, x), rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("held", [True, False])
def test_off_diagonal_gram_products_are_the_gram_blocks(monkeypatch, held):
    """V_LH x and V_HL z of a system, its Gram blocks held or rebuilt (after lh_norms has
    kept V_LH), by copies or, above BLOCK_COPY_MAX_BYTES, the views, and V_LL^-1 y, are
    the blocks of system.gram (formed whole) applied state by state."""
    from fourier_sac import fixed_point

    if not held:
        monkeypatch.setattr(fixed_point, "GRAM_HOLD_MAX_BYTES", 0)
    mdp = fs.garnet(40, 16, 3, rng=3, sparse=True)
    basis = fs.FourierBasis(16, 2, 6)
    pi = random_policy(40, 16, 0.5, rng=4)
    rng = np.random.default_rng(5)
    L = basis.n_low
    for copy_limit in (2**26, 0):
        monkeypatch.setattr(fixed_point, "BLOCK_COPY_MAX_BYTES", copy_limit)
        system = fs.projected_system(mdp, pi, basis, 0.3, "bandlimited")
        assert system.holds_gram is held
        system.lh_norms()
        V = np.einsum("ak,sa,al->skl", basis.matrix, system.n, basis.matrix)
        x = rng.standard_normal((40, basis.n_high, 2))
        z = rng.standard_normal((40, L))
        np.testing.assert_allclose(system._apply_gram_lh(x),
                                   np.einsum("skl,sl...->sk...", V[:, :L, L:], x),
                                   rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(system._apply_gram_lh(z, transpose=True),
                                   np.einsum("slk,sl->sk", V[:, :L, L:], z),
                                   rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(system._low_inv_times(z),
                                   np.linalg.solve(V[:, :L, :L], z[..., None])[..., 0],
                                   rtol=1e-9, atol=1e-12)
        as_views = isinstance(system.shared["block_diagonal_hl"], np.ndarray)
        assert as_views is (copy_limit == 0)
