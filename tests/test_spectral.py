"""fourier_sac.spectral: the operator estimates against dense linear algebra."""

import warnings

import numpy as np
import pytest
from conftest import random_mdp, random_policy
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import fourier_sac as fs
from fourier_sac import _limits
from fourier_sac.spectral import top_singular_value


@settings(max_examples=40, deadline=None)
@given(m=st.integers(1, 60), n=st.integers(1, 60), seed=st.integers(0, 2**16),
       kind=st.sampled_from(["gaussian", "cluster", "rank1", "repeated"]))
def test_top_singular_value_is_the_2_norm(m, n, seed, kind):
    """Golub-Kahan-Lanczos against the dense SVD: within its tolerance (1e-8, relative)
    of the top singular value, or, inside a cluster of singular values at the top (width
    1e-6 here), within the cluster; never above the 2-norm."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((m, n))
    if kind != "gaussian":
        U, _, Vt = np.linalg.svd(A, full_matrices=False)
        s = {"cluster": 1.0 + 1e-6 * rng.random(U.shape[1]),     # no gap at the top
             "rank1": np.r_[3.0, np.zeros(U.shape[1] - 1)],
             "repeated": np.r_[2.0, 2.0, rng.random(max(U.shape[1] - 2, 0))][:U.shape[1]]}[kind]
        A = (U * s) @ Vt
    want = np.linalg.norm(A, 2)
    got = top_singular_value(A)
    width = 1e-6 if kind == "cluster" else 0.0
    assert abs(got - want) <= (1e-8 + width) * want + 1e-14
    assert got <= want * (1 + 1e-14) + 1e-14


@settings(max_examples=40, deadline=None)
@given(m=st.integers(1, 80), n=st.integers(1, 80), seed=st.integers(0, 2**16),
       kind=st.sampled_from(["gaussian", "decay", "rank1", "repeated"]),
       max_basis=st.integers(5, 9))
def test_restarted_top_singular_value_is_the_2_norm(m, n, seed, kind, max_basis):
    """With bases of 5-9 vectors (thick restarts from the top half of the
    Ritz vectors, at least 3) the
    estimate meets the same bound as without restarts: within 1e-8 of the 2-norm, never
    above."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((m, n))
    if kind != "gaussian":
        U, _, Vt = np.linalg.svd(A, full_matrices=False)
        r = U.shape[1]
        s = {"decay": 0.9 ** np.arange(r),            # slow decay: many restarts
             "rank1": np.r_[3.0, np.zeros(r - 1)],
             "repeated": np.r_[2.0, 2.0, rng.random(max(r - 2, 0))][:r]}[kind]
        A = (U * s) @ Vt
    want = np.linalg.norm(A, 2)
    got = top_singular_value(A, max_basis=max_basis, max_steps=2000)
    assert abs(got - want) <= 1e-8 * want + 1e-14
    assert got <= want * (1 + 1e-14) + 1e-14


def test_restarts_keep_the_basis_within_its_budget(monkeypatch):
    """The default basis size comes from LANCZOS_BASIS_MAX_BYTES: a budget of 6 vectors
    of the shorter side restarts (the basis never holds more) and still finds the
    2-norm."""
    from fourier_sac import spectral

    A = np.random.default_rng(3).standard_normal((400, 300)) * 0.97 ** np.arange(300)
    monkeypatch.setattr(_limits, "LANCZOS_BASIS_MAX_BYTES", 6 * 8 * 300)
    assert spectral._lanczos_basis_size(300) == 6
    sizes = []
    real = spectral._Basis.append

    def append(self, x):
        real(self, x)
        sizes.append(self.size)

    monkeypatch.setattr(spectral._Basis, "append", append)
    got = top_singular_value(A, max_steps=1000)
    assert max(sizes) == 6
    assert abs(got - np.linalg.norm(A, 2)) <= 1e-8 * np.linalg.norm(A, 2)
    with pytest.raises(ValueError, match="max_basis must be at least 5, got 4"):
        top_singular_value(A, max_basis=4)


def test_top_singular_value_of_zero_and_empty_operators():
    assert top_singular_value(np.zeros((5, 3))) == 0.0
    assert top_singular_value(np.zeros((0, 3))) == 0.0


