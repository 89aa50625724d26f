"""The on-disk MDP store (fourier_sac.store): the streamed passes are the in-memory ones,
the solvers give the same answers, and a damaged store is an error, never an answer."""

import shutil

import numpy as np
import pytest

pytest.importorskip("zarr")

from conftest import random_policy, run_cli  # noqa: E402

import fourier_sac as fs  # noqa: E402
from fourier_sac.store import ChunkedMDP  # noqa: E402


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    mdp = fs.garnet(37, (4, 3), 4, rng=3, sparse=True, discount=0.9)
    path = tmp_path_factory.mktemp("store") / "g.zarr"
    mdp.save(path, chunk_states=5, settings=dict(generator="garnet", seed=3))
    return mdp, path


def test_round_trip_and_record(stored):
    mdp, path = stored
    big = fs.TabularMDP.open(path)
    assert isinstance(big, ChunkedMDP)
    assert (big.n_states, big.n_actions, big.action_shape, big.grid, big.discount,
            big.nnz) == (37, 12, (4, 3), mdp.grid, 0.9, mdp.nnz)
    back = fs.TabularMDP.load(path)
    assert (back.flat_transitions != mdp.flat_transitions).nnz == 0
    np.testing.assert_array_equal(back.rewards, mdp.rewards)
    np.testing.assert_array_equal(back.initial, mdp.initial)
    import zarr

    record = dict(zarr.open_group(str(path), mode="r").attrs)["fourier_sac"]
    assert record["settings"]["generator"] == "garnet" and "numpy" in record


def test_streamed_passes_equal_the_in_memory_ones(stored):
    """Row-local passes (expect_next, state_matrix) bit for bit; propagate sums the blocks'
    partial sums in another order (to rounding)."""
    mdp, path = stored
    big = fs.TabularMDP.open(path)
    rng = np.random.default_rng(0)
    for shape in ((37,), (37, 3)):
        v = rng.standard_normal(shape)
        np.testing.assert_array_equal(big.expect_next(v), mdp.expect_next(v))
    for shape in ((37, 12), (37, 12, 2)):
        w = rng.random(shape)
        np.testing.assert_allclose(big.propagate(w), mdp.propagate(w), rtol=1e-14, atol=1e-14)
    for shape in ((37, 12), (3, 37, 12)):
        w = rng.random(shape)
        a, b = big.state_matrix(w), mdp.state_matrix(w)
        assert a.shape == b.shape and abs(a - b).max() == 0.0


def test_block_passes_equal_the_whole_ones(stored):
    """The per-block forms the solvers use on a store (blocks, reward rows, weights made
    per block, reductions per block) give the in-memory MDP's results bit for bit."""
    mdp, path = stored
    big = fs.TabularMDP.open(path)
    rng = np.random.default_rng(1)
    w = rng.random((37, 12))
    assert big.state_ranges() == [(s0, min(37, s0 + 5)) for s0 in range(0, 37, 5)]
    assert mdp.state_ranges() == [(0, 37)]
    a = big.state_matrix(lambda s0, s1: w[s0:s1])
    b = mdp.state_matrix(lambda s0, s1: w[s0:s1])
    assert abs(a - b).max() == 0.0 and abs(a - mdp.state_matrix(w)).max() == 0.0
    np.testing.assert_array_equal(big.rewards, mdp.rewards)
    np.testing.assert_array_equal(big.reward_rows(5, 10), mdp.reward_rows(5, 10))
    v = rng.standard_normal(37)
    features = rng.standard_normal((12, 3))
    def reduce(s0, s1, e):
        return (w[s0:s1] * e) @ features
    np.testing.assert_array_equal(big.expect_next(v, reduce=reduce),
                                  mdp.expect_next(v, reduce=reduce))
    rows = [(s0, s1, r) for s0, s1, r in big.blocks()]
    assert [(s0, s1) for s0, s1, _ in rows] == big.state_ranges()
    whole = list(mdp.blocks())
    assert len(whole) == 1 and whole[0][2] is mdp.flat_transitions


