"""Benchmark of the reward-noise gains (issue: analyses at the speed of the solve, item 4).

Run by hand, one BLAS thread::

    OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 python benchmarks/bench_noise.py [--states 2000 10000]

For a sparse 5-successor Garnet with 64 actions, a DFT basis (cutoff 2, max frequency 6),
the Boltzmann policy of the rewards at temperature 0.3 and Ornstein-Uhlenbeck noise of
length 0.2, on-policy: the time of the exact gains (:func:`fourier_sac.noise_gain`, the
structured route) and of the stochastic trace estimate (:func:`fourier_sac.noise_monte_carlo`
with ``--probes`` Gaussian probes: Hutchinson's estimator of ``tr(E J Sigma J^T E^T)`` in the
whitened space, each probe one application of the linear map), its standard errors and
the z-scores of its four gains against the exact ones; the exact gains are timed with each
``--threads`` count (blocks of the ``S`` solves on threads; the other timings use one BLAS
thread). Targets: exact under 60 s and the estimate under 5 s at ``S = 10^4``, agreeing
within its error. Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import time

import fourier_sac as fs


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, nargs="+", default=[2000, 10000])
    ap.add_argument("--probes", type=int, default=32)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2],
                    help="time the exact gains with each of these thread counts")
    ap.add_argument("--skip-exact-above", type=int, default=10**9,
                    help="do not time the exact gains above this many states")
    args = ap.parse_args(argv)
    report = []
    for S in args.states:
        mdp = fs.garnet(S, 64, 5, sparse=True, rng=0)
        basis = fs.FourierBasis(64, 2, 6)
        pi = fs.boltzmann_policy(mdp.rewards, 0.3)
        row = dict(S=S, A=64, K=basis.n_columns, probes=args.probes)
        t0 = time.perf_counter()
        mc = fs.noise_monte_carlo(mdp, pi, basis, "classic", 0.2, n_samples=args.probes,
                                  rng=0)
        row["estimate_s"] = time.perf_counter() - t0
        row["estimate"] = {f: getattr(mc, f) for f in fs.analysis.noise.GAIN_FIELDS}
        row["standard_error"] = {f: getattr(mc, f + "_se") for f in fs.analysis.noise.GAIN_FIELDS}
        if S <= args.skip_exact_above:
            for threads in args.threads:
                t0 = time.perf_counter()
                exact = fs.noise_gain(mdp, pi, basis, "classic", 0.2, threads=threads)
                row[f"exact_s_threads_{threads}"] = time.perf_counter() - t0
            row["exact"] = {f: getattr(exact, f) for f in fs.analysis.noise.GAIN_FIELDS}
            row["zscores"] = mc.zscores(exact)
        report.append(row)
        print(json.dumps(row, default=float), flush=True)
    return report


if __name__ == "__main__":
    main()
