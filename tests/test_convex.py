"""Convex ground truth: the soft dual LP against soft value iteration, and min-MSPBE."""

import numpy as np
import pytest

import fourier_sac as fs
from fourier_sac.analysis.convex import (
    ConvexSolverError,
    MSPBEResult,
    SoftLPResult,
    min_mspbe,
    soft_optimal_lp,
)

# (seed, S, A, n_successors, discount): small random Garnets.
CASES = [(0, 6, 4, 3, 0.9), (1, 8, 6, 3, 0.9), (2, 10, 8, 4, 0.95), (3, 7, 5, 2, 0.5)]


def _garnet(seed, S, A, k, discount, **kw):
    return fs.garnet(S, A, k, rng=seed, discount=discount, **kw)


def _flow_residual(mdp, x, mu):
    """``sum_a x(s', a) - (1 - gamma) mu(s') - gamma sum_{s,a} p(s'|s,a) x(s,a)``, (S,)."""
    P = mdp.flat_transitions
    inflow = np.asarray(P.T @ x.ravel()).ravel()
    return x.sum(axis=1) - (1 - mdp.discount) * mu - mdp.discount * inflow


# ------------------------------------------------------------------ soft LP vs VI
@pytest.mark.parametrize("temperature", [0.1, 1.0])
@pytest.mark.parametrize("case", CASES)
def test_lp_matches_soft_value_iteration(case, temperature):
    mdp = _garnet(*case)
    lp = soft_optimal_lp(mdp, temperature)
    vi = fs.soft_value_iteration(mdp, temperature)
    assert isinstance(lp, SoftLPResult)
    assert lp.status == "optimal" and lp.solver == "CLARABEL"
    ref = float(mdp.initial @ vi.v)
    assert abs(lp.value - ref) <= 1e-6 * abs(ref)
    assert np.abs(lp.policy - vi.policy).max() <= 1e-4
    # multipliers of the flow constraints are V*
    assert lp.reached.all()
    assert np.abs(lp.state_values - vi.v).max() <= 1e-6 * (1 + np.abs(vi.v).max())
    assert 0 <= lp.gap <= 1e-6 * (1 + abs(ref))
    np.testing.assert_allclose(lp.policy.sum(axis=1), 1.0, atol=1e-12)


@pytest.mark.parametrize("case", CASES)
def test_lp_temperature_zero_is_the_ordinary_lp(case):
    mdp = _garnet(*case)
    lp = soft_optimal_lp(mdp, 0.0)
    vi = fs.soft_value_iteration(mdp, 0.0)
    ref = float(mdp.initial @ vi.v)
    assert abs(lp.value - ref) <= 1e-6 * abs(ref)
    # whatever the split between tied actions, the LP's policy is optimal
    achieved = float(mdp.initial @ fs.exact_soft_v(mdp, lp.policy, 0.0))
    assert abs(achieved - ref) <= 1e-6 * abs(ref)
    assert np.abs(lp.state_values - vi.v).max() <= 1e-6 * (1 + np.abs(vi.v).max())


@pytest.mark.parametrize("temperature", [0.0, 0.5])
@pytest.mark.parametrize("sparse", [False, True])
def test_occupancy_satisfies_flow_constraints(temperature, sparse):
    mdp = _garnet(4, 9, 6, 3, 0.9, sparse=sparse)
    assert mdp.is_sparse == sparse
    lp = soft_optimal_lp(mdp, temperature)
    x = lp.occupancy
    assert x.shape == (9, 6) and (x >= 0).all()
    assert abs(x.sum() - 1.0) < 1e-8
    assert np.abs(_flow_residual(mdp, x, mdp.initial)).max() < 1e-8
    # the occupancy is the discounted occupancy of the returned policy
    d = fs.discounted_density(mdp, lp.policy)
    np.testing.assert_allclose(x, d, atol=1e-7)
    # and its objective is the reported value
    from scipy.special import rel_entr

    ent = rel_entr(x, x.sum(axis=1, keepdims=True)).sum()
    obj = ((mdp.rewards * x).sum() - temperature * ent) / (1 - mdp.discount)
    assert abs(obj - lp.value) < 1e-10 * (1 + abs(lp.value))


def test_sparse_and_dense_agree():
    mdp = _garnet(5, 8, 5, 3, 0.9)
    a = soft_optimal_lp(mdp, 0.3)
    b = soft_optimal_lp(mdp.to_sparse(), 0.3)
    assert abs(a.value - b.value) < 1e-8 * abs(a.value)
    assert np.abs(a.policy - b.policy).max() < 1e-5


