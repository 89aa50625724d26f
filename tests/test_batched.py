"""The batched Gram-block algebra of ``fourier_sac._batched``: Gram blocks (dense and
tensor-product), Cholesky factors with pivots, and the full and low-band solves, on both
sides of the ``GRAM_STATE_MAJOR_MIN`` switch.

Tolerances are rounding bounds, not fits:

* a Gram entry is a sum of ``A`` terms ``n_s(a) phi_ac phi_ac'``; two summation orders
  differ by at most about ``A eps sum_a |terms|`` (the standard ``gamma_A`` bound), so
  ``GRAM_TOL = 4 A eps max_s sum_a n_s(a) max|phi|^2``;
* two backward-stable Cholesky factorisations of one block differ by about
  ``K eps cond(V)`` relative to ``|L|``, and two backward-stable solves by
  ``K eps cond(V)`` relative to ``|x|``; ``cond(V)`` is computed for every case (the
  random densities below keep it below ~1e3), and a factor 10 covers the constants.
"""

import numpy as np
import pytest

import fourier_sac as fs
from fourier_sac import _batched
from fourier_sac._batched import (
    _cholesky_loop,
    _is_state_major,
    cho_solve_t,
    cholesky_t,
    gram_blocks_t,
)
from fourier_sac._limits import GRAM_STATE_MAJOR_MIN

EPS = np.finfo(float).eps

#: product grids on both sides of the switch (K = GRAM_STATE_MAJOR_MIN = 64), every band,
#: both kinds, d = 2 and 3
ND_BASES = [
    ((16, 16), dict(cutoff=2, max_frequency=4)),                      # K = 81, the benchmark
    ((8, 8), dict(cutoff=1, max_frequency=3)),                        # K = 49
    ((8, 8), dict(cutoff=2, max_frequency=4, band="l1")),             # K = 39
    ((8, 8), dict(cutoff=2, max_frequency=4, band="l2")),             # K = 47
    ((12, 12), dict(cutoff=1, max_frequency=6, band="l2")),           # K = 111
    ((12, 12), dict(cutoff=2, max_frequency=6, band="l1")),           # K = 83
    ((8, 10), dict(cutoff=1, max_frequency=(4, 3), kind="dct")),      # K = 20
    ((5, 4, 3), dict(cutoff=1, max_frequency=(2, 2, 1))),             # K = 60
    ((6, 6, 6), dict(cutoff=1, max_frequency=2)),                     # K = 125
    ((6, 6, 6), dict(cutoff=1, max_frequency=3, band="l1")),          # K = 60
    ((8, 8, 8), dict(cutoff=2, max_frequency=4, band="l2")),          # K = 254
    ((6, 6, 6), dict(cutoff=1, max_frequency=2, kind="dct")),         # K = 27
    ((4, 4, 4), dict(cutoff=1, max_frequency=2, band="l2")),          # K = 30
]


def _density(S, A, seed=0):
    rng = np.random.default_rng(seed)
    n = rng.random((S, A)) + 0.05
    return n / n.sum(axis=1, keepdims=True)


def _dense_gram(n, phi):
    """The definition, ``V_s = phi^T diag(n_s) phi``, state-last."""
    return np.einsum("ak,sa,aj->kjs", phi, n, phi)


def _gram_tol(n, phi):
    return 4 * phi.shape[0] * EPS * n.sum(axis=1).max() * np.abs(phi).max() ** 2


def _conditions(V):
    lam = np.linalg.eigvalsh(np.moveaxis(V, -1, 0))
    return lam[:, -1] / lam[:, 0]


@pytest.mark.parametrize(("shape", "kw"), ND_BASES)
def test_tensor_factors_rebuild_the_basis_matrix(shape, kw):
    basis = fs.FourierBasis(shape, **kw)
    columns, index = basis.tensor_factors()
    assert index.shape == (basis.n_columns, len(shape))
    assert [c.shape[0] for c in columns] == list(shape)
    grids = np.indices(shape).reshape(len(shape), -1)  # row-major flattening
    rebuilt = np.ones_like(basis.matrix)
    for i, cols in enumerate(columns):
        rebuilt *= cols[grids[i]][:, index[:, i]]
    assert np.array_equal(rebuilt, basis.matrix)
    assert fs.FourierBasis(shape[0], 1, 2).tensor_factors() is None


