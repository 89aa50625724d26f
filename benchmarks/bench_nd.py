"""Benchmark of the solvers on a product action grid (issue: N-D action grids, "Performance").

Run by hand, one BLAS thread::

    OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 python benchmarks/bench_nd.py [--repeat 3]

At ``S = 2000``, ``A = 16 x 16 = 256``, a 5-successor Garnet whose transitions are smooth
along both action axes, discount 0.99, sparse transitions, the box band
(``band="max"``) with cutoff 2 and max frequency 4 (81 columns, 25 low), on-policy
stationary density: the time of the classic and band-limited ``solve_fixed_point``
(density included) as ratios to a floor measured in the same run, one pass over the
transitions (``P_pi``) plus one Krylov (BiCGSTAB) policy evaluation. The target is at
most 5x. Prints JSON.
"""

from __future__ import annotations

import argparse
import json

from bench_core import baseline, best_of  # the same floor and timer as the core benchmark

import fourier_sac as fs


def floor(mdp, pi):
    """One pass over the transitions plus one BiCGSTAB policy evaluation (bench_core's)."""
    return baseline(mdp, pi, "bicgstab")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=2000)
    ap.add_argument("--side", type=int, default=16, help="actions per axis (2 axes)")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    shape = (args.side, args.side)
    mdp = fs.garnet(args.states, shape, 5, discount=0.99, sparse=True, rng=0)
    basis = fs.FourierBasis(shape, cutoff=2, max_frequency=4, band="max")
    pi = fs.boltzmann_policy(mdp.rewards, 0.3)
    t_floor, _ = best_of(lambda: floor(mdp, pi), args.repeat)
    report = dict(S=mdp.n_states, action_shape=list(shape), K=basis.n_columns,
                  n_low=basis.n_low, nnz=mdp.nnz, floor_s=t_floor)
    for target in ("classic", "bandlimited"):
        t, fp = best_of(lambda t=target: fs.solve_fixed_point(mdp, pi, basis, 0.3, t),
                        args.repeat)
        report[f"{target}_s"] = t
        report[f"{target}_ratio"] = t / t_floor
        report[f"{target}_residual"] = fp.residual
        report[f"{target}_solver"] = fp.solve_info.method
    report["target_ratio"] = 5.0
    report["within_target"] = bool(max(report["classic_ratio"],
                                       report["bandlimited_ratio"]) <= 5.0)
    print(json.dumps(report, indent=2, default=float))
    return report


if __name__ == "__main__":
    main()