def test_scs_agrees_with_clarabel():
    mdp = _garnet(6, 6, 4, 3, 0.9)
    vi = fs.soft_value_iteration(mdp, 0.5)
    lp = soft_optimal_lp(mdp, 0.5, solver="scs")
    assert lp.solver == "SCS"
    ref = float(mdp.initial @ vi.v)
    assert abs(lp.value - ref) <= 1e-6 * abs(ref)
    assert np.abs(lp.policy - vi.policy).max() <= 1e-4


def test_custom_initial_distribution():
    mdp = _garnet(7, 7, 4, 3, 0.8)
    mu = np.random.default_rng(0).dirichlet(np.ones(7))
    lp = soft_optimal_lp(mdp, 0.2, initial=mu)
    vi = fs.soft_value_iteration(mdp, 0.2)
    assert abs(lp.value - mu @ vi.v) <= 1e-6 * abs(mu @ vi.v)
    np.testing.assert_array_equal(lp.initial, mu)
    assert np.abs(_flow_residual(mdp, lp.occupancy, mu)).max() < 1e-8


@pytest.mark.parametrize("temperature", [0.0, 0.5])
def test_unreached_states_are_reported(temperature):
    # State 0 is absorbing and the only initial state: states 1 and 2 are never visited.
    P = np.zeros((3, 3, 3))
    P[0, :, 0] = 1.0
    P[1] = 1.0 / 3
    P[2, :, [0, 2]] = 0.5
    R = np.random.default_rng(0).standard_normal((3, 3))
    mdp = fs.TabularMDP(P, R, 0.9, initial=np.array([1.0, 0.0, 0.0]))
    lp = soft_optimal_lp(mdp, temperature)
    vi = fs.soft_value_iteration(mdp, temperature)
    np.testing.assert_array_equal(lp.reached, [True, False, False])
    assert np.isnan(lp.state_values[1:]).all()
    np.testing.assert_allclose(lp.policy[1:], 1.0 / 3)
    assert abs(lp.value - vi.v[0]) <= 1e-6 * abs(vi.v[0])
    assert abs(lp.state_values[0] - vi.v[0]) <= 1e-6 * abs(vi.v[0])
    assert np.abs(lp.policy[0] - vi.policy[0]).max() <= 1e-4
    assert lp.occupancy[1:].max() < 1e-9


def test_single_state_closed_form():
    from scipy.special import logsumexp

    R = np.array([[0.0, 1.0, 2.0]])
    mdp = fs.TabularMDP(np.ones((1, 3, 1)), R, 0.9)
    lp = soft_optimal_lp(mdp, 0.5)
    closed = 0.5 * logsumexp(R / 0.5) / (1 - 0.9)
    assert abs(lp.value - closed) < 1e-8 * closed
    assert np.abs(lp.policy - fs.boltzmann_policy(R, 0.5)).max() <= 1e-4


# ----------------------------------------------------------------- LP bad inputs
def test_lp_rejects_bad_inputs():
    mdp = _garnet(0, 5, 4, 2, 0.9)
    with pytest.raises(ValueError, match="temperature must be finite and >= 0, got -0.1"):
        soft_optimal_lp(mdp, -0.1)
    with pytest.raises(ValueError, match="temperature"):
        soft_optimal_lp(mdp, float("nan"))
    with pytest.raises(TypeError, match="temperature must be a real number"):
        soft_optimal_lp(mdp, "hot")
    with pytest.raises(ValueError, match=r"initial must have shape \(5,\), got \(4,\)"):
        soft_optimal_lp(mdp, 0.1, initial=np.full(4, 0.25))
    with pytest.raises(ValueError, match="initial sums to 0.5, expected 1"):
        soft_optimal_lp(mdp, 0.1, initial=np.full(5, 0.1))
    with pytest.raises(ValueError, match=r"initial\[0\] is -0.2, expected >= 0"):
        soft_optimal_lp(mdp, 0.1, initial=np.array([-0.2, 0.3, 0.3, 0.3, 0.3]))
    with pytest.raises(ValueError, match="solver must be one of"):
        soft_optimal_lp(mdp, 0.1, solver="MOSEK")
    with pytest.raises(TypeError, match="solver_options must be a dict"):
        soft_optimal_lp(mdp, 0.1, solver_options=[("max_iter", 3)])
    with pytest.raises(TypeError, match="mdp must be a TabularMDP"):
        soft_optimal_lp(np.ones((2, 2, 2)), 0.1)


def test_lp_solver_failure_names_the_status():
    mdp = _garnet(1, 6, 4, 3, 0.9)
    with pytest.raises(ConvexSolverError, match="status 'user_limit'"):
        soft_optimal_lp(mdp, 0.5, solver_options={"max_iter": 2})
    with pytest.raises(ConvexSolverError, match="status 'optimal_inaccurate'.*certified gap"):
        soft_optimal_lp(mdp, 0.5, solver="SCS", solver_options={"max_iters": 5})