@pytest.mark.parametrize(("shape", "kw"), ND_BASES)
def test_tensor_gram_equals_the_dense_formula(shape, kw):
    basis = fs.FourierBasis(shape, **kw)
    phi, K = basis.matrix, basis.n_columns
    n = _density(37, basis.n_actions, seed=K)
    ref = _dense_gram(n, phi)
    tol = _gram_tol(n, phi)
    V = gram_blocks_t(n, phi, basis.tensor_factors())
    assert V.shape == (K, K, 37)
    assert _is_state_major(V) == (K >= GRAM_STATE_MAJOR_MIN)
    assert np.abs(V - ref).max() <= tol
    assert np.array_equal(V, np.swapaxes(V, 0, 1))  # symmetric exactly
    # every band: the leading low block is the low basis' own Gram block
    L = basis.n_low
    assert np.abs(V[:L, :L] - _dense_gram(n, basis.low)).max() <= tol
    # the dense route at the same K (same layout rule) agrees too
    assert np.abs(gram_blocks_t(n, phi) - ref).max() <= tol


@pytest.mark.parametrize("K", [5, 17, 33, GRAM_STATE_MAJOR_MIN - 1])
def test_narrow_blocks_keep_the_state_last_layout(K):
    rng = np.random.default_rng(K)
    phi = np.linalg.qr(rng.standard_normal((2 * K, K)))[0]
    n = _density(50, 2 * K, seed=K)
    V = gram_blocks_t(n, phi)
    assert V.flags.c_contiguous  # (K, K, S) state-last, as before the switch
    L, piv = cholesky_t(V)
    assert L.flags.c_contiguous
    Lr, pr = _cholesky_loop(V)
    assert np.array_equal(L, Lr) and np.array_equal(piv, pr)  # the same loop


def _wide_problem(K, S, seed=0):
    rng = np.random.default_rng(seed)
    A = max(2 * K, 16)
    phi = np.linalg.qr(rng.standard_normal((A, K)))[0]
    n = _density(S, A, seed=seed)
    return n, phi