@pytest.mark.parametrize("route", ["lowrank", "solves"])
@pytest.mark.parametrize("target", ["classic", "bandlimited", "sinc:3"])
@pytest.mark.parametrize("density", [None, "replay"])
def test_coupling_norm_of_the_operator_is_the_dense_svd(monkeypatch, target, density, route):
    """The operator routes (Gamma^LH = D + F G^T up to COUPLING_LOWRANK_MAX states; above,
    each application a solve of the low system) against the SVD of the dense coupling,
    forced on a small problem."""
    from fourier_sac import fixed_point

    mdp = random_mdp(30, 16, rng=4, sparse=True, sparsity=4)
    basis = fs.FourierBasis(16, 2, 6)
    pi = random_policy(30, 16, 0.5)
    fp = fs.solve_fixed_point(mdp, pi, basis, 0.3, target, density)
    dense = np.linalg.norm(fp.coupling, 2)
    if route == "solves":
        monkeypatch.setattr(fixed_point, "COUPLING_LOWRANK_MAX", 0)
    # (the operator itself: on-policy classic, coupling_norm would take the local route)
    estimate = top_singular_value(fp.system.coupling_operator(), tol=1e-7)
    # stopping rule 1e-7 relative; the Krylov solves inside each application ~1e-10
    assert estimate == pytest.approx(dense, rel=1e-6)
    monkeypatch.setattr(_limits, "DENSE_SPECTRAL_MAX", 0)
    assert fs.spectral.coupling_norm(fp.system) == pytest.approx(dense, rel=1e-6)


@pytest.mark.parametrize("target", ["bandlimited", "sinc:3"])
def test_coupling_norm_through_relaxed_krylov_solves_is_the_dense_svd(target):
    """Above DENSE_SOLVE_MAX and COUPLING_LOWRANK_MAX the low system is solved by Krylov,
    to COUPLING_SOLVE_RTOL inside Lanczos: the norm still matches the SVD of the dense
    coupling (LAPACK solves) to the stopping rule."""
    S, A = _limits.DENSE_SOLVE_MAX + 100, 8
    assert S > _limits.COUPLING_LOWRANK_MAX
    mdp = fs.garnet(S, A, 4, discount=0.99, sparse=True, rng=5)
    basis = fs.FourierBasis(A, 1, 2)                    # 3 low and 2 high columns
    pi = fs.boltzmann_policy(mdp.rewards, 0.5)
    fp = fs.solve_fixed_point(mdp, pi, basis, 0.5, target)
    assert fp.system.solver_low.method == "krylov"
    dense = np.linalg.norm(fp.system.coupling(), 2)
    assert fs.spectral.coupling_norm(fp.system) == pytest.approx(dense, rel=1e-6)
    assert fp.system.solver_low.info.method in ("bicgstab", "gmres")
    with pytest.raises(fs.ValidationError, match="rtol"):       # refused when built
        fp.system.coupling_operator(rtol=1e-3)


def _nd_problem(S, shape, seed, kind, sparse):
    """A random MDP on the action grid ``shape`` (one axis or a product) and a basis on it
    with a high band."""
    base = random_mdp(S, int(np.prod(shape)), rng=seed, sparse=sparse,
                      grid="periodic" if kind == "dft" else "interval")
    mdp = fs.TabularMDP(base.transitions, base.rewards, base.discount, grid=base.grid,
                        action_shape=shape)
    if len(shape) == 1:
        return mdp, fs.FourierBasis(shape[0], 1, min(3, fs.FourierBasis.top_frequency(
            shape, kind)[0]), kind)
    tops = fs.FourierBasis.top_frequency(shape, kind)
    return mdp, fs.FourierBasis(shape, tuple(1 for _ in shape),
                                tuple(min(2, t) for t in tops), kind)


@settings(max_examples=30, deadline=None)
@given(S=st.integers(2, 12), shape=st.sampled_from([(8,), (12,), (4, 4), (3, 4), (2, 3, 2)]),
       kind=st.sampled_from(["dft", "dct"]), sparse=st.booleans(),
       temperature=st.sampled_from([0.25, 0.5, 1.0, 5.0]), seed=st.integers(0, 2**16),
       density=st.sampled_from([None, "discounted"]))
