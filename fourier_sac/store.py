"""An MDP stored on disk in chunks of states (Zarr), streamed by the solvers.

The solvers touch transitions only through three passes, :meth:`~ChunkedMDP.expect_next`,
:meth:`~ChunkedMDP.propagate` and :meth:`~ChunkedMDP.state_matrix`, each a sum over the
rows ``(s, a)`` of the ``(S*A, S)`` transition matrix, and through loops over its blocks of
states (:meth:`~ChunkedMDP.blocks`, :meth:`~ChunkedMDP.reward_rows`). A
:class:`ChunkedMDP` does each pass one block of states at a time from a Zarr store, so the
transitions, their row pointers and the rewards are never all in memory; the policy, the
density and the ``S x S`` results are. :func:`save_zarr` writes an
MDP (``TabularMDP.save(path)`` with a ``.zarr`` path), :func:`garnet_store` generates a
Garnet straight into one, :func:`open_zarr` opens one (``TabularMDP.open``); opened with an
executor (``TabularMDP.open(path, executor=client.get_executor())`` for a dask cluster),
each pass runs as one task per block on the workers.

Layout of a store (a Zarr v3 group): arrays ``indptr`` ``(S*A + 1,)``, ``indices`` and
``data`` ``(nnz,)`` (the CSR rows, chunked along the rows), ``rewards`` ``(S, A)`` and
``initial`` ``(S,)``; the group's attributes hold the shape, action grid, discount, the
block size in states and the package's provenance record. Every chunk carries a CRC32C
checksum, and every chunk must be present: a store that was truncated or altered on disk
raises a :class:`~fourier_sac.errors.ValidationError` naming the store, never a silently
wrong answer.

Examples
--------
>>> import tempfile, numpy as np, fourier_sac as fs
>>> mdp = fs.garnet(50, 8, 3, rng=0, sparse=True)
>>> path = tempfile.mkdtemp() + "/g.zarr"
>>> mdp.save(path, chunk_states=16)
>>> big = fs.TabularMDP.open(path)
>>> big.n_states, big.n_actions, big.chunk_states
(50, 8, 16)
>>> v = np.arange(50.0)
>>> bool(np.array_equal(big.expect_next(v), mdp.expect_next(v)))
True
"""

from __future__ import annotations

import math
import os
from collections import deque
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from .errors import ValidationError
from .mdp import ActionGridMixin

__all__ = ["ChunkedMDP", "save_zarr", "open_zarr", "garnet_store", "store_fingerprint",
           "STORE_FORMAT", "DEFAULT_CHUNK_ENTRIES"]

#: Blocks of a pass in flight at once on an executor (their arguments and results held
#: meanwhile): enough to keep a few dozen workers busy, bounded memory on the client.
IN_FLIGHT_BLOCKS = 32

#: Version of the store layout (a store of another version is refused).
STORE_FORMAT = 1

#: Transition entries per block when ``chunk_states`` is not given: about a million
#: (16 MB of indices and data, about 40 MB with a pass's temporaries, in memory per block
#: while a pass runs; 4 million made the blocks' temporaries a quarter of the 1 GB a
#: ``2 x 10^5``-state solve is given).
DEFAULT_CHUNK_ENTRIES = 1 << 20


def _zarr():
    try:
        import zarr
    except ImportError as exc:  # pragma: no cover - zarr is in the dask extra
        raise ValidationError(f"a .zarr MDP store needs zarr (pip install zarr): {exc}") \
            from None
    return zarr


def _codecs() -> dict:
    """zstd for small files, then a CRC32C checksum of every chunk, checked on read."""
    from zarr.codecs import BytesCodec, Crc32cCodec, ZstdCodec

    return dict(serializer=BytesCodec(), compressors=[ZstdCodec(level=1), Crc32cCodec()])