@pytest.mark.parametrize(("K", "S"), [(GRAM_STATE_MAJOR_MIN, 40), (81, 65), (97, 7), (81, 1)])
def test_state_major_factor_and_solves_equal_the_column_loops(K, S):
    n, phi = _wide_problem(K, S, seed=K + S)
    V = gram_blocks_t(n, phi)
    assert _is_state_major(V)
    Vl = np.ascontiguousarray(V)  # the same blocks, state-last
    cond = _conditions(Vl).max()
    tol = 10 * K * EPS * cond
    L, piv = cholesky_t(V)
    Lr, pr = _cholesky_loop(Vl)
    assert L.shape == (K, K, S) and piv.shape == (K, S)
    assert np.array_equal(np.triu(np.moveaxis(L, -1, 0), 1), np.zeros((S, K, K)))
    assert np.abs(L - Lr).max() <= tol * np.abs(Lr).max()
    assert np.abs(piv - pr).max() <= tol * pr.max()
    # a state-last input gives the same factor
    L2, piv2 = cholesky_t(Vl)
    assert np.array_equal(L2, L) and np.array_equal(piv2, piv)

    rng = np.random.default_rng(1)
    for k in (K, K // 3, 1):
        b = rng.standard_normal((k, S))
        x = cho_solve_t(L, b, None if k == K else k)
        xr = _batched.cho_solve_t(np.ascontiguousarray(Lr), b, k)  # the loop path
        assert x.shape == (k, S)
        assert np.abs(x - xr).max() <= tol * np.abs(xr).max()
        # and it solves the system
        Vk = np.moveaxis(Vl[:k, :k], -1, 0)
        assert np.abs(np.einsum("sij,js->is", Vk, x) - b).max() <= tol * np.abs(b).max()
        b3 = rng.standard_normal((k, S, 3))
        x3 = cho_solve_t(L, b3, k)
        x3r = _batched.cho_solve_t(np.ascontiguousarray(Lr), b3, k)
        assert x3.shape == (k, S, 3)
        assert np.abs(x3 - x3r).max() <= tol * np.abs(x3r).max()


def test_blocks_that_are_not_positive_definite_come_back_with_their_pivots():
    K, S = 81, 6
    n, phi = _wide_problem(K, S, seed=3)
    V = gram_blocks_t(n, phi)
    assert _is_state_major(V)
    # state 1 indefinite at column 40, state 4 negative at column 0, state 5 NaN
    V[40, 40, 1] = -1.0
    V[0, 0, 4] = -2.0
    V[7, 7, 5] = np.nan
    with np.errstate(all="raise"):  # nothing may warn or raise from numpy
        L, piv = cholesky_t(V)
    Lr, pr = _cholesky_loop(np.ascontiguousarray(V))
    ok = [0, 2, 3]
    assert (piv[:, ok] > 0).all()
    assert np.allclose(piv[:, ok], pr[:, ok], rtol=1e-12)
    for s, j in ((1, 40), (4, 0)):
        assert np.isfinite(piv[:j, s]).all() and (piv[:j, s] > 0).all()
        assert piv[j, s] <= 0 and piv[j, s] == pr[j, s]
        assert np.isnan(piv[j + 1:, s]).all() and np.isnan(L[:, j, s][j:]).all()
    assert not (piv[:, 5] > 0).all()
    assert np.array_equal(np.isnan(piv), np.isnan(pr))


def test_singular_gram_block_on_a_wide_product_basis_is_named():
    """K >= GRAM_STATE_MAJOR_MIN: the solver still names the singular state."""
    shape = (16, 16)
    mdp = fs.garnet(12, shape, 3, rng=0)
    basis = fs.FourierBasis(shape, cutoff=2, max_frequency=4)
    assert basis.n_columns >= GRAM_STATE_MAJOR_MIN
    density = _density(12, 256, seed=1)
    density[5, 40:] = 0.0  # 40 actions < 81 columns at state 5
    pi = fs.uniform_policy(12, 256)
    with pytest.raises(fs.SingularSystemError, match=r"singular at 1 state\(s\) \[5\]"):
        fs.solve_fixed_point(mdp, pi, basis, 0.3, density=density)


@pytest.mark.parametrize("target", ["classic", "bandlimited"])
@pytest.mark.parametrize(("shape", "kw"), [ND_BASES[0], ND_BASES[8], ND_BASES[3]])
def test_fixed_point_on_a_product_grid_equals_the_dense_route(monkeypatch, shape, kw, target):
    mdp = fs.garnet(30, shape, 4, discount=0.9, rng=2)
    basis = fs.FourierBasis(shape, **kw)
    pi = fs.boltzmann_policy(mdp.rewards, 0.5)
    fp = fs.solve_fixed_point(mdp, pi, basis, 0.3, target)
    # the route before the tensor Gram and the state-major switch: dense, state-last
    monkeypatch.setattr(fs.FourierBasis, "tensor_factors", lambda self: None)
    monkeypatch.setattr(_batched, "GRAM_STATE_MAJOR_MIN", 10**9)
    ref = fs.solve_fixed_point(mdp, pi, basis, 0.3, target)
    assert not _is_state_major(ref.system.gram_t)
    # Gram blocks to rounding; omega to K eps cond(V) cond(I - discount P_G) ~ K eps
    # cond(V) / (1 - discount), with margin 10
    assert np.abs(fp.system.gram_t - ref.system.gram_t).max() <= _gram_tol(fp.system.n,
                                                                          basis.matrix)
    tol = 10 * basis.n_columns * EPS * fp.condition_blocks / (1 - mdp.discount)
    assert np.abs(fp.omega - ref.omega).max() <= tol * np.abs(ref.omega).max()
    assert fp.condition_blocks == pytest.approx(ref.condition_blocks, rel=1e-6)
    low = fp.system.gram_low_solved
    assert np.abs(low - ref.system.gram_low_solved).max() <= tol * np.abs(low).max()


@pytest.mark.parametrize(("K", "S"), [(17, 30), (GRAM_STATE_MAJOR_MIN - 1, 5),
                                      (GRAM_STATE_MAJOR_MIN, 9), (81, 6)])
def test_in_place_factor_keeps_the_blocks_and_equals_the_separate_one(K, S):
    n, phi = _wide_problem(K, S, seed=K)
    V = gram_blocks_t(n, phi)
    if K >= GRAM_STATE_MAJOR_MIN:   # a non-positive-definite block takes the fallback
        V[K // 2, K // 2, 1] = -1.0
    diag = np.einsum("jjs->js", V).copy()
    L, piv = cholesky_t(V)
    Li, pivi = cholesky_t(V.copy(order="K"), overwrite=True)      # the same layout
    lower = np.tril(np.ones((K, K), bool))[:, :, None]
    # the same arithmetic on the same numbers: the same bits, NaN where a pivot failed
    assert np.array_equal(np.where(lower, Li, 0.0), L, equal_nan=True)
    assert np.array_equal(pivi, piv, equal_nan=True)
    assert np.array_equal(_batched.gram_from_factor(Li, diag), V)
    assert np.array_equal(_batched.gram_from_factor(Li, diag, 3), V[:3, :3])
    ok = np.isfinite(piv).all(axis=0)
    b = np.random.default_rng(0).standard_normal((K, S))
    assert np.array_equal(cho_solve_t(Li, b)[:, ok], cho_solve_t(L, b)[:, ok])


def test_in_place_factor_refuses_state_last_wide_blocks():
    n, phi = _wide_problem(GRAM_STATE_MAJOR_MIN, 3)
    V = np.ascontiguousarray(gram_blocks_t(n, phi))       # state-last copy
    with pytest.raises(ValueError, match="state-major"):
        cholesky_t(V, overwrite=True)


def test_projected_system_rebuilds_its_gram_blocks_from_the_factor():
    mdp = fs.garnet(12, 16, rng=4)
    basis = fs.FourierBasis(16, 2, 5)
    pi = fs.boltzmann_policy(mdp.rewards, 0.5)
    system = fs.projected_system(mdp, pi, basis, 0.3)
    V = gram_blocks_t(system.n, basis.matrix)
    L = basis.n_low
    assert np.array_equal(system.gram_t, V)
    assert np.array_equal(system.gram_lh, np.moveaxis(V[:L, L:], -1, 0))
    assert np.array_equal(system.gram_ll, np.moveaxis(V[:L, :L], -1, 0))


def test_a_nan_that_potrf_lets_through_is_refused_to_the_column_loop():
    # potrf accepts a NaN below the diagonal; the pivots then carry it and the block is
    # factorised again by the column loop (an integer index, even when potrf refused none)
    K, S = GRAM_STATE_MAJOR_MIN, 4
    A = np.random.default_rng(0).standard_normal((S, K, K + 3))
    blocks = np.einsum("sij,skj->sik", A, A)
    blocks[1, 10, 3] = np.nan
    L, piv = cholesky_t(np.moveaxis(blocks, 0, -1))
    assert np.isfinite(piv[:, [0, 2, 3]]).all() and not np.isfinite(piv[:, 1]).all()


def test_the_shared_gram_view_is_read_only():
    mdp = fs.garnet(5, 16, rng=0)
    system = fs.projected_system(mdp, fs.uniform_policy(5, 16), fs.FourierBasis(16, 2, 6), 0.3)
    with pytest.raises(ValueError, match="read-only"):
        system.gram_lh[0, 0, 0] = 1.0