def test_local_coupling_norm_is_the_dense_norm_where_the_coupling_is_local(
        S, shape, kind, sparse, temperature, seed, density):
    """Classic target, density d(s) pi(a|s), the constant in the basis: Gamma^LH is block
    diagonal, and the per-state norm equals the SVD of the dense coupling (solved through
    the low system), on one axis and on product grids."""
    mdp, basis = _nd_problem(S, shape, seed, kind, sparse)
    pi = random_policy(S, mdp.n_actions, temperature, rng=seed + 1)
    from fourier_sac import fixed_point

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fs.IllConditionedWarning)
        try:
            system = fs.solve_fixed_point(mdp, pi, basis, 0.3, "classic", density).system
        except fs.SingularSystemError:      # (a peaked policy on a small grid)
            assume(False)
    local = system.local_coupling_norm()
    if basis.n_high == 0:           # (a small product grid's basis may have no high band)
        assert local == 0.0
        return
    # the Gram rounding (of the size of the trace) through V_LL^{-1}
    tau = float((np.trace(system.gram, axis1=1, axis2=2)
                 / np.linalg.eigvalsh(system.gram_ll)[:, 0]).max())
    allowance = fixed_point.LOCAL_COUPLING_ROUNDING * basis.n_columns * np.finfo(float).eps
    if allowance * tau > fixed_point.LOCAL_COUPLING_MAX_ERROR:
        assert local is None        # too ill-conditioned to tell g = 0 from rounding
        return
    assert local is not None
    dense = np.linalg.norm(system.coupling(), 2)
    # both backward stable: they agree to the blocks' rounding, tau u
    assert local == pytest.approx(dense, rel=1e-10 + 100 * tau * allowance, abs=1e-12)


@pytest.mark.parametrize("block", [None, 37])
def test_local_coupling_norm_screens_by_frobenius_and_misses_no_state(monkeypatch, block):
    """The local norm takes exact 2-norms only where |D_s|_F, an upper bound, exceeds the
    largest found: it is max_s |D_s|_2 over every state (SVDs of all the blocks), in one
    block of states and in many, with a planted state whose norm is the largest."""
    from fourier_sac import fixed_point

    if block is not None:
        monkeypatch.setattr(fixed_point, "GRAM_BLOCK_STATES", block)
    S, A = 300, 16
    mdp = fs.garnet(S, A, 4, rng=11, sparse=True)
    basis = fs.FourierBasis(A, 1, 5)
    logits = np.random.default_rng(11).standard_normal((S, A))
    logits[250] *= 6.0          # a peaked state: a large D_s
    pi = fs.boltzmann_policy(logits, 1.0)
    system = fs.projected_system(mdp, pi, basis, 0.5, "classic")
    D = np.linalg.solve(system.gram_ll, system.gram_lh)
    norms = np.linalg.norm(D, 2, axis=(1, 2))
    assert int(np.argmax(norms)) == 250
    assert system.local_coupling_norm() == pytest.approx(norms.max(), rel=1e-12)


@pytest.mark.parametrize("target, density", [("bandlimited", None), ("sinc:3", None),
                                             ("classic", "replay"), ("classic", "behaviour"),
                                             ("bandlimited", "discounted")])
def test_local_coupling_norm_refuses_a_coupling_that_is_not_local(target, density):
    """Off the classic-target, d(s) pi(a|s) case the Woodbury term is there: the local
    norm says None (the norm then needs the low system), and the dense coupling indeed
    has energy off its per-state blocks."""
    S, A = 12, 16
    mdp = random_mdp(S, A, rng=3, sparse=True, sparsity=4)
    basis = fs.FourierBasis(A, 2, 6)
    pi = random_policy(S, A, 0.5)
    system = fs.solve_fixed_point(mdp, pi, basis, 0.3, target, density).system
    assert system.local_coupling_norm() is None
    L, n_high = system.n_low, basis.n_high
    gamma = system.coupling().reshape(S, L, S, n_high)
    off = gamma.copy()
    off[np.arange(S), :, np.arange(S), :] = 0.0
    assert np.abs(off).max() > 1e-6 * np.abs(gamma).max()


@pytest.mark.parametrize("held", [True, False])
def test_coupling_norm_above_the_dense_size_takes_the_local_norm(monkeypatch, held):
    """Above DENSE_SPECTRAL_MAX the on-policy classic norm is the per-state one, equal to
    Lanczos through the low system; with the Gram blocks rebuilt per block of states
    (not held) it is the same number."""
    from fourier_sac import fixed_point

    mdp = fs.garnet(400, 32, 5, discount=0.95, sparse=True, rng=2)
    basis = fs.FourierBasis(32, 2, 8)
    pi = fs.boltzmann_policy(mdp.rewards, 0.4)
    if not held:
        monkeypatch.setattr(fixed_point, "GRAM_HOLD_MAX_BYTES", 0)
        monkeypatch.setattr(fixed_point, "GRAM_BLOCK_STATES", 64)
    fp = fs.solve_fixed_point(mdp, pi, basis, 0.4, "classic")
    assert fp.system.holds_gram is held
    assert basis.n_high * mdp.n_states > _limits.DENSE_SPECTRAL_MAX
    krylov = top_singular_value(fp.system.coupling_operator(), tol=1e-9)
    assert fp.system.local_coupling_norm() == pytest.approx(krylov, rel=1e-8)
    assert fp.coupling_norm == fp.system.local_coupling_norm()