class _StoreWriter:
    """Creates a store's arrays in a temporary folder beside ``path``; :meth:`finish`
    writes the attributes and moves it into place (a store appears whole or not at all)."""

    def __init__(self, path, S: int, A: int, nnz: int, chunk_states: int | None):
        zarr = _zarr()
        path = Path(path)
        if path.suffix != ".zarr":
            raise ValidationError(f"path must end in .zarr, got {str(path)!r}")
        if path.exists():
            raise ValidationError(f"path: {path} exists (a store is never overwritten)")
        per_state = max(1, math.ceil(nnz / S))
        if chunk_states is None:
            chunk_states = max(1, min(S, DEFAULT_CHUNK_ENTRIES // per_state))
        if (not isinstance(chunk_states, (int, np.integer)) or isinstance(chunk_states, bool)
                or chunk_states < 1):
            raise ValidationError(f"chunk_states must be an integer >= 1, got "
                                  f"{chunk_states!r}")
        self.path, self.S, self.A, self.nnz = path, S, A, nnz
        self.chunk_states = int(min(chunk_states, S))
        entries = max(1, min(max(nnz, 1), self.chunk_states * per_state))
        self.tmp = path.with_name(path.name + f".{os.getpid()}.partial")
        self.group = zarr.open_group(str(self.tmp), mode="w-", zarr_format=3)
        kw = _codecs()

        def array(name, shape, chunks, dtype, fill):
            return self.group.create_array(
                name, shape=shape, chunks=chunks, dtype=dtype, fill_value=fill,
                config={"write_empty_chunks": True}, serializer=kw["serializer"],
                compressors=kw["compressors"], filters=None)

        self.indptr = array("indptr", (S * A + 1,), (self.chunk_states * A,), "int64", -1)
        self.indices = array("indices", (max(nnz, 1),), (entries,), "int64", -1)
        self.data = array("data", (max(nnz, 1),), (entries,), "float64", np.nan)
        self.rewards = array("rewards", (S, A), (self.chunk_states, A), "float64", np.nan)
        self.initial = array("initial", (S,), (max(S, 1),), "float64", np.nan)
        if nnz == 0:                    # zarr arrays cannot be empty: one unused slot
            self.indices[:] = np.zeros(1, dtype=np.int64)
            self.data[:] = np.zeros(1)

    def finish(self, *, action_shape, grid: str, discount: float, settings=None) -> None:
        from .provenance import provenance

        record = provenance(dict(settings or {}, kind="TabularMDP", format=STORE_FORMAT))
        self.group.attrs.update(dict(
            fourier_sac=record, format=STORE_FORMAT, n_states=self.S, n_actions=self.A,
            nnz=self.nnz, action_shape=[int(a) for a in action_shape], grid=grid,
            discount=float(discount), chunk_states=self.chunk_states))
        os.replace(self.tmp, self.path)


def save_zarr(mdp, path, *, chunk_states: int | None = None,
              settings: dict | None = None) -> None:
    """Write ``mdp`` (a :class:`~fourier_sac.mdp.TabularMDP`) as a Zarr store at ``path``.

    Parameters
    ----------
    mdp : TabularMDP
    path : path ending in ``.zarr``
        Must not exist (an existing store is never overwritten here).
    chunk_states : int, optional
        States per block (default: blocks of about :data:`DEFAULT_CHUNK_ENTRIES`
        transition entries).
    settings : dict, optional
        Recorded with the package's provenance in the group's attributes.
    """
    P = mdp.flat_transitions
    P = P if sp.issparse(P) else sp.csr_matrix(P)
    w = _StoreWriter(path, mdp.n_states, mdp.n_actions, int(P.nnz), chunk_states)
    w.indptr[:] = P.indptr.astype(np.int64)
    if P.nnz:
        w.indices[:] = P.indices.astype(np.int64)
        w.data[:] = P.data
    w.rewards[:] = mdp.rewards
    w.initial[:] = mdp.initial
    w.finish(action_shape=mdp.action_shape, grid=mdp.grid, discount=mdp.discount,
             settings=settings)


def garnet_store(path, n_states: int, n_actions, n_successors: int = 5, *,
                 bandwidth: int | None = 2, reward="smooth", discount: float = 0.9,
                 grid: str = "periodic", irreducible: bool = True, rng=None,
                 chunk_states: int | None = None, settings: dict | None = None,
                 **reward_kwargs) -> None:
    """Write :func:`fourier_sac.garnet` (the same arguments, the same MDP for the same
    seed) straight into a Zarr store, one block of states at a time: the transitions are
    never all in memory (the ``(S, A)`` rewards are).

    Examples
    --------
    >>> import tempfile, fourier_sac as fs
    >>> path = tempfile.mkdtemp() + "/g.zarr"
    >>> garnet_store(path, 30, 8, 3, rng=1, chunk_states=7)
    >>> a, b = fs.TabularMDP.load(path), fs.garnet(30, 8, 3, rng=1, sparse=True)
    >>> bool((a.flat_transitions != b.flat_transitions).nnz == 0)
    True
    """
    from ._validation import as_rng, check_grid, check_int
    from .generators import _as_action_shape, _garnet_blocks, _rewards_for
    from .mdp import TabularMDP

    S = check_int(n_states, "n_states", minimum=1)
    shape = _as_action_shape(n_actions)
    A = int(np.prod(shape))
    k = check_int(n_successors, "n_successors", minimum=1, maximum=S)
    if bandwidth is not None:
        bandwidth = check_int(bandwidth, "bandwidth", minimum=0)
    grid = check_grid(grid)
    rng = as_rng(rng)
    w = _StoreWriter(path, S, A, S * A * k, chunk_states)
    try:
        w.indptr[:] = np.arange(0, S * A * k + 1, k, dtype=np.int64)
        for s0, s1, succ, p in _garnet_blocks(S, shape, k, bandwidth, grid, irreducible, rng,
                                              w.chunk_states):
            n = s1 - s0
            lo, hi = s0 * A * k, s1 * A * k
            w.indices[lo:hi] = np.broadcast_to(succ[:, None, :], (n, A, k)).ravel()
            w.data[lo:hi] = p.ravel()
        rewards = _rewards_for(reward, S, A, grid, rng, reward_kwargs, shape)
        # the rewards' checks (shape, finiteness) of an in-memory MDP, on a one-state twin
        TabularMDP(np.full((1, A, 1), 1.0), np.asarray(rewards, dtype=float)[:1], discount,
                   grid=grid, action_shape=shape)
        w.rewards[:] = rewards
        w.initial[:] = np.full(S, 1.0 / S)
        w.finish(action_shape=shape, grid=grid, discount=discount,
                 settings=dict(settings or {}, generator="garnet"))
    except BaseException:
        import shutil

        shutil.rmtree(w.tmp, ignore_errors=True)
        raise


def store_fingerprint(path) -> str:
    """sha1 (16 hex digits) of a store folder: each file's name, its metadata files whole,
    and the size and last 4 bytes (the CRC32C of the content) of each chunk file."""
    import hashlib

    h = hashlib.sha1()
    p = Path(path)
    for f in sorted(q for q in p.rglob("*") if q.is_file()):
        h.update(str(f.relative_to(p)).encode())
        if f.name == "zarr.json":
            h.update(f.read_bytes())
        else:
            with open(f, "rb") as fh:
                size = fh.seek(0, os.SEEK_END)
                fh.seek(max(size - 4, 0))
                h.update(size.to_bytes(8, "little") + fh.read())
    return h.hexdigest()[:16]


def open_zarr(path, *, executor=None) -> ChunkedMDP:
    """Open a store written by :func:`save_zarr` for streaming (see :class:`ChunkedMDP`;
    with ``executor``, its passes run as one task per block there)."""
    return ChunkedMDP(path, executor=executor)


def _block_pass(path: str, s0: int, s1: int, kind: str, arg):
    """One block's share of a pass, in an executor's worker (it opens the store itself)."""
    return _block_pass_local(_worker_store(path), s0, s1, kind, arg)


_OPENED: dict = {}


def _block_pass_local(mdp: ChunkedMDP, s0: int, s1: int, kind: str, arg):
    rows = mdp._block(s0, s1)
    if kind == "expect":
        return rows @ arg
    if kind == "propagate":
        return rows.T @ arg
    from .mdp import weighted_rows

    return weighted_rows(arg, rows)


def _worker_store(path: str) -> ChunkedMDP:
    """The store at ``path``, opened once per worker process."""
    if path not in _OPENED:
        _OPENED[path] = ChunkedMDP(path)
    return _OPENED[path]


class ChunkedMDP(ActionGridMixin):
    """A :class:`~fourier_sac.mdp.TabularMDP` whose transitions stay on disk.

    Has the attributes the solvers read (``n_states``, ``n_actions``, ``action_shape``,
    ``grid``, ``discount``, ``rewards``, ``initial``, ``nnz``) and the three passes, each
    done one block of :attr:`chunk_states` states at a time; every solver and analysis
    that takes a ``TabularMDP`` takes one. :meth:`to_memory` loads it whole.

    Parameters
    ----------
    path : path
        A store written by :func:`save_zarr`.
    executor : concurrent.futures.Executor, optional
        Run each pass (:meth:`expect_next`, :meth:`propagate`, :meth:`state_matrix`) as
        one task per block there (e.g. ``dask.distributed.Client(...).get_executor()``:
        the workers read their blocks from the store, which they must be able to reach at
        ``path``); by default the passes run here, block after block. The loops over
        :meth:`blocks` (soft policy iteration) always run here.

    Raises
    ------
    ValidationError
        If ``path`` is not such a store, is of another format version, or a chunk is
        missing or damaged (also when a pass reads it later).
    """

    is_sparse = True

    def __init__(self, path, *, executor=None):
        zarr = _zarr()
        self.executor = executor
        self.path = Path(path)
        if not self.path.is_dir():
            raise ValidationError(f"{self.path}: no such MDP store (a .zarr folder written by "
                                  "TabularMDP.save)")
        try:
            group = zarr.open_group(str(self.path), mode="r")
            attrs = dict(group.attrs)
            arrays = {name: group[name] for name in
                      ("indptr", "indices", "data", "rewards", "initial")}
        except Exception as exc:   # zarr raises many kinds for a folder of another kind
            raise ValidationError(f"{self.path}: not a fourier_sac MDP store "
                                  f"({type(exc).__name__}: {exc})") from None
        if attrs.get("format") != STORE_FORMAT:
            raise ValidationError(f"{self.path}: store format {attrs.get('format')!r}, "
                                  f"expected {STORE_FORMAT}")
        self._attrs = attrs
        self._arrays = arrays
        S, A = int(attrs["n_states"]), int(attrs["n_actions"])
        self.n_states, self.n_actions = S, A
        self.nnz = int(attrs["nnz"])
        self.chunk_states = int(attrs["chunk_states"])
        self.action_shape = tuple(int(a) for a in attrs["action_shape"])
        self.grid = str(attrs["grid"])
        self.discount = float(attrs["discount"])
        want = {"indptr": (S * A + 1,), "indices": (max(self.nnz, 1),),
                "data": (max(self.nnz, 1),), "rewards": (S, A), "initial": (S,)}
        for name, shape in want.items():
            if tuple(arrays[name].shape) != shape:
                raise ValidationError(f"{self.path}: array {name} has shape "
                                      f"{tuple(arrays[name].shape)}, expected {shape}")
        self._check_chunks_present()
        self.initial = self._read("initial", slice(None))
        # the (S*A + 1,) row pointers and the (S, A) rewards stay on disk (each as large as
        # the density): checked here one block at a time, read per block by the passes
        first, last = self._read("indptr", slice(0, 1)), self._read("indptr", slice(S * A, None))
        if first[0] != 0 or last[0] != self.nnz:
            raise ValidationError(f"{self.path}: its row pointers are damaged (not "
                                  f"increasing from 0 to nnz = {self.nnz})")
        for s0, s1 in self._ranges():
            self._row_pointers(s0, s1)
            self.reward_rows(s0, s1)
        if (self.initial < 0).any() or not np.isclose(self.initial.sum(), 1.0, atol=1e-9):
            raise ValidationError(f"{self.path}: initial is not a distribution")

    # ------------------------------------------------------------ integrity
    def _check_chunks_present(self) -> None:
        for name, arr in self._arrays.items():
            n_chunks = math.prod(math.ceil(s / c) for s, c in zip(arr.shape, arr.chunks,
                                                                   strict=True))
            have = getattr(arr, "nchunks_initialized", n_chunks)
            if have != n_chunks:
                raise ValidationError(f"{self.path}: array {name} has {have} of its "
                                      f"{n_chunks} chunks on disk (the store is truncated)")

    @property
    def rewards(self) -> np.ndarray:
        """The rewards, (S, A), read-only, read whole from the store at each access (the
        solvers read them per block, :meth:`reward_rows`; hold the array when using it
        often)."""
        out = np.concatenate([self.reward_rows(s0, s1) for s0, s1 in self._ranges()])
        out.flags.writeable = False      # a copy: writing to it would change nothing
        return out

    def reward_rows(self, s0: int, s1: int) -> np.ndarray:
        """The rewards of states ``s0 .. s1 - 1``, (s1 - s0, A), checked finite."""
        r = self._read("rewards", slice(s0, s1))
        if not np.isfinite(r).all():
            raise ValidationError(f"{self.path}: rewards are not all finite (states "
                                  f"{s0}..{s1 - 1})")
        return r

    def _row_pointers(self, s0: int, s1: int) -> np.ndarray:
        """The row pointers of states ``s0 .. s1 - 1``, (A (s1 - s0) + 1,), checked
        nondecreasing within ``[0, nnz]`` (neighbouring blocks share their end, so the
        blocks' checks make the whole array's)."""
        A = self.n_actions
        ptr = self._read("indptr", slice(s0 * A, s1 * A + 1))
        if ptr[0] < 0 or ptr[-1] > self.nnz or (np.diff(ptr) < 0).any():
            raise ValidationError(f"{self.path}: its row pointers are damaged (not "
                                  f"increasing from 0 to nnz = {self.nnz})")
        return ptr

    def _read(self, name: str, sel) -> np.ndarray:
        try:
            return np.asarray(self._arrays[name][sel])
        except Exception as exc:   # checksum or decompression failure of a damaged chunk
            raise ValidationError(f"{self.path}: array {name} is damaged on disk "
                                  f"({type(exc).__name__}: {exc})") from None

    def __reduce__(self):
        # a worker process reopens the store from its path (the arrays stay on disk)
        return (type(self), (str(self.path),))

    def _ranges(self):
        return [(s0, min(self.n_states, s0 + self.chunk_states))
                for s0 in range(0, self.n_states, self.chunk_states)]

    def _map(self, kind: str, args):
        """Each block's share of a pass, in block order: computed here one at a time (a
        generator), or as executor tasks, at most :data:`IN_FLIGHT_BLOCKS` at once (so
        the blocks' arguments, made lazily, and results are bounded too)."""
        if self.executor is None:
            return (_block_pass_local(self, s0, s1, kind, a)
                    for (s0, s1), a in zip(self._ranges(), args, strict=True))
        return self._map_executor(kind, args)

    def _map_executor(self, kind: str, args):
        path, pending = str(self.path.resolve()), deque()
        for (s0, s1), a in zip(self._ranges(), args, strict=True):
            pending.append(self.executor.submit(_block_pass, path, s0, s1, kind, a))
            if len(pending) >= IN_FLIGHT_BLOCKS:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()

    def fingerprint(self) -> str:
        """sha1 (16 hex digits) of the store's metadata and of the CRC32C that ends every
        chunk (a checksum of its content), without reading the chunks."""
        return store_fingerprint(self.path)

    def __repr__(self) -> str:
        return (f"ChunkedMDP(n_states={self.n_states}, n_actions={self.n_actions}, "
                f"nnz={self.nnz}, chunk_states={self.chunk_states}, path='{self.path}')")

    # --------------------------------------------------------------- blocks
    def blocks(self) -> Iterator[tuple[int, int, sp.csr_matrix]]:
        """``(s0, s1, rows)`` for each block of states: ``rows`` is the CSR matrix of the
        rows ``s0*A .. s1*A - 1`` of the ``(S*A, S)`` transitions, checked (entries in
        ``[0, 1]``, columns in range, rows summing to 1)."""
        for s0, s1 in self._ranges():
            yield s0, s1, self._block(s0, s1)

    def _block(self, s0: int, s1: int) -> sp.csr_matrix:
        """The checked CSR rows of states ``s0 .. s1 - 1`` (see :meth:`blocks`)."""
        S, A = self.n_states, self.n_actions
        ptr = self._row_pointers(s0, s1)
        lo, hi = int(ptr[0]), int(ptr[-1])
        indices = self._read("indices", slice(lo, hi)) if hi > lo else np.zeros(0, int)
        data = self._read("data", slice(lo, hi)) if hi > lo else np.zeros(0)
        ptr = ptr - lo
        if ((indices < 0) | (indices >= S)).any() or not np.isfinite(data).all() \
                or (data < 0).any():
            raise ValidationError(f"{self.path}: the transitions of states {s0}..{s1 - 1} "
                                  "are damaged (entries out of range)")
        rows = sp.csr_matrix((data, indices, ptr), shape=((s1 - s0) * A, S))
        sums = np.asarray(rows.sum(axis=1)).ravel()
        if not np.allclose(sums, 1.0, atol=1e-8):
            k = int(np.argmax(np.abs(sums - 1.0)))
            raise ValidationError(f"{self.path}: transitions of state {s0 + k // A}, "
                                  f"action {k % A} sum to {sums[k]:.6g}, expected 1 "
                                  "(the store is damaged)")
        return rows

    # ------------------------------------------------- the streaming passes
    def state_ranges(self) -> list[tuple[int, int]]:
        """The blocks of states ``(s0, s1)`` the passes go through, in order."""
        return self._ranges()

    def expect_next(self, values: np.ndarray, reduce=None) -> np.ndarray:
        """``E[values(s') | s, a]``, (S,) or (S, m) -> (S, A) or (S, A, m), block by block;
        with ``reduce(s0, s1, e)`` the blocks' reductions stacked instead (see
        :meth:`TabularMDP.expect_next`), so no ``(S, A)`` array is formed."""
        values = np.asarray(values, dtype=float)
        A = self.n_actions
        parts = self._map("expect", [values] * len(self._ranges()))
        if reduce is not None:
            return np.concatenate([reduce(s0, s1, e.reshape((s1 - s0, A) + values.shape[1:]))
                                   for (s0, s1), e in zip(self._ranges(), parts,
                                                          strict=True)])
        out = np.concatenate(list(parts))
        return out.reshape((self.n_states, A) + values.shape[1:])

    def propagate(self, weights: np.ndarray) -> np.ndarray:
        """``u(s') = sum_{s,a} weights[s, a] p(s'|s, a)``, the adjoint of
        :meth:`expect_next`: (S, A[, m]) -> (S[, m])."""
        w = np.asarray(weights, dtype=float)
        S, A = self.n_states, self.n_actions
        flat = w.reshape((S * A,) + w.shape[2:])
        out = np.zeros((S,) + w.shape[2:])
        for part in self._map("propagate", [flat[s0 * A:s1 * A] for s0, s1 in self._ranges()]):
            out += part
        return out

    def state_matrix(self, weights) -> sp.csr_matrix:
        """``W[s, s'] = sum_a weights[s, a] p(s'|s, a)``; stacked weights ``(m, S, A)``
        give the ``(m*S, S)`` stack, as :meth:`TabularMDP.state_matrix`. Weights given as
        a function ``weights(s0, s1) -> (s1 - s0, A)`` are made one block at a time."""
        S, A = self.n_states, self.n_actions
        ranges = self._ranges()
        if callable(weights):
            m = 1
            blocks = (np.asarray(weights(s0, s1), dtype=float).reshape(1, s1 - s0, A)
                      for s0, s1 in ranges)
        else:
            w = np.asarray(weights, dtype=float).reshape(-1, S, A)
            m = w.shape[0]
            blocks = (w[:, s0:s1] for s0, s1 in ranges)
        outs = list(self._map("state", blocks))
        parts = [out[j * (s1 - s0):(j + 1) * (s1 - s0)]
                 for j in range(m) for (s0, s1), out in zip(ranges, outs, strict=True)]
        return sp.vstack(parts, format="csr")

    # ----------------------------------------------------------- conversion
    @property
    def flat_transitions(self) -> sp.csr_matrix:
        """The whole ``(S*A, S)`` matrix, read into memory (small stores only)."""
        return sp.vstack([rows for _, _, rows in self.blocks()], format="csr")

    def to_memory(self):
        """The :class:`~fourier_sac.mdp.TabularMDP` of this store (all in memory)."""
        from .mdp import TabularMDP

        return TabularMDP(self.flat_transitions, self.rewards, self.discount,
                          initial=self.initial, grid=self.grid, action_shape=self.action_shape)

    def to_dense(self, *args, **kwargs):
        """The in-memory MDP with dense transitions (:meth:`TabularMDP.to_dense`)."""
        return self.to_memory().to_dense(*args, **kwargs)