def test_passes_on_an_executor_keep_a_bounded_number_of_blocks_in_flight(stored,
                                                                         monkeypatch):
    """On an executor the passes submit at most IN_FLIGHT_BLOCKS blocks at a time, with
    the in-memory results, weights made per block included."""
    from concurrent.futures import ThreadPoolExecutor

    import fourier_sac.store as store

    mdp, path = stored
    monkeypatch.setattr(store, "IN_FLIGHT_BLOCKS", 2)
    made = []
    w = np.random.default_rng(2).random((37, 12))

    def weights(s0, s1):
        made.append(s0)
        return w[s0:s1]

    with ThreadPoolExecutor(2) as pool:
        submitted = []
        real_submit = pool.submit

        def submit(*args, **kwargs):
            submitted.append(args[2])          # the block's first state
            return real_submit(*args, **kwargs)

        pool.submit = submit
        big = fs.TabularMDP.open(path, executor=pool)
        parts = big._map("expect", iter([np.ones(37)] * 8))
        next(parts)
        assert submitted == [0, 5]             # two in flight when the first is read
        submitted.clear()
        assert abs(big.state_matrix(weights) - mdp.state_matrix(w)).max() == 0.0
        v = np.arange(37.0)
        np.testing.assert_array_equal(
            big.expect_next(v, reduce=lambda s0, s1, e: e.sum(axis=1)),
            mdp.expect_next(v).sum(axis=1))
    assert made == [s0 for s0, _ in big.state_ranges()]
    assert len(submitted) == 16                # 8 blocks, two passes
    with pytest.raises(ValueError, match="read-only"):
        big.rewards[0, 0] = 1.0


@pytest.mark.parametrize("temperature", [0.0, 0.3])
def test_soft_optimal_policy_of_a_store_is_the_in_memory_one(stored, temperature):
    """Soft policy iteration block by block over the store's 8 blocks equals the whole
    in-memory run (the same Newton steps) and soft_value_iteration's policy."""
    mdp, path = stored
    big = fs.TabularMDP.open(path)
    pi = fs.soft_optimal_policy(big, temperature)
    want = fs.soft_value_iteration(mdp, temperature)
    np.testing.assert_allclose(pi, want.policy, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fs.soft_optimal_policy(mdp, temperature), want.policy,
                               rtol=0, atol=1e-12)
    got = fs.soft_value_iteration(big, temperature)
    np.testing.assert_allclose(got.q, want.q, rtol=0, atol=1e-9 * np.abs(want.q).max())
    assert got.iterations == want.iterations


def test_a_store_solve_that_rebuilds_its_gram_blocks_is_the_in_memory_one(stored,
                                                                        monkeypatch):
    """Past GRAM_HOLD_MAX_BYTES and DENSITY_HOLD_MAX_BYTES (forced here) a store's systems
    keep no Gram blocks and no whole density: the fixed points, low-resolution solutions
    and coupling norms are the in-memory ones."""
    import fourier_sac.fixed_point as fixed_point

    mdp, path = stored
    basis = fs.FourierBasis((4, 3), 1, 1)
    pi = random_policy(37, 12, 0.5, rng=2)
    want = {t: fs.solve_fixed_point(mdp, pi, basis, 0.3, t) for t in ("classic", "bandlimited")}
    monkeypatch.setattr(fixed_point, "GRAM_HOLD_MAX_BYTES", 0)
    monkeypatch.setattr(fixed_point, "GRAM_BLOCK_STATES", 6)
    monkeypatch.setattr(fixed_point, "DENSITY_HOLD_MAX_BYTES", 0)   # N kept as d and pi
    big = fs.TabularMDP.open(path)
    for target, ref in want.items():
        fp = fs.solve_fixed_point(big, pi, basis, 0.3, target)
        assert not fp.system.holds_gram and fp.system.density.factored
        np.testing.assert_allclose(fp.omega, ref.omega, rtol=0,
                                   atol=1e-12 * np.abs(ref.omega).max())
        np.testing.assert_allclose(fp.omega_lowres, ref.omega_lowres, rtol=0,
                                   atol=1e-12 * np.abs(ref.omega_lowres).max())
        assert fp.coupling_norm == pytest.approx(ref.coupling_norm, rel=1e-9)


