"""Reward-noise gains: exact structured route vs dense route, Monte Carlo and ground truth."""

import numpy as np
import pytest

import fourier_sac as fs
from fourier_sac.analysis.noise import (
    GAIN_FIELDS,
    NoiseGain,
    _noise_map,
    noise_gain,
    noise_monte_carlo,
    noise_sweep,
    noise_temperature_sweep,
    ou_covariance,
)


def _vals(g: NoiseGain) -> np.ndarray:
    return np.array([getattr(g, f) for f in GAIN_FIELDS])


@pytest.fixture(scope="module")
def problem():
    mdp = fs.garnet(7, 10, rng=2)
    basis = fs.FourierBasis(10, 1, 3)
    pi = fs.boltzmann_policy(np.random.default_rng(2).standard_normal((7, 10)), 0.7)
    return mdp, basis, pi


TARGETS = ["classic", "bandlimited", fs.gaussian_kernel_filter(10, 0.15)]


# ------------------------------------------------------------ ou_covariance
def test_ou_covariance_structure():
    A = 12
    C = ou_covariance(A, 0.3)
    x = fs.action_grid(A, "periodic")
    assert C[0, 1] == pytest.approx(np.exp(-(x[1] - x[0]) / 0.3))
    # wrapped distance: the grid's ends are neighbours on the circle
    assert C[0, A - 1] == pytest.approx(C[0, 1])
    np.testing.assert_allclose(C, np.roll(np.roll(C, 1, 0), 1, 1))  # circulant
    np.testing.assert_allclose(np.diag(C), 1.0)
    assert np.linalg.eigvalsh(C).min() > 0
    Ci = ou_covariance(A, 0.3, grid="interval", white=0.25)
    xi = fs.action_grid(A, "interval")
    assert Ci[0, A - 1] == pytest.approx(np.exp(-(xi[-1] - xi[0]) / 0.3))
    np.testing.assert_allclose(np.diag(Ci), 1.25)
    np.testing.assert_allclose(ou_covariance(A, np.inf), np.ones((A, A)))
    for grid in ("periodic", "interval"):
        for length in (0.01, 0.5, 5.0):
            assert np.linalg.eigvalsh(ou_covariance(64, length, grid=grid)).min() > -1e-12


@pytest.mark.parametrize("length", [0.0, -0.2, float("nan")])
def test_bad_length_raises(problem, length):
    mdp, basis, pi = problem
    with pytest.raises(ValueError, match="length"):
        ou_covariance(8, length)
    with pytest.raises(ValueError, match="length"):
        noise_gain(mdp, pi, basis, length=length)
    with pytest.raises(ValueError, match="length"):
        noise_sweep(mdp, pi, basis, lengths=[0.1, length])
    with pytest.raises(ValueError, match="length"):
        noise_monte_carlo(mdp, pi, basis, length=length, n_samples=10)


@pytest.mark.parametrize("white", [-0.1, float("inf")])
def test_bad_white_raises(problem, white):
    mdp, basis, pi = problem
    with pytest.raises(ValueError, match="white"):
        ou_covariance(8, 0.2, white=white)
    with pytest.raises(ValueError, match="white"):
        noise_gain(mdp, pi, basis, white=white)
    with pytest.raises(ValueError, match="white"):
        noise_temperature_sweep(mdp, basis, [1.0], white=white)


def test_bad_covariance_raises(problem):
    mdp, basis, pi = problem
    A = mdp.n_actions
    with pytest.raises(ValueError, match="covariance"):
        noise_gain(mdp, pi, basis, covariance=np.eye(A + 1))
    asym = np.eye(A)
    asym[0, 1] = 0.5
    with pytest.raises(ValueError, match="covariance"):
        noise_gain(mdp, pi, basis, covariance=asym)
    with pytest.raises(ValueError, match="covariance"):
        noise_gain(mdp, pi, basis, covariance=-np.eye(A))
    with pytest.raises(ValueError, match="method"):
        noise_gain(mdp, pi, basis, method="hutchinson")


