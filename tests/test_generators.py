"""Tests of the MDP and reward generators in :mod:`fourier_sac.generators`."""

from __future__ import annotations

import time
import tracemalloc

import numpy as np
import pytest
import scipy.fft
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import connected_components

from fourier_sac.basis import FourierBasis
from fourier_sac.generators import (
    DENSE_MAX_BYTES,
    REWARD_KINDS,
    _want_sparse,
    chain_world,
    garnet,
    inverted_pendulum,
    point_mass,
    reward_shape,
)
from fourier_sac.mdp import action_grid

FAST = settings(max_examples=25, deadline=None)
seeds = st.integers(0, 2**32 - 1)
grids = st.sampled_from(["periodic", "interval"])


# ------------------------------------------------------------------------ helpers
def dense(mdp) -> np.ndarray:
    P = mdp.transitions
    if sp.issparse(P):
        P = P.toarray().reshape(mdp.n_states, mdp.n_actions, mdp.n_states)
    return np.asarray(P)


def n_strict_maxima(r: np.ndarray, grid: str) -> np.ndarray:
    """Strict local maxima per row; on an interval an end point needs its one neighbour."""
    if grid == "periodic":
        left, right = np.roll(r, 1, axis=1), np.roll(r, -1, axis=1)
    else:
        pad = np.full((r.shape[0], 1), -np.inf)
        left = np.concatenate([pad, r[:, :-1]], axis=1)
        right = np.concatenate([r[:, 1:], pad], axis=1)
    return ((r > left) & (r > right)).sum(axis=1)


def spectrum(r: np.ndarray, grid: str) -> np.ndarray:
    """Energy per frequency along the last axis, in the grid's own orthogonal transform."""
    if grid == "periodic":
        return np.abs(np.fft.rfft(r, axis=-1)) ** 2
    return scipy.fft.dct(r, type=2, axis=-1, norm="ortho") ** 2


def high_fraction(r: np.ndarray, grid: str, band: int) -> float:
    e = spectrum(r, grid)
    return float(e[..., band + 1:].sum() / e.sum())


def action_tv(mdp) -> float:
    """Mean total variation of p(. | s, a) between neighbouring actions."""
    P = dense(mdp)
    return float(0.5 * np.abs(np.diff(P, axis=1)).sum(axis=2).mean())


def union_graph(mdp):
    """Adjacency of s -> s' whenever some action reaches s' with positive probability."""
    flat = sp.csr_matrix(mdp.flat_transitions)
    rows = np.repeat(np.arange(mdp.n_states), mdp.n_actions)
    agg = sp.csr_matrix((np.ones(mdp.n_states * mdp.n_actions), (np.arange(rows.size), rows)))
    return (agg.T @ (flat > 0).astype(float)).tocsr()


def check_stochastic(mdp) -> None:
    P = dense(mdp)
    assert (P >= 0).all()
    np.testing.assert_allclose(P.sum(axis=2), 1.0, atol=1e-12)


# ----------------------------------------------------------------- reward_shape
@FAST
@given(kind=st.sampled_from(REWARD_KINDS), S=st.integers(1, 6), A=st.integers(12, 40),
       grid=grids, seed=seeds)
def test_reward_shape_range_and_reproducibility(kind, S, A, grid, seed):
    r = reward_shape(kind, S, A, grid=grid, n_peaks=2, rng=seed)
    assert r.shape == (S, A)
    assert np.abs(r).max() == pytest.approx(1.0)
    np.testing.assert_array_equal(r, reward_shape(kind, S, A, grid=grid, n_peaks=2, rng=seed))
    other = reward_shape(kind, S, A, grid=grid, n_peaks=2, rng=seed + 1)
    assert not np.allclose(r, other)


@FAST
@given(S=st.integers(1, 5), A=st.integers(2, 48), band=st.integers(0, 6), grid=grids,
       seed=seeds)
def test_smooth_reward_has_no_energy_above_bandwidth(S, A, band, grid, seed):
    r = reward_shape("smooth", S, A, grid=grid, bandwidth=band, rng=seed)
    e = spectrum(r, grid)
    assert e[:, band + 1:].sum() <= 1e-20 * e.sum() + 1e-24
    # Agrees with the package's own basis: the high band of FourierBasis is empty.
    kind = FourierBasis.kind_for(grid)
    top = FourierBasis.top_frequency(A, kind)
    if band < top:
        basis = FourierBasis(A, cutoff=band, max_frequency=top, kind=kind)
        low, high = basis.band_energy(r)
        assert (high <= 1e-20 * low).all()


def test_rough_reward_is_white_and_smooth_noise_interpolates():
    A, band = 64, 2
    rough = reward_shape("rough", 200, A, bandwidth=band, rng=1)
    # White noise spreads its energy evenly: about 1 - 3/33 above frequency 2.
    assert high_fraction(rough, "periodic", band) > 0.8
    smooth = reward_shape("smooth", 200, A, bandwidth=band, rng=1)
    np.testing.assert_array_equal(
        reward_shape("smooth+noise", 200, A, bandwidth=band, noise=0.0, rng=1), smooth)
    fractions = [high_fraction(reward_shape("smooth+noise", 200, A, bandwidth=band,
                                            noise=noise, rng=1), "periodic", band)
                 for noise in (0.05, 0.2, 1.0)]
    assert 0 < fractions[0] < fractions[1] < fractions[2]
    assert fractions[0] < 0.05