@settings(max_examples=25, deadline=None)
@given(S=st.integers(3, 40), A=st.sampled_from([8, 16]), seed=st.integers(0, 2**16),
       target=st.sampled_from(["bandlimited", "sinc:2", "classic"]),
       density=st.sampled_from([None, "replay", "behaviour"]),
       temperature=st.sampled_from([0.3, 1.0]))
def test_chain_radius_with_the_row_sum_eigenvalue_deflated_is_the_dense_radius(
        S, A, seed, target, density, temperature):
    """Every target's chain in a basis with the constant has equal row sums c; the
    deflated power check gives |c| only where the dense spectrum says so (signed chains
    included), and chain_radius is the dense radius."""
    from fourier_sac import spectral

    mdp = random_mdp(S, A, rng=seed, sparse=True, sparsity=3)
    pi = random_policy(S, A, temperature, rng=seed + 1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fs.IllConditionedWarning)
        chain = fs.projected_system(mdp, pi, fs.FourierBasis(A, 1, 3), temperature, target,
                                    density).chain
    dense = np.abs(np.linalg.eigvals(chain.toarray())).max()
    assert fs.spectral.chain_radius(chain, 0.9) == pytest.approx(0.9 * dense, rel=1e-9)
    deflated = spectral._deflated_radius(chain)
    if deflated is not None:
        assert deflated == pytest.approx(dense, rel=1e-9)


@pytest.mark.parametrize("seed", [0, 7, 16])
def test_chain_radius_above_the_dense_size_takes_the_deflated_check(monkeypatch, seed):
    """Signed band-limited chains (replay density) above RADIUS_DENSE_MAX (forced down):
    the radius is |c| from the deflated check, with no eigensolver, and equals the dense
    spectral radius."""
    import scipy.sparse.linalg as spla

    S, A = 300, 16
    mdp = random_mdp(S, A, rng=seed, sparse=True, sparsity=3)
    pi = random_policy(S, A, 0.3, rng=seed + 1)
    chain = fs.projected_system(mdp, pi, fs.FourierBasis(A, 1, 3), 0.3, "bandlimited",
                                "replay").chain
    assert chain.data.min() < 0
    dense = np.abs(np.linalg.eigvals(chain.toarray())).max()
    monkeypatch.setattr(_limits, "RADIUS_DENSE_MAX", 50)

    def no_eigensolver(*args, **kwargs):
        raise AssertionError("ARPACK called")

    monkeypatch.setattr(spla, "eigs", no_eigensolver)
    assert fs.spectral.chain_radius(chain, 0.9) == pytest.approx(0.9 * dense, rel=1e-12)


def test_deflated_radius_refuses_a_chain_with_an_eigenvalue_beyond_its_row_sum():
    """Rows summing to 1 with a planted eigenvalue 1.2 (P = 1 u^T + 1.2 z w^T, u.z = 0,
    w.1 = 0, w.z = 1): the check sees the rest of the spectrum outgrow 1 and declines, and
    the radius is the planted 1.2."""
    from fourier_sac import spectral

    rng = np.random.default_rng(7)
    S = 600
    u = rng.random(S)
    u /= u.sum()
    z = rng.standard_normal(S)
    z -= (u @ z) / (u @ u) * u                     # u . z = 0
    w = rng.standard_normal(S)
    w -= w.mean()                                  # w . 1 = 0
    w -= (w @ z - 1.0) * (z - z.mean()) / ((z - z.mean()) @ z)   # w . z = 1, still w . 1 = 0
    P = np.outer(np.ones(S), u) + 1.2 * np.outer(z, w)
    assert np.allclose(P.sum(axis=1), 1.0) and np.isclose(w @ z, 1.0)
    assert spectral._deflated_radius(P) is None
    assert fs.spectral.chain_radius(P, 0.5) == pytest.approx(0.6, rel=1e-9)