# ---------------------------------------------------------------- the map
def test_linear_map_is_the_fixed_point_response(problem):
    """Delta omega from the S x S elimination equals re-solving with perturbed rewards."""
    mdp, basis, pi = problem
    eps = np.random.default_rng(0).standard_normal((3, mdp.n_states, mdp.n_actions))
    for target in TARGETS:
        nm = _noise_map(mdp, pi, basis, target, None)
        d = nm.apply(eps)
        base = fs.solve_fixed_point(mdp, pi, basis, 0.4, target)
        for i in range(3):
            pert = fs.TabularMDP(mdp.transitions, mdp.rewards + eps[i], mdp.discount)
            moved = fs.solve_fixed_point(pert, pi, basis, 0.4, target)
            np.testing.assert_allclose(moved.omega - base.omega, d[i], atol=1e-11)


# --------------------------------------------------------- exact vs dense
@pytest.mark.parametrize("target", TARGETS, ids=["classic", "bandlimited", "filtered"])
@pytest.mark.parametrize("density", ["on-policy", "behaviour"])
def test_structured_equals_dense(problem, target, density):
    mdp, basis, pi = problem
    dens = None
    if density == "behaviour":  # off-policy: a broader behaviour policy's density
        dens = fs.behaviour_density(mdp, fs.mix_policy(pi, 0.5))
    for kw in (dict(length=0.2), dict(length=1.5, white=0.3)):
        g = noise_gain(mdp, pi, basis, target, density=dens, **kw)
        d = noise_gain(mdp, pi, basis, target, density=dens, method="dense", **kw)
        np.testing.assert_allclose(_vals(g), _vals(d), rtol=1e-10, atol=0)
        assert g.method == "structured" and d.method == "dense"


def test_structured_on_sparse_mdp_equals_dense():
    mdp = fs.garnet(30, 8, 4, rng=5, sparse=True)
    basis = fs.FourierBasis(8, 1, 3)
    pi = fs.boltzmann_policy(np.random.default_rng(5).standard_normal((30, 8)), 1.0)
    for target in ("classic", "bandlimited"):
        g = noise_gain(mdp, pi, basis, target, length=0.3)
        d = noise_gain(mdp.to_dense(), pi, basis, target, length=0.3, method="dense")
        np.testing.assert_allclose(_vals(g), _vals(d), rtol=1e-10, atol=0)


def test_threads_and_krylov_give_the_dense_gains(monkeypatch):
    """The structured route's S solves in blocks of NOISE_SOLVE_COLUMNS, on threads, by the
    dense LU and (sizes made small) by the column-by-column BiCGSTAB used above
    DENSE_FACTOR_MAX: the same gains as the dense route, and bit for bit the same whatever
    the thread count."""
    from fourier_sac import _linalg
    from fourier_sac._limits import NOISE_SOLVE_COLUMNS

    S = 2 * NOISE_SOLVE_COLUMNS + 13          # three blocks, the last one partial
    mdp = fs.garnet(S, 8, 3, rng=4, sparse=True)
    basis = fs.FourierBasis(8, 1, 3)
    pi = fs.boltzmann_policy(np.random.default_rng(4).standard_normal((S, 8)), 1.0)
    dense = _vals(noise_gain(mdp.to_dense(), pi, basis, "bandlimited", length=0.3,
                             method="dense"))
    lu = [_vals(noise_gain(mdp, pi, basis, "bandlimited", length=0.3, threads=t))
          for t in (1, 2)]
    monkeypatch.setattr(_linalg, "DENSE_SOLVE_MAX", 10)         # Krylov for this S,
    monkeypatch.setattr(_linalg, "DENSE_FACTOR_MAX", 10)        # no dense LU,
    monkeypatch.setattr(_linalg, "SPARSE_FACTOR_RHS_FRACTION", 0)      # no sparse LU
    nm = _noise_map(mdp, pi, basis, "bandlimited", None)
    assert nm.system.solver.method == "krylov"
    calls = []
    one = _linalg._bicgstab
    monkeypatch.setattr(_linalg, "_bicgstab",
                        lambda *a, **k: calls.append(a[1].shape) or one(*a, **k))
    krylov = [_vals(noise_gain(mdp, pi, basis, "bandlimited", length=0.3, threads=t))
              for t in (1, 3)]
    assert len(calls) >= 2 * S                  # every column by BiCGSTAB, twice over
    nm.prepare(2)
    assert nm.system.solver._factor is None and nm.system.solver.info.method == "bicgstab"
    np.testing.assert_array_equal(lu[0], lu[1])
    np.testing.assert_array_equal(krylov[0], krylov[1])
    # BiCGSTAB stops at a relative residual of 1e-12 (the condition number of
    # I - 0.9 P_G is ~ 20): the gains agree to well below 1e-9
    for got in (lu[0], krylov[0]):
        np.testing.assert_allclose(got, dense, rtol=1e-9, atol=0)
    with pytest.raises(ValueError, match="threads"):
        noise_gain(mdp, pi, basis, threads=0)