@pytest.mark.parametrize("target", ["classic", "bandlimited", "sinc:2"])
@pytest.mark.parametrize("density", [None, "replay"])
def test_solvers_take_an_opened_store(stored, target, density):
    mdp, path = stored
    big = fs.TabularMDP.open(path)
    basis = fs.FourierBasis((4, 3), cutoff=1, max_frequency=1)
    pi = random_policy(37, 12, 0.5)
    a = fs.solve_fixed_point(mdp, pi, basis, 0.3, target, density)
    b = fs.solve_fixed_point(big, pi, basis, 0.3, target, density)
    np.testing.assert_allclose(b.omega, a.omega, rtol=1e-10, atol=1e-10)
    assert b.coupling_norm == pytest.approx(a.coupling_norm, rel=1e-10)
    np.testing.assert_allclose(fs.exact_soft_q(big, pi, 0.3), fs.exact_soft_q(mdp, pi, 0.3),
                               rtol=1e-10, atol=1e-10)


def _copy(path, tmp_path):
    dst = tmp_path / "copy.zarr"
    shutil.copytree(path, dst)
    return dst


def _chunk_files(store, name):
    return sorted(p for p in (store / name).rglob("*") if p.is_file() and p.name != "zarr.json")


def test_a_missing_chunk_is_refused_on_open(stored, tmp_path):
    _, path = stored
    bad = _copy(path, tmp_path)
    _chunk_files(bad, "data")[1].unlink()
    with pytest.raises(fs.ValidationError, match="array data has .* chunks on disk"):
        fs.TabularMDP.open(bad)