# ======================================================================= min MSPBE
def _whitened_reference(blk):
    """``V^{-1/2} M`` and ``V^{-1/2} r_soft`` from a dense symmetric square root (band-major)."""
    lam, Q = np.linalg.eigh(blk.V)
    R = Q @ np.diag(lam**-0.5) @ Q.T
    return R @ blk.M, R @ blk.r_soft


def _mspbe_dense(blk, omega_sm):
    """The MSPBE of state-major ``omega`` (S, K) straight from the band-major blocks."""
    L = blk.n_low
    x = np.concatenate([omega_sm[:, :L].ravel(), omega_sm[:, L:].ravel()])
    e = blk.M @ x - blk.r_soft
    return float(e @ np.linalg.solve(blk.V, e))


@pytest.mark.parametrize("target", ["classic", "bandlimited"])
@pytest.mark.parametrize("density", ["on-policy", "behaviour"])
def test_min_mspbe_is_the_fixed_point_when_m_is_invertible(target, density):
    mdp = _garnet(5, 6, 8, 3, 0.9)
    basis = fs.FourierBasis(8, cutoff=1, max_frequency=3)
    rng = np.random.default_rng(0)
    pi = fs.boltzmann_policy(rng.standard_normal((6, 8)), 0.5)
    n = None
    if density == "behaviour":  # off-policy: a broader behaviour policy
        n = fs.behaviour_density(mdp, fs.mix_policy(pi, 0.5))
    fp = fs.solve_fixed_point(mdp, pi, basis, 0.3, target=target, density=n)
    res = min_mspbe(mdp, pi, basis, 0.3, target=target, density=n)
    assert isinstance(res, MSPBEResult) and res.status == "optimal"
    assert res.omega.shape == fp.omega.shape
    assert np.abs(res.omega - fp.omega).max() <= 1e-6 * (1 + np.abs(fp.omega).max())
    np.testing.assert_allclose(res.q, res.omega @ basis.matrix.T)
    assert 0 <= res.mspbe < 1e-14
    blk = fs.projected_blocks(mdp, pi, basis, 0.3, target=target, density=n)
    assert _mspbe_dense(blk, res.omega) < 1e-14


def _singular_case():
    """2 states, P = 1/2 everywhere, uniform policy, target 2 I at discount 1/2.

    ``M = Phi^T N (I - P_pi) Phi`` then annihilates the constant: singular.
    """
    A = 4
    R = np.random.default_rng(1).standard_normal((2, A))
    mdp = fs.TabularMDP(np.full((2, A, 2), 0.5), R, 0.5)
    basis = fs.FourierBasis(A, cutoff=1, max_frequency=2)
    return mdp, basis, fs.uniform_policy(2, A), 2 * np.eye(A)


def test_min_mspbe_on_a_singular_system():
    mdp, basis, pi, target = _singular_case()
    with pytest.raises(fs.SingularSystemError):
        fs.solve_fixed_point(mdp, pi, basis, 0.3, target=target)
    blk = fs.projected_blocks(mdp, pi, basis, 0.3, target=target)
    assert np.linalg.matrix_rank(blk.M) == blk.M.shape[0] - 1
    res = min_mspbe(mdp, pi, basis, 0.3, target=target)
    assert np.isfinite(res.omega).all() and res.status == "optimal"
    # least squares on V^{-1/2} M: same minimal MSPBE, normal equations satisfied
    Wr, cr = _whitened_reference(blk)
    z = np.linalg.lstsq(Wr, cr, rcond=None)[0]
    best = float(np.sum((Wr @ z - cr) ** 2))
    assert best > 1e-3  # no fixed point exists here
    assert res.mspbe >= 0
    assert abs(res.mspbe - best) <= 1e-8 * best
    assert abs(_mspbe_dense(blk, res.omega) - res.mspbe) <= 1e-10 * best
    L = blk.n_low
    x = np.concatenate([res.omega[:, :L].ravel(), res.omega[:, L:].ravel()])
    grad = blk.M.T @ np.linalg.solve(blk.V, blk.M @ x - blk.r_soft)
    assert np.linalg.norm(grad) <= 1e-8 * np.linalg.norm(blk.M.T @ np.linalg.solve(blk.V,
                                                                                    blk.r_soft))
    assert res.gradient_norm <= 1e-8


def test_min_mspbe_regularization_is_ridge():
    mdp, basis, pi, target = _singular_case()
    blk = fs.projected_blocks(mdp, pi, basis, 0.3, target=target)
    Wr, cr = _whitened_reference(blk)
    lam = 0.1
    z = np.linalg.solve(Wr.T @ Wr + lam * np.eye(Wr.shape[1]), Wr.T @ cr)
    res = min_mspbe(mdp, pi, basis, 0.3, target=target, regularization=lam)
    S, L = 2, basis.n_low
    ridge = np.hstack([z[: S * L].reshape(S, L), z[S * L :].reshape(S, basis.n_high)])
    assert np.abs(res.omega - ridge).max() < 1e-7
    assert res.regularization == lam and res.gradient_norm < 1e-8