@FAST
@given(n_peaks=st.integers(1, 5), extra=st.integers(0, 40), grid=grids, seed=seeds)
def test_multipeak_has_n_peaks_maxima_and_negative_valleys(n_peaks, extra, grid, seed):
    A = 3 * n_peaks + extra
    width = min(0.05, (A // n_peaks - (A // n_peaks) // 2) * (2.0 / A) / 4.0)
    r = reward_shape("multipeak", 8, A, grid=grid, n_peaks=n_peaks, peak_width=width,
                     rng=seed)
    np.testing.assert_array_equal(n_strict_maxima(r, grid), n_peaks)
    # Every maximum is a positive peak; the valleys between them are negative.
    is_max = n_strict_maxima_mask(r, grid)
    assert (r[is_max] > 0).all()
    assert (r.min(axis=1) < 0).all()


def n_strict_maxima_mask(r, grid):
    if grid == "periodic":
        return (r > np.roll(r, 1, axis=1)) & (r > np.roll(r, -1, axis=1))
    pad = np.full((r.shape[0], 1), -np.inf)
    return (r > np.concatenate([pad, r[:, :-1]], 1)) & (r > np.concatenate([r[:, 1:], pad], 1))


def test_multipeak_peaks_are_narrow_on_a_fine_grid():
    A, width = 400, 0.02
    r = reward_shape("multipeak", 4, A, n_peaks=3, peak_width=width, rng=5)
    x = action_grid(A, "periodic")
    # Points farther than 5 widths from every maximum sit at the valley level.
    for row in r:
        peaks = x[n_strict_maxima_mask(row[None], "periodic")[0]]
        d = np.abs((x[:, None] - peaks[None, :] + 1.0) % 2.0 - 1.0).min(axis=1)
        far = row[d > 5 * width]
        assert far.size > 0.5 * A
        np.testing.assert_allclose(far, far.min(), atol=1e-4)
        assert far.max() < 0


@pytest.mark.parametrize("call, match", [
    (lambda: reward_shape("bumpy", 2, 8), r"kind must be one of .*'bumpy'"),
    (lambda: reward_shape("smooth", 0, 8), r"n_states must be >= 1, got 0"),
    (lambda: reward_shape("smooth", 2, 8, grid="torus"), r"grid must be one of .*'torus'"),
    (lambda: reward_shape("smooth+noise", 2, 8, noise=-0.1), r"noise must be >= 0.0, got -0.1"),
    (lambda: reward_shape("smooth", 2, 8, bandwidth=-1), r"bandwidth must be >= 0, got -1"),
    (lambda: reward_shape("multipeak", 2, 8, n_peaks=3), r"n_peaks must be <= .* got 3"),
    (lambda: reward_shape("multipeak", 2, 30, peak_width=0.5), r"peak_width must be <= .*0\.5"),
    (lambda: reward_shape("multipeak", 2, 30, peak_width=0.0), r"peak_width must be > 0"),
])
def test_reward_shape_rejects_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_reward_shape_type_errors_name_the_argument():
    with pytest.raises(TypeError, match="n_actions must be an integer"):
        reward_shape("smooth", 2, 8.0)
    with pytest.raises(TypeError, match="rng must be"):
        reward_shape("smooth", 2, 8, rng="seed")


# ------------------------------------------------------------------------ garnet
@FAST
@given(S=st.integers(1, 30), A=st.integers(1, 12), k=st.integers(1, 6),
       band=st.one_of(st.none(), st.integers(0, 4)), grid=grids, irreducible=st.booleans(),
       seed=seeds)
def test_garnet_rows_are_stochastic_on_shared_distinct_successors(S, A, k, band, grid,
                                                                 irreducible, seed):
    k = min(k, S)
    mdp = garnet(S, A, k, bandwidth=band, grid=grid, irreducible=irreducible, rng=seed)
    check_stochastic(mdp)
    support = dense(mdp) > 0
    # Exactly k successors per state, the same ones for every action.
    assert (support.sum(axis=2) == k).all()
    assert (support == support[:, :1, :]).all()


@FAST
@given(S=st.integers(2, 60), A=st.integers(1, 8), k=st.integers(1, 5),
       band=st.one_of(st.none(), st.integers(0, 3)), sparse=st.booleans(), seed=seeds)
def test_garnet_irreducible_is_strongly_connected(S, A, k, band, sparse, seed):
    k = min(k, S)
    mdp = garnet(S, A, k, bandwidth=band, sparse=sparse, rng=seed)
    n, _ = connected_components(union_graph(mdp), directed=True, connection="strong")
    assert n == 1
    # Stronger than the union graph: every single action keeps the cycle s -> s + 1 open.
    P = dense(mdp)
    nxt = P[np.arange(S), :, (np.arange(S) + 1) % S]
    assert nxt.min() >= 0.5 / k - 1e-12


def test_garnet_without_irreducibility_can_split():
    # A random map s -> succ(s) on 50 states is a single cycle with negligible probability.
    mdp = garnet(50, 3, 1, irreducible=False, rng=0)
    n, _ = connected_components(union_graph(mdp), directed=True, connection="strong")
    assert n > 1


def test_garnet_reproducible_and_seed_dependent():
    a, b = garnet(20, 6, 3, rng=7), garnet(20, 6, 3, rng=7)
    np.testing.assert_array_equal(a.transitions, b.transitions)
    np.testing.assert_array_equal(a.rewards, b.rewards)
    c = garnet(20, 6, 3, rng=8)
    assert not np.allclose(a.transitions, c.transitions)
    assert not np.allclose(a.rewards, c.rewards)
    # A Generator is consumed: two draws from one generator differ.
    g = np.random.default_rng(7)
    np.testing.assert_array_equal(garnet(20, 6, 3, rng=g).transitions, a.transitions)
    assert not np.allclose(garnet(20, 6, 3, rng=g).transitions, a.transitions)


@FAST
@given(band=st.integers(0, 5), grid=grids, seed=seeds)
def test_garnet_log_odds_are_band_limited(band, grid, seed):
    # Softmax is not band-limited, but its log-odds are the logit differences, which are.
    S, A, k = 6, 32, 4
    mdp = garnet(S, A, k, bandwidth=band, grid=grid, irreducible=False, rng=seed)
    P = dense(mdp)
    succ = np.sort(np.argsort(-P[:, 0, :], axis=1)[:, :k], axis=1)
    logp = np.log(np.take_along_axis(P, succ[:, None, :], axis=2))  # (S, A, k)
    log_odds = np.moveaxis(logp[:, :, 1:] - logp[:, :, :1], 1, 2)  # (S, k-1, A)
    e = spectrum(log_odds, grid)
    assert e[..., band + 1:].sum() <= 1e-18 * e.sum() + 1e-20
    if band == 0:
        np.testing.assert_allclose(P, P[:, :1, :].repeat(A, axis=1), atol=1e-14)


def test_garnet_bandwidth_controls_action_variation():
    tv = {band: action_tv(garnet(200, 64, 5, bandwidth=band, rng=3))
          for band in (0, 1, 3, 8, None)}
    assert tv[0] < 1e-14
    assert 0 < tv[1] < tv[3] < tv[8] < tv[None]
    assert tv[1] < 0.1 * tv[None]


def test_garnet_dense_sparse_switch():
    small = garnet(30, 4, 3, rng=2)
    assert not small.is_sparse and small.transitions.shape == (30, 4, 30)
    forced = garnet(30, 4, 3, sparse=True, rng=2)
    assert forced.is_sparse and forced.transitions.shape == (120, 30)
    np.testing.assert_array_equal(dense(forced), small.transitions)
    np.testing.assert_array_equal(forced.rewards, small.rewards)
    # The automatic threshold is the byte size of a dense float64 (S, A, S) array.
    assert not _want_sparse(1800, 10, None)  # 259.2 MB <= 256 MiB
    assert _want_sparse(1900, 10, None)  # 288.8 MB > 256 MiB
    assert 8 * 1800**2 * 10 <= DENSE_MAX_BYTES < 8 * 1900**2 * 10
    assert _want_sparse(2, 2, True) and not _want_sparse(10**6, 10, False)
    auto = garnet(2000, 10, 3, rng=0)
    assert auto.is_sparse and auto.nnz == 2000 * 10 * 3


def test_garnet_large_sparse_builds_fast_without_dense_memory():
    S, A, k = 10_000, 128, 5
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        mdp = garnet(S, A, k, rng=0)
        elapsed = time.perf_counter() - t0
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert mdp.is_sparse and mdp.nnz == S * A * k
    sums = np.asarray(mdp.flat_transitions.sum(axis=1)).ravel()
    np.testing.assert_allclose(sums, 1.0, atol=1e-12)
    # The dense array would be 8 * S * A * S = 102 GB; the build stays far below 1 GB.
    assert peak < 1e9
    assert elapsed < 20.0


def test_garnet_reward_options():
    mdp = garnet(10, 16, 3, reward="multipeak", n_peaks=2, rng=4)
    np.testing.assert_array_equal(n_strict_maxima(mdp.rewards, "periodic"), 2)
    r = np.arange(40.0).reshape(10, 4)
    np.testing.assert_array_equal(garnet(10, 4, 3, reward=r, rng=0).rewards, r)
    with pytest.raises(ValueError, match=r"reward must have shape \(10, 4\)"):
        garnet(10, 4, 3, reward=np.zeros((4, 10)), rng=0)
    with pytest.raises(TypeError, match="only apply when reward names"):
        garnet(10, 4, 3, reward=r, noise=0.3)


@pytest.mark.parametrize("kwargs, match", [
    (dict(n_successors=11), r"n_successors must be <= 10, got 11"),
    (dict(n_successors=0), r"n_successors must be >= 1, got 0"),
    (dict(bandwidth=-2), r"bandwidth must be >= 0, got -2"),
    (dict(discount=1.0), r"discount must lie in \[0, 1\), got 1.0"),
    (dict(grid="ring"), r"grid must be one of .*'ring'"),
    (dict(reward="spiky"), r"kind must be one of .*'spiky'"),
])
def test_garnet_rejects_bad_input(kwargs, match):
    args = dict(n_states=10, n_actions=4, rng=0) | kwargs
    with pytest.raises(ValueError, match=match):
        garnet(**args)


def test_garnet_type_errors():
    with pytest.raises(TypeError, match="sparse must be None, True or False, got 'yes'"):
        garnet(10, 4, sparse="yes")
    with pytest.raises(TypeError, match="irreducible must be True or False"):
        garnet(10, 4, irreducible=1)


# ------------------------------------------------------------------- chain_world
@FAST
@given(S=st.integers(1, 25), A=st.integers(1, 9), ring=st.booleans(), max_step=st.integers(0, 4),
       slip=st.floats(0.0, 1.0), grid=grids)
def test_chain_world_moves(S, A, ring, max_step, slip, grid):
    mdp = chain_world(S, A, ring=ring, max_step=max_step, slip=slip, grid=grid)
    check_stochastic(mdp)
    P = dense(mdp)
    x = action_grid(A, grid)
    step = (np.sign(x * max_step) * np.floor(np.abs(x * max_step) + 0.5 + 1e-9)).astype(int)
    assert (np.abs(step) <= max_step).all()
    s = np.arange(S)[:, None]
    land = lambda t: t % S if ring else np.clip(t, 0, S - 1)  # noqa: E731
    expected = np.zeros_like(P)
    for move, prob in [(step[None, :], 1 - slip), (0, slip / 3), (-1, slip / 3), (1, slip / 3)]:
        t = np.broadcast_to(land(s + move), (S, A))
        np.add.at(expected, (np.broadcast_to(s, (S, A)), np.arange(A)[None, :], t), prob)
    np.testing.assert_allclose(P, expected, atol=1e-15)


def test_chain_world_steps_and_goal():
    mdp = chain_world(10, 5, max_step=2, slip=0.0)
    # Interval grid of 5: x = -0.8, -0.4, 0, 0.4, 0.8 -> steps -2, -1, 0, 1, 2.
    np.testing.assert_array_equal(dense(mdp)[4].argmax(axis=1), [2, 3, 4, 5, 6])
    np.testing.assert_array_equal(dense(mdp)[9].argmax(axis=1), [7, 8, 9, 9, 9])
    np.testing.assert_array_equal(mdp.rewards.sum(axis=1), np.eye(10)[9] * 5)
    ring = chain_world(10, 5, ring=True, max_step=2, slip=0.0)
    np.testing.assert_array_equal(dense(ring)[9].argmax(axis=1), [7, 8, 9, 0, 1])
    assert ring.rewards[5].tolist() == [1.0] * 5 and ring.rewards.sum() == 5.0
    assert chain_world(10, 5, goal=3).rewards[3, 0] == 1.0


def test_chain_world_deterministic_and_reward_shapes():
    a, b = chain_world(12, 7, rng=0), chain_world(12, 7, rng=123)
    np.testing.assert_array_equal(a.transitions, b.transitions)
    np.testing.assert_array_equal(a.rewards, b.rewards)
    shaped = chain_world(12, 7, reward="smooth", rng=5)
    np.testing.assert_array_equal(shaped.rewards,
                                  reward_shape("smooth", 12, 7, grid="interval", rng=5))
    np.testing.assert_array_equal(shaped.transitions, a.transitions)
    assert chain_world(300, 64).is_sparse is False
    sparse = chain_world(12, 7, sparse=True)
    assert sparse.is_sparse and sparse.nnz <= 12 * 7 * 4
    np.testing.assert_array_equal(dense(sparse), a.transitions)


@pytest.mark.parametrize("kwargs, match", [
    (dict(slip=1.5), r"slip must be <= 1.0, got 1.5"),
    (dict(slip=-0.1), r"slip must be >= 0.0, got -0.1"),
    (dict(max_step=-1), r"max_step must be >= 0, got -1"),
    (dict(goal=10), r"goal must be <= 9, got 10"),
    (dict(reward="treasure"), r"reward must be 'goal' or one of .*'treasure'"),
])
def test_chain_world_rejects_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        chain_world(10, 4, **kwargs)


# ------------------------------------------------------------- inverted_pendulum
def pendulum_axes(na=15, nv=15, max_angle=0.5, max_velocity=2.0):
    th = np.linspace(-max_angle, max_angle, na)
    om = np.linspace(-max_velocity, max_velocity, nv)
    return np.repeat(th, nv), np.tile(om, na)


@pytest.mark.parametrize("noise_std", [0.0, 3.0])
def test_pendulum_rows_and_rewards(noise_std):
    mdp = inverted_pendulum(noise_std=noise_std)
    assert (mdp.n_states, mdp.n_actions) == (225, 21)
    check_stochastic(mdp)
    assert (mdp.rewards <= 0).all()
    origin, zero_u = 225 // 2, 10
    assert mdp.actions[zero_u] == pytest.approx(0.0)
    assert mdp.rewards[origin, zero_u] == 0.0
    assert (np.delete(mdp.rewards.ravel(), origin * 21 + zero_u) < 0).all()
    if noise_std == 0:
        assert (dense(mdp) > 0).sum(axis=2).max() <= 4


def test_pendulum_upright_is_absorbing_locally():
    mdp = inverted_pendulum()
    P, zero_u, nv = dense(mdp), 10, 15
    origin = 7 * nv + 7
    assert P[origin, zero_u, origin] == 1.0
    # Unstable but slow: from the 8 neighbouring cells, one step without control stays
    # within one cell of the start.
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            s = (7 + di) * nv + 7 + dj
            nxt = np.flatnonzero(P[s, zero_u] > 0)
            assert (np.abs(nxt // nv - (7 + di)) <= 1).all()
            assert (np.abs(nxt % nv - (7 + dj)) <= 1).all()
    # ... and the origin is not absorbing under a non-zero control.
    assert P[origin, zero_u + 1, origin] < 1.0


@pytest.mark.parametrize("noise_std", [0.0, 2.0])
def test_pendulum_mean_next_state_is_the_euler_step(noise_std):
    dt, z1, z2, umax = 0.05, 9.81, 1.0, 10.0
    mdp = inverted_pendulum(noise_std=noise_std)
    th, om = pendulum_axes()
    P = dense(mdp)
    u = umax * mdp.actions
    om_next = om[:, None] + dt * (z1 * th[:, None] + z2 * u[None, :])
    th_next = th[:, None] + dt * om_next
    mean_th, mean_om = P @ th, P @ om
    # Bilinear spreading preserves the mean wherever no clipping happens (the symmetric
    # Gauss-Hermite nodes preserve it too while every node stays inside the box).
    margin = 4.0 * dt * noise_std + 1e-9
    inside = ((np.abs(th_next) < 0.5 - dt * margin) & (np.abs(om_next) < 2.0 - margin))
    assert inside.sum() > 1000
    np.testing.assert_allclose(mean_th[inside], th_next[inside], atol=1e-12)
    np.testing.assert_allclose(mean_om[inside], om_next[inside], atol=1e-12)
    # The clipped box: nothing leaves the grid, and pushing right moves the mean right.
    assert (np.diff(mean_om, axis=1) >= -1e-12).all()


def test_pendulum_noise_spreads_mass():
    quiet, noisy = inverted_pendulum(), inverted_pendulum(noise_std=5.0)
    Pq, Pn = dense(quiet), dense(noisy)
    assert ((Pn > 0).sum(axis=2) >= (Pq > 0).sum(axis=2)).all()
    assert (Pn > 0).sum() > 2 * (Pq > 0).sum()
    _, om = pendulum_axes()
    var = lambda P: P @ om**2 - (P @ om) ** 2  # noqa: E731
    origin = 225 // 2
    assert var(Pn)[origin, 10] > var(Pq)[origin, 10] + 1e-4


def test_pendulum_sparse_when_large():
    mdp = inverted_pendulum(41, 41, 21)  # dense would be 475 MB
    assert mdp.is_sparse
    assert mdp.nnz <= 41 * 41 * 21 * 4
    sums = np.asarray(mdp.flat_transitions.sum(axis=1)).ravel()
    np.testing.assert_allclose(sums, 1.0, atol=1e-12)
    small = inverted_pendulum(5, 5, 3, sparse=True)
    np.testing.assert_array_equal(dense(small), inverted_pendulum(5, 5, 3).transitions)


@pytest.mark.parametrize("kwargs, match", [
    (dict(n_angles=1), r"n_angles must be >= 2, got 1"),
    (dict(dt=0.0), r"dt must be > 0.0, got 0.0"),
    (dict(noise_std=-1.0), r"noise_std must be >= 0.0, got -1.0"),
    (dict(max_control=-2.0), r"max_control must be > 0.0, got -2.0"),
    (dict(angle_cost=-1.0), r"angle_cost must be >= 0.0, got -1.0"),
    (dict(z1=float("nan")), r"z1 must be finite, got nan"),
    (dict(discount=1.2), r"discount must lie in \[0, 1\), got 1.2"),
])
def test_pendulum_rejects_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        inverted_pendulum(**kwargs)


# ------------------------------------------------------------ product action grids
shapes2 = st.lists(st.integers(2, 9), min_size=2, max_size=3).map(tuple)


def spectrum_nd(r: np.ndarray, shape, grid: str) -> np.ndarray:
    """Energy per frequency vector of ``(..., A)`` arrays on the product grid ``shape``,
    ``(..., F_1, ..., F_d)`` with ``F_i`` the frequencies of axis ``i`` (folded for DFT)."""
    x = r.reshape(r.shape[:-1] + tuple(shape))
    axes = tuple(range(x.ndim - len(shape), x.ndim))
    if grid == "interval":
        return scipy.fft.dctn(x, type=2, axes=axes, norm="ortho") ** 2
    e = np.abs(np.fft.fftn(x, axes=axes)) ** 2
    # fold negative frequencies onto their positive twin: frequency min(j, n - j)
    for ax, n in zip(axes, shape, strict=True):
        f = np.minimum(np.arange(n), n - np.arange(n))
        e = np.stack([np.take(e, np.flatnonzero(f == k), axis=ax).sum(axis=ax)
                      for k in range(n // 2 + 1)], axis=ax)
    return e


def outside_box(e: np.ndarray, band: int, d: int) -> float:
    """Energy of frequency vectors with some component above ``band`` (last ``d`` axes)."""
    grids = np.meshgrid(*[np.arange(n) for n in e.shape[-d:]], indexing="ij")
    outside = np.any([g > band for g in grids], axis=0)
    return float(e[..., outside].sum())


def n_strict_maxima_nd(r: np.ndarray, shape, grid: str) -> np.ndarray:
    """Strict local maxima per row of ``(S, A)`` on the product grid (axis neighbours)."""
    x = r.reshape((r.shape[0],) + tuple(shape))
    mask = np.ones(x.shape, bool)
    for ax in range(1, x.ndim):
        if x.shape[ax] == 1:
            continue  # no neighbours along a one-point axis
        for shift in (1, -1):
            if grid == "periodic":
                nb = np.roll(x, shift, axis=ax)
            else:
                nb = np.full_like(x, -np.inf)
                dst = [slice(None)] * x.ndim
                src = [slice(None)] * x.ndim
                dst[ax], src[ax] = ((slice(1, None), slice(None, -1)) if shift == 1
                                    else (slice(None, -1), slice(1, None)))
                nb[tuple(dst)] = x[tuple(src)]
            mask &= x > nb
    return mask.reshape(r.shape[0], -1)


@FAST
@given(S=st.integers(1, 12), A=st.integers(1, 10), k=st.integers(1, 4),
       band=st.one_of(st.none(), st.integers(0, 3)), grid=grids,
       reward=st.sampled_from(REWARD_KINDS), sparse=st.booleans(), seed=seeds)
def test_garnet_one_axis_tuple_is_the_int_bit_for_bit(S, A, k, band, grid, reward, sparse,
                                                     seed):
    k = min(k, S)
    kw = dict(bandwidth=band, grid=grid, sparse=sparse, rng=seed,
              reward=reward if A >= 6 else "rough", n_peaks=1)
    a, b = garnet(S, A, k, **kw), garnet(S, (A,), k, **kw)
    assert a.action_shape == b.action_shape == (A,)
    np.testing.assert_array_equal(dense(a), dense(b))
    np.testing.assert_array_equal(a.rewards, b.rewards)
    if sparse:
        for field in ("data", "indices", "indptr"):
            np.testing.assert_array_equal(getattr(a.transitions, field),
                                          getattr(b.transitions, field))
    np.testing.assert_array_equal(
        reward_shape(kw["reward"], S, A, grid=grid, n_peaks=1, rng=seed),
        reward_shape(kw["reward"], S, A, grid=grid, n_peaks=1, rng=seed, action_shape=(A,)))


@FAST
@given(shape=shapes2, k=st.integers(1, 4), band=st.one_of(st.none(), st.integers(0, 3)),
       grid=grids, irreducible=st.booleans(), seed=seeds)
def test_garnet_on_a_product_grid_is_stochastic_on_shared_successors(shape, k, band, grid,
                                                                     irreducible, seed):
    S = 7
    mdp = garnet(S, shape, k, bandwidth=band, grid=grid, irreducible=irreducible, rng=seed)
    A = int(np.prod(shape))
    assert mdp.action_shape == shape and mdp.n_actions == A
    assert mdp.actions.shape == (A, len(shape))
    check_stochastic(mdp)
    support = dense(mdp) > 0
    assert (support.sum(axis=2) == k).all() and (support == support[:, :1, :]).all()
    sparse = garnet(S, shape, k, bandwidth=band, grid=grid, irreducible=irreducible,
                    sparse=True, rng=seed)
    assert sparse.action_shape == shape
    np.testing.assert_array_equal(dense(sparse), dense(mdp))


@FAST
@given(shape=shapes2, band=st.integers(0, 3), grid=grids, seed=seeds)
def test_garnet_log_odds_are_band_limited_on_every_axis(shape, band, grid, seed):
    S, k = 5, 3
    mdp = garnet(S, shape, k, bandwidth=band, grid=grid, irreducible=False, rng=seed)
    P = dense(mdp)
    succ = np.sort(np.argsort(-P[:, 0, :], axis=1)[:, :k], axis=1)
    logp = np.log(np.take_along_axis(P, succ[:, None, :], axis=2))      # (S, A, k)
    log_odds = np.moveaxis(logp[:, :, 1:] - logp[:, :, :1], 1, 2)       # (S, k-1, A)
    e = spectrum_nd(log_odds, shape, grid)
    assert outside_box(e, band, len(shape)) <= 1e-18 * e.sum() + 1e-20
    if band == 0:
        np.testing.assert_allclose(P, P[:, :1, :].repeat(mdp.n_actions, axis=1), atol=1e-14)


def test_garnet_bandwidth_controls_variation_along_each_axis():
    def tv(mdp, axis):
        P = dense(mdp).reshape((mdp.n_states,) + mdp.action_shape + (mdp.n_states,))
        return float(0.5 * np.abs(np.diff(P, axis=1 + axis)).sum(axis=-1).mean())

    mdps = {b: garnet(60, (12, 12), 4, bandwidth=b, rng=3) for b in (0, 1, 3, None)}
    for axis in (0, 1):
        v = {b: tv(m, axis) for b, m in mdps.items()}
        assert v[0] < 1e-14 and 0 < v[1] < v[3] < v[None]


@FAST
@given(shape=shapes2, band=st.integers(0, 4), grid=grids, seed=seeds)
def test_smooth_reward_on_a_product_grid_lies_in_the_box(shape, band, grid, seed):
    r = reward_shape("smooth", 3, shape, grid=grid, bandwidth=band, rng=seed)
    assert r.shape == (3, int(np.prod(shape))) and np.abs(r).max() == pytest.approx(1.0)
    e = spectrum_nd(r, shape, grid)
    assert outside_box(e, band, len(shape)) <= 1e-20 * e.sum() + 1e-24
    np.testing.assert_array_equal(
        r, reward_shape("smooth", 3, int(np.prod(shape)), grid=grid, bandwidth=band,
                        rng=seed, action_shape=shape))
    # ... and the package's own box basis sees no energy above the band
    kind = FourierBasis.kind_for(grid)
    tops = FourierBasis.top_frequency(shape, kind)
    if any(band < t for t in tops):
        basis = FourierBasis(shape, tuple(min(band, t) for t in tops), tops, kind)
        low, high = basis.band_energy(r)
        assert (high <= 1e-20 * low).all()


def test_rough_and_noisy_rewards_on_a_product_grid():
    shape = (16, 16)
    rough = reward_shape("rough", 50, shape, rng=1)
    e = spectrum_nd(rough, shape, "periodic")
    assert outside_box(e, 2, 2) > 0.7 * e.sum()
    smooth = reward_shape("smooth", 50, shape, rng=1)
    np.testing.assert_array_equal(reward_shape("smooth+noise", 50, shape, noise=0.0, rng=1),
                                  smooth)
    fractions = []
    for noise in (0.02, 0.2, 1.0):
        e = spectrum_nd(reward_shape("smooth+noise", 50, shape, noise=noise, rng=1), shape,
                        "periodic")
        fractions.append(outside_box(e, 2, 2) / e.sum())
    assert 0 < fractions[0] < 0.05 and fractions[0] < fractions[1] < fractions[2]


@FAST
@given(n_peaks=st.integers(1, 3), extra=st.integers(0, 12), other=st.integers(1, 12),
       grid=grids, seed=seeds)
def test_multipeak_on_a_product_grid_has_n_peaks_maxima(n_peaks, extra, other, grid, seed):
    n = 3 * n_peaks + extra
    shape = (other, n) if other < n else (n, other)
    longest = max(shape)
    m = longest // n_peaks
    width = min(0.05, (m - m // 2) * (2.0 / longest) / 4.0)
    r = reward_shape("multipeak", 6, shape, grid=grid, n_peaks=n_peaks, peak_width=width,
                     rng=seed)
    is_max = n_strict_maxima_nd(r, shape, grid)
    np.testing.assert_array_equal(is_max.sum(axis=1), n_peaks)
    assert (r[is_max] > 0).all() and (r.min(axis=1) < 0).all()


def test_multipeak_bumps_are_narrow_and_isotropic():
    shape, width = (40, 40), 0.04
    r = reward_shape("multipeak", 3, shape, n_peaks=3, peak_width=width, rng=2)
    x = action_grid(shape, "periodic")
    for row, is_max in zip(r, n_strict_maxima_nd(r, shape, "periodic"), strict=True):
        peaks = x[is_max]
        diff = (x[:, None, :] - peaks[None, :, :] + 1.0) % 2.0 - 1.0
        dist = np.sqrt((diff**2).sum(axis=2)).min(axis=1)
        far = row[dist > 5 * width]
        assert far.size > 0.9 * row.size
        np.testing.assert_allclose(far, far.min(), atol=1e-4)
        assert far.max() < 0


def test_garnet_rewards_follow_its_product_grid():
    mdp = garnet(10, (8, 8), 3, reward="multipeak", n_peaks=2, rng=4)
    np.testing.assert_array_equal(n_strict_maxima_nd(mdp.rewards, (8, 8), "periodic")
                                  .sum(axis=1), 2)
    smooth = garnet(10, (8, 6), 3, reward="smooth", bandwidth=None, rng=4)
    e = spectrum_nd(smooth.rewards, (8, 6), "periodic")
    assert outside_box(e, 2, 2) <= 1e-20 * e.sum()
    r = np.arange(480.0).reshape(10, 48)
    np.testing.assert_array_equal(garnet(10, (8, 6), 3, reward=r, rng=0).rewards, r)
    with pytest.raises(ValueError, match=r"reward must have shape \(10, 48\)"):
        garnet(10, (8, 6), 3, reward=np.zeros((10, 8)), rng=0)


def test_product_grid_mdp_round_trips_through_a_file(tmp_path):
    mdp = garnet(6, (4, 3, 2), 2, rng=0)
    mdp.save(tmp_path / "m.npz")
    back = type(mdp).load(tmp_path / "m.npz")
    assert back.action_shape == (4, 3, 2)
    np.testing.assert_array_equal(back.transitions, mdp.transitions)


@pytest.mark.parametrize("call, match", [
    (lambda: garnet(5, (4, 0)), r"n_actions\[1\] must be >= 1, got 0"),
    (lambda: garnet(5, ()), r"n_actions must be a non-empty tuple"),
    (lambda: reward_shape("smooth", 2, 12, action_shape=(4, 4)),
     r"action_shape \(4, 4\) holds 16 actions but n_actions is 12"),
    (lambda: reward_shape("smooth", 2, (3, 4), action_shape=(4, 3)),
     r"action_shape \(4, 3\) differs from n_actions \(3, 4\)"),
    (lambda: reward_shape("multipeak", 2, (8, 5), n_peaks=3),
     r"n_peaks must be <= 2 \(a third of the longest action axis \(axis 0, 8 of \(8, 5\)\)"),
    (lambda: reward_shape("multipeak", 2, (5, 30), peak_width=0.5),
     r"peak_width must be <= .*along the longest action axis \(axis 1"),
])
def test_product_grids_reject_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_product_grid_type_errors():
    with pytest.raises(TypeError, match="n_actions must be an integer: chain_world has one"):
        chain_world(5, (3, 3))
    with pytest.raises(TypeError, match=r"garnet takes its action grid as n_actions="):
        garnet(5, 16, action_shape=(4, 4))
    with pytest.raises(TypeError, match=r"n_actions\[0\] must be an integer"):
        garnet(5, (4.0, 4))


# -------------------------------------------------------------------- point_mass
def point_mass_axes(npos, nvel, max_position=1.0, max_velocity=1.0):
    """(x, y, vx, vy) of every state, each (S,), in the generator's row-major order."""
    p = np.linspace(-max_position, max_position, npos)
    v = np.linspace(-max_velocity, max_velocity, nvel)
    idx = np.indices((npos, npos, nvel, nvel)).reshape(4, -1)
    return p[idx[0]], p[idx[1]], v[idx[2]], v[idx[3]]


def mirror_permutations(npos, nvel, nf, axis):
    """States and actions under the mirror of position axis ``axis`` (0: x, 1: y) with
    its velocity and force, and under the swap x <-> y (``axis="swap"``)."""
    idx = np.indices((npos, npos, nvel, nvel)).reshape(4, -1)
    act = np.indices((nf, nf)).reshape(2, -1)
    if axis == "swap":
        idx, act = idx[[1, 0, 3, 2]], act[[1, 0]]
    else:
        idx[axis] = npos - 1 - idx[axis]
        idx[2 + axis] = nvel - 1 - idx[2 + axis]
        act[axis] = nf - 1 - act[axis]
    states = np.ravel_multi_index(tuple(idx), (npos, npos, nvel, nvel))
    return states, np.ravel_multi_index(tuple(act), (nf, nf))


def test_point_mass_rows_rewards_and_shape():
    mdp = point_mass(5, 3, 3)
    S, A = 5**2 * 3**2, 9
    assert (mdp.n_states, mdp.n_actions, mdp.action_shape) == (S, A, (3, 3))
    assert mdp.actions.shape == (A, 2) and mdp.grid == "interval"
    check_stochastic(mdp)
    assert (dense(mdp) > 0).sum(axis=2).max() <= 16
    x, y, vx, vy = point_mass_axes(5, 3)
    u = mdp.actions
    expected = -(x**2 + y**2 + 0.1 * (vx**2 + vy**2))[:, None] - 0.01 * (u**2).sum(1)[None]
    np.testing.assert_allclose(mdp.rewards, expected, atol=1e-15)
    origin, zero = S // 2, A // 2
    assert (x[origin], y[origin], vx[origin], vy[origin]) == (0, 0, 0, 0)
    assert u[zero].tolist() == [0.0, 0.0]
    assert mdp.rewards[origin, zero] == 0.0 and int(mdp.rewards.argmax()) == origin * A + zero
    assert (np.delete(mdp.rewards.ravel(), origin * A + zero) < 0).all()


def test_point_mass_rest_at_the_origin_is_a_fixed_point():
    mdp = point_mass(5, 5, 3)
    P, S, A = dense(mdp), mdp.n_states, mdp.n_actions
    origin, zero = S // 2, A // 2
    assert P[origin, zero, origin] == 1.0
    # ... and any force moves it (only the velocity, within one step)
    for a in np.delete(np.arange(A), zero):
        assert P[origin, a, origin] < 1.0
    # without friction or force a moving mass keeps its velocity and drifts
    drift = point_mass(5, 5, 3, friction=0.0, dt=1.0, max_velocity=0.5)
    x, y, vx, vy = point_mass_axes(5, 5, max_velocity=0.5)
    s = int(np.flatnonzero((x == 0) & (y == 0) & (vx == 0.5) & (vy == 0))[0])
    nxt = int(np.flatnonzero((x == 0.5) & (y == 0) & (vx == 0.5) & (vy == 0))[0])
    assert dense(drift)[s, zero, nxt] == 1.0


def test_point_mass_mean_next_state_is_the_euler_step():
    dt, mass, friction = 0.1, 2.0, 0.5
    mdp = point_mass(7, 5, 3, dt=dt, mass=mass, friction=friction, max_force=2.0)
    x, y, vx, vy = point_mass_axes(7, 5)
    u = 2.0 * mdp.actions
    vx1 = vx[:, None] + dt * (u[None, :, 0] / mass - friction * vx[:, None])
    vy1 = vy[:, None] + dt * (u[None, :, 1] / mass - friction * vy[:, None])
    x1, y1 = x[:, None] + dt * vx1, y[:, None] + dt * vy1
    P = dense(mdp)
    inside = (np.abs(x1) < 1) & (np.abs(y1) < 1) & (np.abs(vx1) < 1) & (np.abs(vy1) < 1)
    assert inside.mean() > 0.5
    for coord, want in ((x, x1), (y, y1), (vx, vx1), (vy, vy1)):
        np.testing.assert_allclose((P @ coord)[inside], want[inside], atol=1e-12)
    # the walls: nothing leaves the box, and the clipped mean is the clipped step
    np.testing.assert_allclose(P @ x, np.clip(x1, -1, 1), atol=1e-12)


@pytest.mark.parametrize("axis", [0, 1, "swap"])
def test_point_mass_is_mirror_symmetric(axis):
    npos, nvel, nf = 5, 3, 4
    mdp = point_mass(npos, nvel, nf, friction=0.3)
    states, actions = mirror_permutations(npos, nvel, nf, axis)
    P = dense(mdp)
    np.testing.assert_allclose(P[np.ix_(states, actions, states)], P, atol=1e-12)
    np.testing.assert_allclose(mdp.rewards[np.ix_(states, actions)], mdp.rewards,
                               atol=1e-15)
    # the force mirrors with the state: (ux, uy) -> (-ux, uy) for the x mirror
    if axis == 0:
        np.testing.assert_allclose(mdp.actions[actions], mdp.actions * [-1, 1], atol=1e-15)


def test_point_mass_sparse_when_large():
    mdp = point_mass(9, 7, 5)  # dense would be 8 * 3969^2 * 25 bytes = 3.2 GB
    assert mdp.is_sparse and mdp.action_shape == (5, 5)
    assert mdp.nnz <= mdp.n_states * mdp.n_actions * 16
    sums = np.asarray(mdp.flat_transitions.sum(axis=1)).ravel()
    np.testing.assert_allclose(sums, 1.0, atol=1e-12)
    small = point_mass(3, 3, 3, sparse=True)
    np.testing.assert_array_equal(dense(small), point_mass(3, 3, 3).transitions)


@pytest.mark.parametrize("sparse", [False, True])
def test_point_mass_solvers_run(sparse):
    import fourier_sac as fs

    mdp = point_mass(3, 3, 3, sparse=sparse)
    basis = FourierBasis((3, 3), 1, 2, "dct")
    pi = fs.soft_value_iteration(mdp, 0.5).policy
    for target in ("classic", "bandlimited"):
        fp = fs.solve_fixed_point(mdp, pi, basis, 0.5, target)
        assert fp.q.shape == (mdp.n_states, 9) and np.isfinite(fp.q).all()
        assert fp.residual < 1e-8
    # the complete basis recovers the exact soft Q of the policy
    full = FourierBasis.complete((3, 3), 1, "dct")
    fp = fs.solve_fixed_point(mdp, pi, full, 0.5, "classic")
    np.testing.assert_allclose(fp.q, fs.exact_soft_q(mdp, pi, 0.5), atol=1e-8)


@pytest.mark.parametrize("kwargs, match", [
    (dict(n_positions=1), r"n_positions must be >= 2, got 1"),
    (dict(n_velocities=1), r"n_velocities must be >= 2, got 1"),
    (dict(n_forces=0), r"n_forces must be >= 1, got 0"),
    (dict(mass=0.0), r"mass must be > 0.0, got 0.0"),
    (dict(friction=-0.1), r"friction must be >= 0.0, got -0.1"),
    (dict(dt=float("inf")), r"dt must be finite, got inf"),
    (dict(max_force=-1.0), r"max_force must be > 0.0, got -1.0"),
    (dict(force_cost=-1.0), r"force_cost must be >= 0.0, got -1.0"),
    (dict(grid="torus"), r"grid must be one of .*'torus'"),
    (dict(discount=1.0), r"discount must lie in \[0, 1\), got 1.0"),
])
def test_point_mass_rejects_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        point_mass(**(dict(n_positions=3, n_velocities=3, n_forces=3) | kwargs))


def test_logits_are_rounded_the_same_for_any_number_of_rows():
    """garnet's logits, formed for any split of the rows (the blocks of garnet_store), are
    the same bit for bit, and the product coef @ modes^T to rounding."""
    from fourier_sac import generators

    rng = np.random.default_rng(3)
    modes_t = np.ascontiguousarray(generators._product_modes((4, 3), "periodic", 2).T)
    coef = rng.standard_normal((1100, modes_t.shape[0]))
    whole = generators._logits(coef, modes_t)
    for size in (1, 3, 7, 600):
        parts = np.concatenate([generators._logits(coef[i:i + size], modes_t)
                                for i in range(0, len(coef), size)])
        np.testing.assert_array_equal(parts, whole)
    scale = np.abs(coef) @ np.abs(modes_t)
    assert np.all(np.abs(whole - coef @ modes_t) <= 1e-14 * scale)