def test_a_damaged_chunk_is_an_error_when_read(stored, tmp_path):
    mdp, path = stored
    bad = _copy(path, tmp_path)
    chunk = _chunk_files(bad, "data")[2]
    raw = bytearray(chunk.read_bytes())
    raw[len(raw) // 2] ^= 0xFF                   # one flipped byte inside a chunk
    chunk.write_bytes(bytes(raw))
    big = fs.TabularMDP.open(bad)                # the data is read by the passes
    with pytest.raises(fs.ValidationError, match="array data is damaged on disk"):
        big.expect_next(np.ones(37))
    truncated = _copy(path, tmp_path / "t")
    chunk = _chunk_files(truncated, "indices")[0]
    chunk.write_bytes(chunk.read_bytes()[:10])
    with pytest.raises(fs.ValidationError, match="array indices is damaged on disk"):
        fs.TabularMDP.open(truncated).state_matrix(random_policy(37, 12, 0.5))


def test_stores_of_another_kind_and_bad_paths(stored, tmp_path):
    mdp, path = stored
    with pytest.raises(fs.ValidationError, match="no such MDP store"):
        fs.TabularMDP.open(tmp_path / "missing.zarr")
    (tmp_path / "empty.zarr").mkdir()
    with pytest.raises(fs.ValidationError, match="not a fourier_sac MDP store"):
        fs.TabularMDP.open(tmp_path / "empty.zarr")
    with pytest.raises(fs.ValidationError, match="exists"):
        mdp.save(path)
    with pytest.raises(fs.ValidationError, match="chunk_states applies to a .zarr store"):
        mdp.save(tmp_path / "m.npz", chunk_states=4)
    with pytest.raises(fs.ValidationError, match="chunk_states must be an integer >= 1"):
        mdp.save(tmp_path / "m.zarr", chunk_states=0)
    assert not (tmp_path / "m.zarr").exists()
    # one row pointer altered consistently with its checksum: the structure check catches it
    import zarr

    bad = _copy(path, tmp_path / "p")
    arr = zarr.open_array(str(bad / "indptr"), mode="r+")
    arr[3] = arr[2] - 1
    with pytest.raises(fs.ValidationError, match="row pointers are damaged"):
        fs.TabularMDP.open(bad)


def test_cli_generates_and_solves_a_store(tmp_path):
    import json

    def run(*argv):
        code, _, err = run_cli(list(argv))
        return code, err

    gen = ("generate", "--states", "40", "--actions", "8", "--seed", "2")
    assert run(*gen, "--out", str(tmp_path / "g.zarr"))[0] == 0
    assert run(*gen, "--out", str(tmp_path / "g.npz"))[0] == 0
    code, err = run(*gen, "--out", str(tmp_path / "g.zarr"))
    assert code == 2 and "exists; pass --force" in err
    assert run(*gen, "--out", str(tmp_path / "g.zarr"), "--force")[0] == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.npz", "g.zarr"]  # no leftovers
    solve = ("--cutoff", "1", "--max-frequency", "3", "--targets", "classic,bandlimited")
    for name in ("g.zarr", "g.npz"):
        assert run("solve", str(tmp_path / name), *solve, "--out",
                   str(tmp_path / f"{name}.npz"))[0] == 0
    a = json.loads((tmp_path / "g.zarr.json").read_text())
    b = json.loads((tmp_path / "g.npz.json").read_text())
    for target in ("classic", "bandlimited"):
        assert a[target]["coupling_norm"] == pytest.approx(b[target]["coupling_norm"],
                                                           rel=1e-10)
    assert a["provenance"]["settings"]["mdp_file"].endswith("g.zarr")
    # a damaged store is one line, no traceback
    next(p for p in _chunk_files(tmp_path / "g.zarr", "indptr")).unlink()
    code, err = run("solve", str(tmp_path / "g.zarr"), *solve)
    assert code == 2 and "chunks on disk (the store is truncated)" in err
    assert len(err.strip().splitlines()) == 1


def test_a_sweep_takes_an_opened_store(stored):
    """coupling_sweep over the store gives the in-memory sweep's numbers."""
    mdp, path = stored
    big = fs.TabularMDP.open(path)
    basis = fs.FourierBasis((4, 3), cutoff=1, max_frequency=1)
    kw = dict(temperatures=[0.3, 3.0], progress=False)
    a = fs.coupling_sweep(mdp, basis, workers=1, **kw)
    b = fs.coupling_sweep(big, basis, workers=2, **kw)   # workers reopen the store
    cols = ["coupling_norm", "error", "radius", "entropy"]
    np.testing.assert_allclose(b[cols].to_numpy(float), a[cols].to_numpy(float), rtol=1e-9,
                               atol=1e-12)
    from fourier_sac.store import store_fingerprint

    assert big.fingerprint() == store_fingerprint(path)


@pytest.mark.parametrize("chunk_states", [1, 7, 40, None])
@pytest.mark.parametrize("kw", [dict(bandwidth=2), dict(bandwidth=None),
                                dict(irreducible=False, reward="multipeak", n_actions=16),
                                dict(n_actions=(4, 3))])
def test_a_garnet_written_block_by_block_is_the_garnet(tmp_path, chunk_states, kw):
    """The same generator and seed give the same MDP whatever the output (one block in
    memory, or any block size straight to disk), bit for bit."""
    from fourier_sac.store import garnet_store

    args = dict(n_states=40, n_actions=8, n_successors=3, rng=5, discount=0.8)
    args.update(kw)
    path = tmp_path / "g.zarr"
    garnet_store(path, chunk_states=chunk_states, **args)
    want = fs.garnet(sparse=True, **args)
    got = fs.TabularMDP.load(path)
    assert (got.flat_transitions != want.flat_transitions).nnz == 0
    np.testing.assert_array_equal(got.rewards, want.rewards)
    assert got.action_shape == want.action_shape and got.discount == 0.8
    assert [p.name for p in tmp_path.iterdir()] == ["g.zarr"]     # no partial folder


def test_passes_as_dask_tasks_on_a_local_cluster(stored):
    """Opened with a dask client's executor, each pass is one task per block on the
    workers (which read their blocks from the store): the same answers."""
    distributed = pytest.importorskip("dask.distributed")
    mdp, path = stored
    basis = fs.FourierBasis((4, 3), cutoff=1, max_frequency=1)
    pi = random_policy(37, 12, 0.5)
    want = fs.solve_fixed_point(mdp, pi, basis, 0.3, "bandlimited")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        big = fs.TabularMDP.open(path, executor=client.get_executor())
        v = np.arange(37.0)
        np.testing.assert_array_equal(big.expect_next(v), mdp.expect_next(v))
        got = fs.solve_fixed_point(big, pi, basis, 0.3, "bandlimited")
    np.testing.assert_allclose(got.omega, want.omega, rtol=1e-10, atol=1e-10)