def test_min_mspbe_filtered_target_matches_fixed_point():
    mdp = _garnet(6, 5, 6, 3, 0.9)
    basis = fs.FourierBasis(6, cutoff=1, max_frequency=2)
    pi = fs.boltzmann_policy(np.random.default_rng(2).standard_normal((5, 6)), 0.5)
    # circulant [1/4, 1/2, 1/4] smoothing along the periodic action axis (unit DC gain)
    H = 0.5 * np.eye(6) + 0.25 * (np.roll(np.eye(6), 1, axis=1) + np.roll(np.eye(6), -1, axis=1))
    fp = fs.solve_fixed_point(mdp, pi, basis, 0.2, target=H)
    res = min_mspbe(mdp, pi, basis, 0.2, target=H, solver="SCS")
    assert np.abs(res.omega - fp.omega).max() <= 1e-6 * (1 + np.abs(fp.omega).max())


def test_min_mspbe_rejects_bad_inputs():
    mdp = _garnet(0, 4, 6, 2, 0.9)
    basis = fs.FourierBasis(6, cutoff=1, max_frequency=2)
    pi = fs.uniform_policy(4, 6)
    with pytest.raises(ValueError, match="temperature must be finite and >= 0"):
        min_mspbe(mdp, pi, basis, -1.0)
    with pytest.raises(ValueError, match=r"policy must have shape \(4, 6\), got \(4, 5\)"):
        min_mspbe(mdp, fs.uniform_policy(4, 5), basis, 0.1)
    with pytest.raises(ValueError, match="basis has 8 actions but the MDP has 6"):
        min_mspbe(mdp, pi, fs.FourierBasis(8, 1, 2), 0.1)
    with pytest.raises(ValueError, match="regularization must be a finite number >= 0"):
        min_mspbe(mdp, pi, basis, 0.1, regularization=-1e-3)
    with pytest.raises(ValueError, match=r"density must have shape \(4, 6\)"):
        min_mspbe(mdp, pi, basis, 0.1, density=np.ones((4, 5)))
    with pytest.raises(ValueError, match="target"):
        min_mspbe(mdp, pi, basis, 0.1, target="lowpass")
    with pytest.raises(TypeError, match="basis must be a FourierBasis"):
        min_mspbe(mdp, pi, np.eye(6), 0.1)
    # a density on two actions cannot support 5 basis columns: V_s is singular
    n = np.zeros((4, 6))
    n[:, :2] = 0.125
    with pytest.raises(fs.SingularSystemError, match="singular at 4 state"):
        min_mspbe(mdp, pi, basis, 0.1, density=n)


def test_temperature_zero_with_tied_actions():
    # action-independent transitions and rewards: every action is optimal
    mdp = fs.garnet(5, 4, 2, rng=0, bandwidth=0, reward=np.repeat(np.arange(5.0)[:, None], 4, 1))
    lp = soft_optimal_lp(mdp, 0.0)
    vi = fs.soft_value_iteration(mdp, 0.0)
    ref = float(mdp.initial @ vi.v)
    assert abs(lp.value - ref) <= 1e-6 * abs(ref)
    np.testing.assert_allclose(lp.policy.sum(axis=1), 1.0)


def test_result_reprs_are_one_line():
    from conftest import assert_one_line_repr, random_mdp

    mdp = random_mdp(4, 6)
    lp = soft_optimal_lp(mdp, 0.5)
    assert_one_line_repr(lp, "n_states=4", "n_actions=6", "temperature=0.5", "value=",
                         "gap=", "reached=4", f"status={lp.status!r}", "solver='CLARABEL'")
    res = min_mspbe(mdp, fs.uniform_policy(4, 6), fs.FourierBasis(6, 1, 2), 0.5)
    assert_one_line_repr(res, "S=4", "K=5", "mspbe=", "gradient_norm=", "regularization=0")


def test_min_mspbe_on_a_product_grid_is_the_fixed_point():
    base = fs.garnet(4, 8, 2, rng=0)
    mdp = fs.TabularMDP(base.transitions, base.rewards, base.discount, action_shape=(2, 4))
    basis = fs.FourierBasis((2, 4), 1, (1, 1))
    pi = fs.uniform_policy(4, 8)
    res = min_mspbe(mdp, pi, basis, 0.5)
    fp = fs.solve_fixed_point(mdp, pi, basis, 0.5)
    assert res.mspbe < 1e-10 and np.abs(res.omega - fp.omega).max() < 1e-6