def test_per_state_covariance_and_linearity(problem):
    mdp, basis, pi = problem
    S, A = mdp.n_states, mdp.n_actions
    zero = noise_gain(mdp, pi, basis, covariance=np.zeros((A, A)))
    assert _vals(zero).tolist() == [0.0, 0.0, 0.0, 0.0]
    C1 = ou_covariance(A, 0.1)
    C2 = ou_covariance(A, 0.8, white=0.2)
    g1 = _vals(noise_gain(mdp, pi, basis, covariance=C1))
    g2 = _vals(noise_gain(mdp, pi, basis, covariance=C2))
    g12 = _vals(noise_gain(mdp, pi, basis, covariance=2 * C1 + 3 * C2))
    np.testing.assert_allclose(g12, 2 * g1 + 3 * g2, rtol=1e-12)
    np.testing.assert_allclose(_vals(noise_gain(mdp, pi, basis, length=0.1)), g1,
                               rtol=1e-12)
    # per-state covariances: noise only in state 3 plus the dense route agrees
    scale = np.zeros(S)
    scale[3] = 1.0
    Cs = scale[:, None, None] * C1[None]
    gs = noise_gain(mdp, pi, basis, covariance=Cs)
    ds = noise_gain(mdp, pi, basis, covariance=Cs, method="dense")
    np.testing.assert_allclose(_vals(gs), _vals(ds), rtol=1e-10)
    # independent states: the gains add over states
    total = sum(_vals(noise_gain(mdp, pi, basis,
                                 covariance=np.eye(S)[s][:, None, None] * C1[None]))
                for s in range(S))
    np.testing.assert_allclose(total, g1, rtol=1e-10)


@pytest.mark.parametrize("temperature", [0.0, 3.0])
def test_gain_is_the_fixed_points_response_at_any_temperature(problem, temperature):
    """Why noise_gain takes no temperature: one reward perturbation moves the fixed point
    by the same amount at every temperature, and that move is the gain of the rank-one
    covariance that carries it (one state, one direction along the actions)."""
    mdp, basis, pi = problem
    S, A, L = mdp.n_states, mdp.n_actions, basis.n_low
    e, s0 = np.random.default_rng(7).standard_normal(A), 2
    cov = np.zeros((S, A, A))
    cov[s0] = np.outer(e, e)
    eps = np.zeros((S, A))
    eps[s0] = e
    bumped = fs.TabularMDP(mdp.transitions, mdp.rewards + eps, mdp.discount, mdp.initial,
                           mdp.grid)
    move = (fs.solve_fixed_point(bumped, pi, basis, temperature, "bandlimited").omega
            - fs.solve_fixed_point(mdp, pi, basis, temperature, "bandlimited").omega)
    g = noise_gain(mdp, pi, basis, "bandlimited", covariance=cov)
    assert g.omega_low == pytest.approx((move[:, :L] ** 2).sum(), rel=1e-9)
    assert g.omega_high == pytest.approx((move[:, L:] ** 2).sum(), rel=1e-9)
    dv = (pi * (move @ basis.matrix.T)).sum(axis=1)
    d = fs.stationary_density(mdp, pi).sum(axis=1)
    assert g.value == pytest.approx((d * dv**2).sum(), rel=1e-9)


def test_a_number_where_the_target_goes_is_named():
    """The removed temperature argument, passed by position, gets a clear error."""
    mdp, basis = fs.garnet(4, 6, 2, rng=0), fs.FourierBasis(6, 1, 2)
    with pytest.raises(TypeError, match="target must be .* got the number 0.5"):
        noise_gain(mdp, fs.uniform_policy(4, 6), basis, 0.5)


