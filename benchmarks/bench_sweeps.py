"""Benchmark of the coupling sweep (issue: analyses, "Performance").

    OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 python benchmarks/bench_sweeps.py

A temperature sweep of 100 points on ``S = 200``, ``A = 64``, 17 basis columns, both
targets, the soft-optimal Boltzmann policy at each temperature, with 1 and 2 worker
processes; then the time per point as ``S`` grows to 10 000 (sparse transitions). At each
size the serial time per point is also given as a ratio to its floor (issue 9, target 1:
at most 2x), what a point cannot avoid: the soft-optimal policy, the exact soft ``Q^pi``
and one ``solve_fixed_point`` per target, timed in the same run; for all columns and for
``metrics=["coupling_norm"]``; each of these floor and sweep times is the best of
``--repeat`` runs (the 1- and 2-worker times of the 100-point sweep are single runs).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import fourier_sac as fs


def timed_sweep(mdp, basis, temps, workers):
    t0 = time.perf_counter()
    df = fs.coupling_sweep(mdp, basis, temperatures=temps, workers=workers, progress=False)
    return time.perf_counter() - t0, df


def floor_per_point(mdp, basis, temps):
    """Seconds per point of what a sweep point cannot avoid."""
    t0 = time.perf_counter()
    for T in temps:
        pi = fs.soft_value_iteration(mdp, T).policy
        fs.exact_soft_q(mdp, pi, T)
        for target in ("classic", "bandlimited"):
            try:
                fs.solve_fixed_point(mdp, pi, basis, T, target)
            except fs.SingularSystemError:
                pass
    return (time.perf_counter() - t0) / len(temps)


def ratios(mdp, basis, temps, repeat=1):
    """The floor and the two sweeps per point, each the best of ``repeat`` runs (timings on
    a shared 2-core machine vary by 20-40 % from one run to the next)."""
    floor = min(floor_per_point(mdp, basis, temps) for _ in range(repeat))
    t_all = min(timed_sweep(mdp, basis, temps, 1)[0] for _ in range(repeat))

    def coupling_only():
        t0 = time.perf_counter()
        fs.coupling_sweep(mdp, basis, temperatures=temps, workers=1, progress=False,
                          metrics=["coupling_norm"])
        return time.perf_counter() - t0

    t_one = min(coupling_only() for _ in range(repeat))
    return dict(floor_s_per_point=floor, all_columns_s_per_point=t_all / len(temps),
                all_columns_ratio=t_all / len(temps) / floor,
                coupling_norm_only_ratio=t_one / len(temps) / floor, repeat=repeat)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=100)
    ap.add_argument("--sizes", type=int, nargs="*", default=[200, 1000, 3000, 10_000])
    ap.add_argument("--repeat", type=int, default=3,
                    help="best of this many runs for each floor and sweep time")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error(f"--repeat must be at least 1, got {args.repeat}")
    mdp = fs.garnet(200, 64, 5, discount=0.9, rng=0)
    basis = fs.FourierBasis(64, cutoff=2, max_frequency=8)
    temps = np.geomspace(0.03, 30.0, args.points)
    report = {"S200": {}}
    for workers in (1, 2):
        t, df = timed_sweep(mdp, basis, temps, workers)
        report["S200"][f"workers_{workers}_s"] = t
        report["S200"]["rows"] = len(df)
        report["S200"]["singular_rows"] = int(df.singular.sum())
    report["S200"]["speedup_2_workers"] = (report["S200"]["workers_1_s"]
                                           / report["S200"]["workers_2_s"])
    report["S200"].update(ratios(mdp, basis, temps, args.repeat))
    report["scaling"] = {}
    for S in args.sizes:
        m = fs.garnet(S, 64, 5, discount=0.9, rng=0, sparse=S > 500)
        few = np.geomspace(0.1, 10.0, 4)
        report["scaling"][S] = ratios(m, basis, few, args.repeat)
    print(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