def _counting(A):
    """A as an operator that counts its products."""
    import scipy.sparse.linalg as spla

    count = [0]

    def mv(x):
        count[0] += 1
        return A @ x

    return spla.LinearOperator(A.shape, matvec=mv, rmatvec=lambda y: A.T @ y,
                               dtype=float), count


def test_top_singular_pair_vector_and_a_warm_start_from_a_neighbour():
    """The returned vector is the top right singular vector (shorter side); started from
    it, a neighbouring operator gives the same norm (to the stopping rule) in fewer
    products than from the random start."""
    from fourier_sac.spectral import top_singular_pair

    rng = np.random.default_rng(3)
    U, _ = np.linalg.qr(rng.standard_normal((400, 150)))
    V, _ = np.linalg.qr(rng.standard_normal((150, 150)))
    sigma = np.sort(1.0 - 0.4 * rng.random(150))[::-1]
    A = (U * sigma) @ V.T
    s, v = top_singular_pair(A, tol=1e-9)
    assert s == pytest.approx(sigma[0], rel=1e-12)
    assert np.linalg.norm(A.T @ (A @ v) - s**2 * v) < 1e-7 * s**2
    B = A + 1e-3 * rng.standard_normal(A.shape) / np.sqrt(A.size)
    cold_op, cold = _counting(B)
    warm_op, warm = _counting(B)
    exact = np.linalg.norm(B, 2)
    assert top_singular_value(cold_op, tol=1e-9) == pytest.approx(exact, rel=1e-12)
    assert top_singular_value(warm_op, tol=1e-9, start=v) == pytest.approx(exact, rel=1e-12)
    assert warm[0] < cold[0]


def test_a_warm_start_orthogonal_to_the_top_direction_still_finds_it():
    """A start lying in an invariant subspace without the top direction (the second
    vector of a tight pair) would trap Lanczos there; mixed with the random start it
    does not."""
    sigma = np.r_[1.0, 0.999, np.linspace(0.5, 0.1, 58)]
    A = np.diag(sigma)
    trap = np.eye(60)[1]
    assert top_singular_value(A, tol=1e-10, start=trap) == pytest.approx(1.0, rel=1e-10)
    # a start of another length, zero or not finite is refused by name
    for bad in (np.ones(7), np.zeros(60), np.full(60, np.nan)):
        with pytest.raises(fs.ValidationError, match="start"):
            top_singular_value(A, start=bad)


def test_lanczos_without_convergence_warns_and_returns_the_last_ritz_pair():
    """max_steps ends the iteration with a warning (pointing at the caller), the estimate
    below the top and its Ritz vector, a unit vector whose Rayleigh quotient is the
    estimate squared; with and without a restart at the last step."""
    from fourier_sac.spectral import top_singular_pair

    A = np.diag(np.r_[1.0, 0.9999, np.linspace(0.5, 0.1, 40)])
    for max_steps, max_basis in ((3, None), (8, None), (9, 5)):
        with pytest.warns(RuntimeWarning, match="no convergence") as record:
            sigma, v = top_singular_pair(A, tol=1e-14, max_steps=max_steps,
                                         max_basis=max_basis)
        assert record[0].filename == __file__
        assert 0.9 < sigma <= 1.0 + 1e-12
        assert np.linalg.norm(v) == pytest.approx(1.0, rel=1e-12)
        assert v @ (A.T @ (A @ v)) == pytest.approx(sigma**2, rel=1e-10)
    with pytest.raises(fs.ValidationError, match="max_steps"):
        top_singular_pair(A, max_steps=0)


@pytest.mark.parametrize("temperature", [3.0, 10.0, 100.0])
def test_local_coupling_norm_near_the_uniform_policy(temperature):
    """Near the uniform policy D_s and m_H,s are tiny while the Gram entries are not:
    the rounding of g_s is of the Gram's size, not of its terms', and the coupling is
    still read as local (it was refused when the allowance scaled with |D_s| |m_L,s|)."""
    mdp = fs.garnet(60, 64, 5, discount=0.9, sparse=True, rng=0)
    basis = fs.FourierBasis(64, 2, 8)
    pi = fs.boltzmann_policy(mdp.rewards, temperature)
    system = fs.projected_system(mdp, pi, basis, temperature, "classic")
    local = system.local_coupling_norm()
    assert local is not None
    assert local == pytest.approx(np.linalg.norm(system.coupling(), 2), rel=1e-9)