# ---------------------------------------------------------- ground truth
def test_complete_basis_on_policy_equals_exact_soft_q_perturbation(problem):
    """Complete basis, on-policy: the classic fixed point is the soft Q itself, so its
    perturbation is (I - discount P_pi)^{-1} eps, computed here from the explicit P_pi."""
    mdp, _, pi = problem
    S, A = mdp.n_states, mdp.n_actions
    basis = fs.FourierBasis(A, 2, A // 2)
    assert basis.is_complete
    C = ou_covariance(A, 0.25, white=0.1)
    g = noise_gain(mdp, pi, basis, "classic", length=0.25, white=0.1)
    P = mdp.transitions.reshape(S * A, S)
    P_pi = (P[:, :, None] * pi[None, :, :]).reshape(S * A, S * A)
    T = np.linalg.inv(np.eye(S * A) - mdp.discount * P_pi)
    Cq = T @ np.kron(np.eye(S), C) @ T.T  # Cov(Delta Q)
    n = fs.stationary_density(mdp, pi).ravel()
    assert g.q == pytest.approx(n @ np.diag(Cq), rel=1e-9)
    Pi = np.kron(np.eye(S), np.ones((1, A))) * pi.ravel()[None, :]
    d = fs.stationary_state_distribution(mdp, pi)
    assert g.value == pytest.approx(d @ np.diag(Pi @ Cq @ Pi.T), rel=1e-9)
    # orthonormal complete basis: coefficient errors carry the unweighted Q error
    assert g.omega_low + g.omega_high == pytest.approx(np.trace(Cq), rel=1e-9)


def test_uniform_policy_targets_share_gains():
    """At the uniform policy, on-policy, classic and band-limited fixed points coincide for
    every reward (paper_appendix.md, section 5), hence so do their noise gains."""
    mdp = fs.garnet(6, 8, rng=3)
    basis = fs.FourierBasis(8, 1, 3)
    pi = fs.uniform_policy(6, 8)
    c = noise_gain(mdp, pi, basis, "classic", length=0.3)
    b = noise_gain(mdp, pi, basis, "bandlimited", length=0.3)
    np.testing.assert_allclose(_vals(c), _vals(b), rtol=1e-9)


# ------------------------------------------------------------ Monte Carlo
@pytest.mark.parametrize("target", TARGETS, ids=["classic", "bandlimited", "filtered"])
def test_monte_carlo_agrees_within_four_standard_errors(problem, target):
    mdp, basis, pi = problem
    g = noise_gain(mdp, pi, basis, target, length=0.3, white=0.2)
    mc = noise_monte_carlo(mdp, pi, basis, target, length=0.3, white=0.2,
                           n_samples=4000, rng=7)
    z = mc.zscores(g)
    assert max(abs(v) for v in z.values()) < 4, z
    for f in GAIN_FIELDS:  # the standard errors are small relative to the gains
        assert getattr(mc, f + "_se") < 0.05 * getattr(g, f)


def test_monte_carlo_per_state_covariance_and_reproducible(problem):
    mdp, basis, pi = problem
    S, A = mdp.n_states, mdp.n_actions
    Cs = np.linspace(0.5, 2.0, S)[:, None, None] * ou_covariance(A, 0.5)[None]
    g = noise_gain(mdp, pi, basis, "bandlimited", covariance=Cs)
    mc = noise_monte_carlo(mdp, pi, basis, "bandlimited", covariance=Cs,
                           n_samples=3000, rng=1, batch=700)
    assert max(abs(v) for v in mc.zscores(g).values()) < 4
    again = noise_monte_carlo(mdp, pi, basis, "bandlimited", covariance=Cs,
                              n_samples=3000, rng=1, batch=700)
    assert again == mc


def test_monte_carlo_draws_do_not_depend_on_the_chunking(problem, monkeypatch):
    """The draws come from one stream consumed in order: batches of any size, and the
    memory cap on a chunk (NOISE_CHUNK_ELEMENTS), give the same estimate to rounding."""
    from fourier_sac.analysis import noise

    mdp, basis, pi = problem
    S, A = mdp.n_states, mdp.n_actions
    runs = [noise_monte_carlo(mdp, pi, basis, "bandlimited", n_samples=50, rng=3,
                              batch=b) for b in (50, 7, 1)]
    monkeypatch.setattr(noise, "NOISE_CHUNK_ELEMENTS", 3 * S * A)     # chunks of 3 draws
    sizes = []
    apply = noise._NoiseMap.apply
    monkeypatch.setattr(noise._NoiseMap, "apply",
                        lambda self, eps: sizes.append(len(eps)) or apply(self, eps))
    runs.append(noise_monte_carlo(mdp, pi, basis, "bandlimited", n_samples=50, rng=3))
    assert max(sizes) == 3 and sum(sizes) == 50
    for run in runs[1:]:
        for f in GAIN_FIELDS:
            assert getattr(run, f) == pytest.approx(getattr(runs[0], f), rel=1e-12)
            assert getattr(run, f + "_se") == pytest.approx(getattr(runs[0], f + "_se"),
                                                            rel=1e-9)


# ------------------------------------------------------------------ sweeps
def test_noise_sweep_matches_noise_gain(problem):
    mdp, basis, pi = problem
    lengths = [0.05, 0.3, 2.0]
    df = noise_sweep(mdp, pi, basis, targets=TARGETS[:2], lengths=lengths, white=0.1)
    assert list(df.columns) == ["length", "target", "white", "gain_low", "gain_high",
                                "gain_q", "gain_value"]
    assert len(df) == 6
    for row in df.itertuples():
        g = noise_gain(mdp, pi, basis, row.target, length=row.length, white=0.1)
        np.testing.assert_allclose([row.gain_low, row.gain_high, row.gain_q, row.gain_value],
                                   _vals(g), rtol=1e-12)


def test_noise_temperature_sweep(problem):
    mdp, basis, _ = problem
    temps = [0.0, 0.3, 3.0]
    df = noise_temperature_sweep(mdp, basis, temps, length=0.3)
    assert df.temperature.tolist() == [0.0, 0.0, 0.3, 0.3, 3.0, 3.0]
    # the greedy policy's on-policy density leaves Gram blocks singular: flagged, not raised
    assert df.singular.tolist() == [True, True, False, False, False, False]
    assert df[df.singular].gain_low.isna().all()
    for row in df[~df.singular].itertuples():
        pi = fs.soft_value_iteration(mdp, row.temperature).policy
        g = noise_gain(mdp, pi, basis, row.target, length=0.3)
        np.testing.assert_allclose([row.gain_low, row.gain_high, row.gain_q, row.gain_value],
                                   _vals(g), rtol=1e-12)
    assert df.entropy.is_monotonic_increasing


def test_result_reprs_are_one_line():
    from conftest import assert_one_line_repr, random_mdp

    mdp, basis, pi = random_mdp(5, 8), fs.FourierBasis(8, 1, 3), fs.uniform_policy(5, 8)
    g = noise_gain(mdp, pi, basis, "bandlimited")
    assert_one_line_repr(g, "target='bandlimited'", "omega_low=", "omega_high=", "q=",
                         "value=", "length=0.2", "method='structured'")
    mc = noise_monte_carlo(mdp, pi, basis, n_samples=20, rng=0)
    assert_one_line_repr(mc, "target='classic'", "n_samples=20", "omega_low=", "+-")


def test_noise_gains_on_a_product_grid_structured_equal_dense():
    base = fs.garnet(5, 12, rng=2)
    mdp = fs.TabularMDP(base.transitions, base.rewards, base.discount, action_shape=(3, 4))
    basis = fs.FourierBasis((3, 4), 1, (1, 2))
    pi = fs.soft_value_iteration(mdp, 0.5).policy
    cov = ou_covariance((3, 4), 0.4)
    # the product-grid OU kernel is the tensor product of the 1-D kernels
    np.testing.assert_allclose(cov, np.kron(ou_covariance(3, 0.4), ou_covariance(4, 0.4)),
                               rtol=1e-12)
    for target in ("classic", "bandlimited"):
        g = noise_gain(mdp, pi, basis, target, length=0.4)
        d = noise_gain(mdp, pi, basis, target, length=0.4, method="dense")
        np.testing.assert_allclose(list(g.as_dict().values())[:4],
                                   list(d.as_dict().values())[:4], rtol=1e-9)
