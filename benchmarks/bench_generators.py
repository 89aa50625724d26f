"""Benchmark of Garnet generation (issue: analyses at the speed of the solve, item 3).

Run by hand, one BLAS thread::

    OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 python benchmarks/bench_generators.py [--states 100000]

``fs.garnet(S, A, 5, sparse=True)`` (transitions smooth along the action axis, the
default bandwidth) against two floors measured in the same run: ``floor_random``, what a
generator of independent rows of a sparse ``S*A x S`` transition matrix with 5
successors per state does (draw ``S*A*5`` random numbers, normalise them per row,
assemble the CSR arrays, no validation), and ``floor_write``, one pass that only writes
the CSR arrays (constant probabilities). Target: at most 5x at ``S = 10^5``, ``A = 256``.
Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import scipy.sparse as sp

import fourier_sac as fs


def floor(S: int, A: int, k: int, random: bool = True) -> sp.csr_matrix:
    rng = np.random.default_rng(0)
    if random:
        p = rng.random((S * A, k))
        p /= p.sum(axis=1, keepdims=True)
    else:
        p = np.full((S * A, k), 1.0 / k)
    succ = np.sort(rng.integers(0, S, (S, k)), axis=1).astype(np.int32)
    indices = np.broadcast_to(succ[:, None, :], (S, A, k)).ravel()
    indptr = np.arange(0, S * A * k + 1, k, dtype=np.int32)
    return sp.csr_matrix((p.ravel(), indices, indptr), shape=(S * A, S))


def best_of(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=100_000)
    ap.add_argument("--actions", type=int, default=256)
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args(argv)
    S, A, k = args.states, args.actions, 5
    t_random = best_of(lambda: floor(S, A, k), args.repeat)
    t_write = best_of(lambda: floor(S, A, k, random=False), args.repeat)
    t_garnet = best_of(lambda: fs.garnet(S, A, k, sparse=True, rng=0), args.repeat)
    report = dict(S=S, A=A, n_successors=k, nnz=S * A * k, floor_random_s=t_random,
                  floor_write_s=t_write, garnet_s=t_garnet,
                  ratio_to_floor_random=t_garnet / t_random,
                  ratio_to_floor_write=t_garnet / t_write, target_ratio=5.0)
    print(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
