"""Benchmark of the batched Gram-block Cholesky: ``fourier_sac._batched`` against NumPy.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_batched.py [--sizes 200 1000 3000 10000]
        [--columns 5 9 17 33 81] [--repeat 5]

The projected fixed point factorises one ``K x K`` Gram block ``V_s`` per state and
solves ``V_s x_s = m_s`` with it (and, for the low-resolution system, the leading
``L x L`` block with the same factor). Compared, for each ``(S, K)``:

``_batched``
    :func:`~fourier_sac._batched.cholesky_t` on the state-last stack ``(K, K, S)`` (a
    loop over the ``K`` columns, vectorised over the states) and
    :func:`~fourier_sac._batched.cho_solve_t` (two triangular sweeps over ``K``); from
    ``K = GRAM_STATE_MAJOR_MIN`` (64) on, the state-major stack that ``gram_blocks_t``
    then gives, one LAPACK ``potrf`` / ``potrs`` per state.
``numpy``
    ``np.linalg.cholesky`` on the state-first stack ``(S, K, K)`` (one LAPACK ``potrf``
    per block), then the two triangular systems with ``np.linalg.solve`` (batched LU on
    the factor and its transpose: NumPy has no batched triangular solve).
``numpy solve``
    ``np.linalg.solve(V, m)`` directly (batched LU, no factor kept for a second solve).

Times are the best of ``--repeat`` runs, in milliseconds, without the layout change
between ``(K, K, S)`` and ``(S, K, K)`` (each method gets its own layout, prepared
outside the timer). ``ratio`` is numpy's time over ``_batched``'s: above 1, ``_batched``
is faster. Run with one BLAS thread, as the toolkit's CLI and tests do.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from fourier_sac._batched import cho_solve_t, cholesky_t, gram_blocks_t  # noqa: E402


def _best(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return 1e3 * best


def _problem(S: int, K: int, seed: int = 0):
    """Gram blocks of a random density on an orthonormal-ish basis of ``K`` columns."""
    rng = np.random.default_rng(seed)
    A = max(2 * K, 16)
    phi = np.linalg.qr(rng.standard_normal((A, K)))[0]
    n = rng.random((S, A)) + 0.05
    n /= n.sum()
    Vt = gram_blocks_t(n, phi)  # (K, K, S)
    m = rng.standard_normal((K, S))
    return Vt, m


def _numpy_cho_solve(L: np.ndarray, b: np.ndarray) -> np.ndarray:
    y = np.linalg.solve(L, b)
    return np.linalg.solve(np.swapaxes(L, -1, -2), y)


def bench(S: int, K: int, repeat: int) -> dict:
    Vt, m = _problem(S, K)
    V = np.ascontiguousarray(np.moveaxis(Vt, -1, 0))  # (S, K, K)
    mb = np.ascontiguousarray(m.T)[..., None]  # (S, K, 1)

    Lt, _ = cholesky_t(Vt)
    Ln = np.linalg.cholesky(V)
    x_ref = cho_solve_t(Lt, m).T
    x_np = _numpy_cho_solve(Ln, mb)[..., 0]
    scale = np.abs(x_ref).max()
    assert np.abs(x_np - x_ref).max() <= 1e-8 * scale, "numpy and _batched disagree"

    t_fac = _best(lambda: cholesky_t(Vt), repeat)
    t_sol = _best(lambda: cho_solve_t(Lt, m), repeat)
    t_fac_np = _best(lambda: np.linalg.cholesky(V), repeat)
    t_sol_np = _best(lambda: _numpy_cho_solve(Ln, mb), repeat)
    t_lu = _best(lambda: np.linalg.solve(V, mb), repeat)
    ours = t_fac + t_sol
    return dict(S=S, K=K, batched_factor=t_fac, batched_solve=t_sol, batched=ours,
                numpy_factor=t_fac_np, numpy_solve=t_sol_np, numpy=t_fac_np + t_sol_np,
                numpy_lu=t_lu, ratio_factor=t_fac_np / t_fac,
                ratio=(t_fac_np + t_sol_np) / ours, ratio_lu=t_lu / ours)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[200, 1000, 3000, 10_000])
    ap.add_argument("--columns", type=int, nargs="+", default=[5, 9, 17, 33, 81])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--max-bytes", type=float, default=2e9,
                    help="skip sizes whose (S, K, K) stack exceeds this (several copies live)")
    args = ap.parse_args(argv)
    print(f"numpy {np.__version__}, OPENBLAS_NUM_THREADS={os.environ['OPENBLAS_NUM_THREADS']}; "
          f"times in ms (best of {args.repeat}); ratio = numpy / _batched (> 1: _batched faster)")
    head = (f"{'S':>6} {'K':>3} | {'_batched':>9} {'(factor':>8} {'solve)':>7} | {'numpy':>9} "
            f"{'(factor':>8} {'solve)':>7} | {'np.solve':>9} | {'ratio':>6} {'factor':>6} "
            f"{'lu':>6}")
    print(head)
    print("-" * len(head))
    for S in args.sizes:
        for K in args.columns:
            if 8.0 * S * K * K > args.max_bytes:
                print(f"{S:>6} {K:>3} | skipped (over --max-bytes)")
                continue
            r = bench(S, K, args.repeat)
            print(f"{S:>6} {K:>3} | {r['batched']:>9.2f} {r['batched_factor']:>8.2f} "
                  f"{r['batched_solve']:>7.2f} | {r['numpy']:>9.2f} {r['numpy_factor']:>8.2f} "
                  f"{r['numpy_solve']:>7.2f} | {r['numpy_lu']:>9.2f} | {r['ratio']:>6.2f} "
                  f"{r['ratio_factor']:>6.2f} {r['ratio_lu']:>6.2f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
