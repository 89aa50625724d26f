"""The one factorisation policy: LinearSystem against numpy's dense solve."""

import warnings

import numpy as np
import pytest
import scipy.sparse as sp

import fourier_sac as fs
from fourier_sac._limits import DENSE_FACTOR_MAX, DENSE_SOLVE_MAX, MANY_RHS
from fourier_sac._linalg import LinearSystem, solve_linear


def _chain_system(n, discount=0.9, seed=0, successors=4):
    """``I - discount P`` for a random sparse row-stochastic ``P`` (well conditioned:
    ``cond <= (1 + discount) / (1 - discount)`` in the infinity norm)."""
    rng = np.random.default_rng(seed)
    rows = np.repeat(np.arange(n), successors)
    cols = rng.integers(0, n, rows.size)
    P = sp.csr_matrix((rng.random(rows.size), (rows, cols)), shape=(n, n))
    P = sp.diags(1 / np.asarray(P.sum(axis=1)).ravel()) @ P
    return (sp.identity(n, format="csr") - discount * P).tocsr()


@pytest.mark.parametrize("n, expected", [(50, "dense"), (DENSE_SOLVE_MAX + 100, "krylov")])
def test_policy_by_size_and_both_sides(n, expected):
    A = _chain_system(n)
    system = LinearSystem(A, "test system")
    assert system.method == expected
    rng = np.random.default_rng(1)
    b = rng.standard_normal(n)
    Ad = A.toarray()
    np.testing.assert_allclose(system.solve(b), np.linalg.solve(Ad, b), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(system.solve(b, transpose=True), np.linalg.solve(Ad.T, b),
                               rtol=1e-8, atol=1e-10)
    assert system.info.residual < 1e-8


def test_many_right_hand_sides_factorise_once():
    n = DENSE_SOLVE_MAX + 100
    assert n <= DENSE_FACTOR_MAX
    A = _chain_system(n, seed=2)
    system = LinearSystem(A, "test system")
    B = np.random.default_rng(3).standard_normal((n, MANY_RHS + 1))
    X = system.solve(B)
    assert system.info.method == "dense" and system._factor is not None
    np.testing.assert_allclose(A @ X, B, atol=1e-10)
    factor = system._factor
    Y = system.solve(B[:, :2], transpose=True)    # the factorisation is reused, either side
    assert system._factor is factor
    np.testing.assert_allclose(A.T @ Y, B[:, :2], atol=1e-10)


def test_many_columns_by_krylov_above_the_dense_factor_limit():
    """Above DENSE_FACTOR_MAX, fewer than n / SPARSE_FACTOR_RHS_FRACTION columns go to
    BiCGSTAB one column at a time, with and without a warm start: residuals at the
    solver's tolerance, the sparse LU's answer."""
    n = DENSE_FACTOR_MAX + 500
    A = _chain_system(n, seed=6)
    rng = np.random.default_rng(7)
    B = rng.standard_normal((n, 2 * MANY_RHS + 3))
    B[:, 0] = 0.0                                     # a zero column stays zero
    B[:, 1] = 0.0
    B[5, 1] = 1.0                                     # a unit vector (a column of A^-1)
    system = LinearSystem(A, "test system")
    X = system.solve(B)
    assert system._factor is None and system.info.method == "bicgstab"
    assert system.info.residual < 1e-10
    reference = sp.linalg.splu(sp.csc_matrix(A)).solve(B)
    np.testing.assert_allclose(X, reference, rtol=0, atol=1e-10)
    assert not X[:, 0].any()
    warm = system.solve(B, x0=reference + 1e-6 * rng.standard_normal(B.shape))
    np.testing.assert_allclose(warm, reference, rtol=0, atol=1e-10)
    Y = system.solve(B[:, :MANY_RHS + 1], transpose=True)
    np.testing.assert_allclose(A.T @ Y, B[:, :MANY_RHS + 1], rtol=0, atol=1e-9)


def test_threads_factorise_a_shared_system_once():
    from concurrent.futures import ThreadPoolExecutor

    n = DENSE_SOLVE_MAX + 100
    A = _chain_system(n, seed=8)
    system = LinearSystem(A, "test system")
    B = np.random.default_rng(9).standard_normal((n, MANY_RHS + 1))
    factors = []

    def solve(_):
        X = system.solve(B)
        factors.append(system._factor)
        return X

    with ThreadPoolExecutor(4) as pool:
        results = list(pool.map(solve, range(8)))
    assert all(f is factors[0] for f in factors)
    for X in results:
        np.testing.assert_array_equal(X, results[0])
    np.testing.assert_allclose(A @ results[0], B, atol=1e-10)


def test_dense_input_is_factorised_once_with_a_condition_estimate():
    A = _chain_system(30).toarray()
    system = LinearSystem(A)
    system.solve(np.ones(30))
    factor = system._factor
    system.solve(np.ones(30), transpose=True)
    assert system._factor is factor
    cond = np.linalg.cond(A, 1)
    # gecon estimates the 1-norm condition within a small factor
    assert cond / 10 <= 1 / system.rcond <= cond * 1.0001


def test_singular_and_ill_conditioned_systems_are_reported():
    A = np.eye(4)
    A[3, 3] = 0.0
    with pytest.raises(fs.SingularSystemError, match="test system is singular"):
        LinearSystem(A, "test system").solve(np.ones(4))
    B = np.diag([1.0, 1.0, 1e-11])
    with pytest.warns(fs.IllConditionedWarning, match="ill-conditioned"):
        LinearSystem(B, "B").solve(np.ones(3))
    # a singular large sparse system: Krylov fails, the sparse LU says singular
    n = DENSE_SOLVE_MAX + 10
    S = sp.identity(n, format="lil")
    S[5, 5] = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(fs.SingularSystemError, match="singular"):
            LinearSystem(S.tocsr(), "big").solve(np.ones(n))


def test_methods_are_validated_and_agree():
    A = _chain_system(40, seed=4)
    b = np.arange(40.0)
    ref = np.linalg.solve(A.toarray(), b)
    for method in ("dense", "krylov", "gmres", "splu"):
        x, info = solve_linear(A, b, method=method)
        np.testing.assert_allclose(x, ref, rtol=1e-8, atol=1e-10)
        assert info.method in {"dense": ("dense",), "krylov": ("bicgstab", "gmres"),
                               "gmres": ("gmres",), "splu": ("splu",)}[method]
    with pytest.raises(fs.ValidationError, match="method must be one of"):
        LinearSystem(A, method="cholesky")


def test_a_call_may_relax_the_krylov_target_within_the_acceptance():
    """rtol per call: a looser Krylov target takes fewer iterations and its residual meets
    it (one and many columns, either side); a target the 1e-8 acceptance could not pass
    is refused by name."""
    from fourier_sac._linalg import MAX_CALL_RTOL

    n = DENSE_SOLVE_MAX + 300
    A = _chain_system(n, discount=0.99, seed=4)
    system = LinearSystem(A, "test system")
    b = np.random.default_rng(5).standard_normal(n)
    system.solve(b)
    strict = system.info.iterations
    for transpose in (False, True):
        x = system.solve(b, transpose=transpose, rtol=MAX_CALL_RTOL)
        M = A.T if transpose else A
        assert np.linalg.norm(M @ x - b) <= 2 * MAX_CALL_RTOL * np.linalg.norm(b)
        assert system.info.method == "bicgstab"
    system.solve(b, rtol=MAX_CALL_RTOL)
    assert system.info.iterations < strict
    B = np.random.default_rng(6).standard_normal((n, 3))
    X = system.solve(B, rtol=MAX_CALL_RTOL)
    assert np.linalg.norm(A @ X - B, axis=0).max() <= 2 * MAX_CALL_RTOL * np.linalg.norm(
        B, axis=0).max()
    for bad in (1e-6, 0.0, -1e-10, float("nan"), True, np.array([1e-10])):
        with pytest.raises(fs.ValidationError, match="rtol must be a number in"):
            system.solve(b, rtol=bad)


@pytest.mark.parametrize("transpose", [False, True])
def test_one_column_krylov_solves_sparse_right_hand_sides_by_bicgstab(transpose):
    """The one-column BiCGSTAB's random shadow residual: a unit vector (what onenormest
    applies) and a vector with a few entries are solved by BiCGSTAB itself, to the
    solver's tolerance, as the sparse LU solves them (r_hat = r_0 breaks down there);
    a warm start from near the answer takes fewer iterations."""
    n = DENSE_SOLVE_MAX + 200
    A = _chain_system(n, discount=0.95, seed=8)
    system = LinearSystem(A, "test system")
    assert system.method == "krylov"
    lu = sp.linalg.splu(sp.csc_matrix(A))
    rng = np.random.default_rng(9)
    few = np.zeros(n)
    few[rng.choice(n, 3, replace=False)] = rng.standard_normal(3)
    unit = np.zeros(n)
    unit[7] = 1.0
    for b in (unit, few, rng.standard_normal(n)):
        x = system.solve(b, transpose=transpose)
        assert system.info.method == "bicgstab" and system.info.residual < 1e-10
        np.testing.assert_allclose(x, lu.solve(b, trans="T" if transpose else "N"),
                                   rtol=0, atol=1e-10 * np.abs(x).max())
        cold = system.info.iterations
        system.solve(b, transpose=transpose, x0=x + 1e-8 * rng.standard_normal(n))
        assert system.info.iterations < cold
    assert not system.solve(np.zeros(n), transpose=transpose).any()
    assert system.info.iterations == 0


def test_one_column_bicgstab_failing_goes_to_the_fallback(monkeypatch):
    """A system BiCGSTAB cannot solve still gets its answer: for a skew-symmetric A
    (2 x 2 rotations), ``A s`` is orthogonal to ``s``, so the minimal-residual step
    ``omega = t.s / t.t`` vanishes: BiCGSTAB stops at once on that stagnation, and the
    true residual sends the solve to GMRES, one BiCGSTAB run per column (not a second,
    bound to fail the same way); ``method="gmres"`` runs none."""
    from fourier_sac import _linalg

    n = DENSE_SOLVE_MAX + 10
    rows = np.arange(n)
    swap = rows.reshape(-1, 2)[:, ::-1].ravel()
    A = sp.csr_matrix((np.where(rows % 2 == 0, 1.0, -1.0), (rows, swap)), shape=(n, n))
    b = np.random.default_rng(10).standard_normal(n)
    x, iterations = _linalg._bicgstab(A, b, None, 1e-12, 50)
    assert iterations <= 2
    assert np.all(np.isfinite(x)) and np.linalg.norm(A @ x - b) > 1e-3 * np.linalg.norm(b)
    runs = []
    one = _linalg._bicgstab
    monkeypatch.setattr(_linalg, "_bicgstab", lambda *a: runs.append(1) or one(*a))
    system = LinearSystem(A, "rotations")
    y = system.solve(b)
    assert system.info.method == "gmres" and len(runs) == 1
    np.testing.assert_allclose(A @ y, b, rtol=0, atol=1e-10 * np.abs(b).max())
    B = np.stack([b, -2 * b], axis=1)
    Y = system.solve(B)
    assert system.info.method == "gmres" and len(runs) == 3
    np.testing.assert_allclose(A @ Y, B, rtol=0, atol=1e-10 * np.abs(B).max())
    chain = _chain_system(n, seed=12)
    LinearSystem(chain, "chain", method="gmres").solve(np.ones((n, 2)))
    assert len(runs) == 3


def test_krylov_solves_are_scale_invariant_and_take_any_x0_shape():
    """The BiCGSTAB route solves for b / |b|: right-hand sides near the float range's ends
    (whose squared norms under- or overflow) are solved by BiCGSTAB itself, to the same
    relative residual; x0 of shape (n, 1) for a vector b is taken, a zero b gives exact
    zeros whatever x0, and an x0 of another size is refused by name."""
    n = DENSE_SOLVE_MAX + 100
    A = _chain_system(n, seed=13)
    system = LinearSystem(A, "test system")
    b = np.random.default_rng(14).standard_normal(n)
    x = system.solve(b)
    for scale in (1e-200, 1e200):
        y = system.solve(scale * b)
        assert system.info.method == "bicgstab" and system.info.residual < 1e-10
        np.testing.assert_allclose(y / scale, x, rtol=1e-9, atol=1e-12)
    warm = system.solve(b, x0=x[:, None] + 1e-6)
    np.testing.assert_allclose(warm, x, rtol=0, atol=1e-9)
    zero = system.solve(np.zeros(n), x0=x)
    assert not zero.any()
    with pytest.raises(fs.ValidationError, match=r"x0 must have the right-hand side's shape"):
        system.solve(b, x0=np.zeros(n + 1))


def _stochastic(n, rng, per_row=5):
    """A random sparse stochastic matrix, ``per_row`` entries a row."""
    rows = np.repeat(np.arange(n), per_row)
    cols = rng.integers(0, n, n * per_row)
    P = sp.csr_matrix((rng.random(n * per_row), (rows, cols)), shape=(n, n))
    return sp.diags(1.0 / np.asarray(P.sum(axis=1)).ravel()) @ P


@pytest.mark.parametrize("transpose", [False, True])
def test_a_deflated_solve_is_the_solve_in_fewer_iterations(transpose):
    """With the eigenvalue 1 - discount of I - discount P and its vectors (1 and the
    stationary law), Krylov solves give the undeflated answers to the tolerance, in fewer
    iterations; vectors that are only roughly right still give exact answers, as do a
    right-hand side along the eigenvector, a warm start and many columns."""
    from fourier_sac._linalg import Deflation

    rng = np.random.default_rng(3)
    n, discount = 3000, 0.99
    P = _stochastic(n, rng)
    A = (sp.identity(n, format="csr") - discount * P).tocsr()
    d = np.abs(sp.linalg.eigs(P.T, k=1, which="LM")[1][:, 0].real)
    d /= d.sum()
    plain = LinearSystem(A, "plain", method="krylov")
    deflated = LinearSystem(A, "deflated", method="krylov",
                            deflation=Deflation(np.ones(n), d, 1.0 - discount))
    rough = LinearSystem(A, "rough", method="krylov", deflation=Deflation(
        np.ones(n), d * (1 + 0.1 * rng.random(n)), 1.0 - discount))
    Aside = A.T if transpose else A
    b = rng.random(n)
    x = plain.solve(b, transpose=transpose)
    it_plain = plain.info.iterations
    for system in (deflated, rough):
        y = system.solve(b, transpose=transpose)
        assert np.linalg.norm(Aside @ y - b) <= 1e-11 * np.linalg.norm(b)
        np.testing.assert_allclose(y, x, rtol=1e-9)
    assert deflated.info.iterations < it_plain
    along = d if transpose else np.ones(n)          # the eigenvector itself: no iterations
    z = deflated.solve(Aside @ along, transpose=transpose)
    np.testing.assert_allclose(z, along, rtol=1e-10)
    warm = deflated.solve(b, transpose=transpose, x0=x)
    np.testing.assert_allclose(warm, x, rtol=1e-9)
    B = rng.random((n, 3))
    X = deflated.solve(B, transpose=transpose)
    assert np.linalg.norm(Aside @ X - B, axis=0).max() <= 1e-11 * np.linalg.norm(B, axis=0).min()


def test_projected_systems_deflate_the_on_policy_chain_only():
    """The classic target's system and the low system of the classic and band-limited
    targets on-policy deflate P_pi's eigenvalue (vectors 1 and d); the band-limited full
    chain, the sinc target's low chain and a replay density do not; the answers are the
    undeflated ones."""
    from fourier_sac._linalg import Deflation

    mdp = fs.garnet(700, 16, 4, rng=2, sparse=True, discount=0.95)
    basis = fs.FourierBasis(16, 2, 6)
    pi = fs.boltzmann_policy(mdp.rewards, 0.5)
    classic = fs.projected_system(mdp, pi, basis, 0.5, "classic", method="krylov")
    band = fs.projected_system(mdp, pi, basis, 0.5, "bandlimited", like=classic,
                               method="krylov")
    sinc = fs.projected_system(mdp, pi, basis, 0.5, "sinc:2", like=classic, method="krylov")
    replay = fs.projected_system(mdp, pi, basis, 0.5, "classic", "replay", method="krylov")
    assert isinstance(classic.solver.deflation, Deflation)
    assert isinstance(band.solver_low.deflation, Deflation)
    assert band.solver.deflation is None and sinc.solver_low.deflation is None
    assert replay.solver.deflation is None and replay.solver_low.deflation is None
    dfl = classic.solver.deflation
    P = classic.chain
    np.testing.assert_allclose(P @ dfl.right, dfl.right, rtol=1e-10)
    np.testing.assert_allclose(P.T @ dfl.left, dfl.left, rtol=1e-8, atol=1e-14)
    A = classic.system_matrix()
    b = np.random.default_rng(0).random(700)
    want = LinearSystem(A, "plain", method="krylov").solve(b)
    np.testing.assert_allclose(classic.solver.solve(b), want, rtol=1e-9)


def test_deflation_checks_its_inputs_and_keeps_copies():
    """A Deflation refuses a zero, infinite or non-number eigenvalue and vectors that are
    not finite, 1-D or of one length, naming the argument; it keeps read-only copies; a
    system refuses vectors of another size at its first deflated solve."""
    from fourier_sac._linalg import Deflation

    ones = np.ones(4)
    for value in (0.0, np.inf, np.nan, True, "1"):
        with pytest.raises(fs.ValidationError, match="value must be"):
            Deflation(ones, ones, value)
    with pytest.raises(fs.ValidationError, match="right must be a 1-D"):
        Deflation(np.ones((2, 2)), ones, 0.5)
    with pytest.raises(fs.ValidationError, match="left must be a 1-D"):
        Deflation(ones, np.array([1.0, np.nan, 1.0, 1.0]), 0.5)
    with pytest.raises(fs.ValidationError, match="same length"):
        Deflation(ones, np.ones(3), 0.5)
    right = ones.copy()
    dfl = Deflation(right, ones / 4, 0.5)
    right[0] = 7.0
    assert dfl.right[0] == 1.0 and not dfl.right.flags.writeable
    A = (sp.identity(700, format="csr") - 0.5 * sp.eye(700, k=1, format="csr")).tocsr()
    with pytest.raises(fs.ValidationError, match="4 entries for a system of 700"):
        LinearSystem(A, "A", method="krylov", deflation=dfl).solve(np.ones(700))


def test_a_deflated_system_takes_zero_and_refuses_nan_right_hand_sides():
    """With a deflation, a zero right-hand side gives zeros and a NaN one the same named
    error as without."""
    from fourier_sac._linalg import Deflation

    rng = np.random.default_rng(4)
    n = 800
    A = (sp.identity(n, format="csr") - 0.9 * _stochastic(n, rng)).tocsr()
    dfl = Deflation(np.ones(n), np.full(n, 1.0 / n), 0.1)
    system = LinearSystem(A, "I - 0.9 P", method="krylov", deflation=dfl)
    assert not system.solve(np.zeros(n)).any()
    b = np.ones(n)
    b[3] = np.nan
    with pytest.raises(fs.SingularSystemError) as plain:
        LinearSystem(A, "I - 0.9 P", method="krylov").solve(b)
    with pytest.raises(fs.SingularSystemError) as deflated:
        system.solve(b)
    assert str(deflated.value) == str(plain.value)


def test_the_deflated_low_system_solves_both_sides_as_the_undeflated_one():
    """The on-policy low system's deflated solves, both sides, are the undeflated ones to
    the tolerance; a policy whose rows sum to 1 only within 1e-9 is not deflated."""
    mdp = fs.garnet(700, 16, 4, rng=6, sparse=True, discount=0.99)
    basis = fs.FourierBasis(16, 2, 6)
    pi = fs.boltzmann_policy(mdp.rewards, 0.5)
    band = fs.projected_system(mdp, pi, basis, 0.5, "bandlimited", method="krylov")
    assert band.solver_low.deflation is not None
    plain = LinearSystem(band.system_matrix(low=True), "plain", method="krylov")
    b = np.random.default_rng(1).standard_normal(700)
    for transpose in (False, True):
        np.testing.assert_allclose(band.solver_low.solve(b, transpose=transpose),
                                   plain.solve(b, transpose=transpose), rtol=1e-8,
                                   atol=1e-10 * np.abs(plain.solve(b)).max())
    off = pi * (1 + 1e-9)
    assert fs.projected_system(mdp, off, basis, 0.5, "classic",
                               method="krylov").solver.deflation is None
