"""Benchmark of the core solvers (issue: core, "Performance").

Run by hand, one BLAS thread (two cores under load make threaded BLAS erratic)::

    OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 python benchmarks/bench_core.py [--states 10000]

Reports, measured in the same run:

1. At ``S = 10 000``, ``A = 128``, DFT basis cutoff 2 / max frequency 8 (17 columns), 5
   successors, sparse transitions, discount 0.99, on-policy stationary density: the time of
   ``exact_soft_q`` and of the classic and band-limited ``solve_fixed_point`` (density
   included) as ratios to a baseline of one pass over the transitions plus one Krylov
   solve of a tabular policy evaluation (BiCGSTAB, the toolkit's first Krylov method:
   the faster of scipy's and the toolkit's own, so that a faster Krylov method speeds
   the baseline too; the ratio to a GMRES baseline is also given); every ``FixedPoint``
   metric together (the solve, ``omega_lowres``, ``coupling_norm``, ``radius``) as a
   ratio to the same baseline, and each metric's own time; the peak traced memory. Each
   time is the best of ``--repeat``, all of them timed in rounds, one of each per round
   (:func:`interleaved`).
2. At ``S = 200``, ``A = 64``: the speed-up over the dense reference (explicit ``P_pi``,
   ``Phi``, ``numpy.linalg.solve``).
3. Against QuantEcon's ``DiscreteDP.evaluate_policy`` (sparse) at ``S = 10 000``: the
   ratio for exact evaluation of a deterministic policy.
"""

from __future__ import annotations

import argparse
import json
import time
import tracemalloc

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

import fourier_sac as fs


def best_of(fn, repeat=3):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def baseline(mdp, pi, krylov: str):
    """One pass over the transitions (``P_pi``, scipy CSR) plus one Krylov policy evaluation."""
    Ppi = mdp.state_matrix(pi)
    r = (pi * mdp.rewards).sum(1)
    A = sp.identity(mdp.n_states, format="csr") - mdp.discount * Ppi
    if krylov == "gmres":  # scipy's default restart length
        v, info = spla.gmres(A, r, rtol=1e-12, atol=0.0, restart=20, maxiter=100)
    elif krylov == "toolkit":   # the toolkit's own BiCGSTAB (LinearSystem), true residual
        return fs._linalg.LinearSystem(A, "floor", tol=1e-12).solve(r)
    else:
        v, info = spla.bicgstab(A, r, rtol=1e-12, atol=0.0, maxiter=2000)
    assert info == 0
    return v


def interleaved(fns: dict, repeat: int) -> dict:
    """The best of ``repeat`` wall times of each callable, timed in rounds (one call of each
    per round): this machine's speed drifts over seconds (the same solve took 101 and 155
    ms in two runs a minute apart), so every ratio compares times taken side by side."""
    best = dict.fromkeys(fns, np.inf)
    for _ in range(repeat):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            out = fn()
            elapsed = out if isinstance(out, Seconds) else time.perf_counter() - t0
            best[name] = min(best[name], elapsed)
    return best


class Seconds(float):
    """What a callable given to :func:`interleaved` returns to time a part of itself."""


def large(S: int, A: int, repeat: int):
    mdp = fs.garnet(S, A, 5, discount=0.99, sparse=True, rng=0)
    basis = fs.FourierBasis(A, cutoff=2, max_frequency=8, kind="dft")
    pi = fs.boltzmann_policy(mdp.rewards, 0.3)
    fc = fs.solve_fixed_point(mdp, pi, basis, 0.3, "classic")
    fb = fs.solve_fixed_point(mdp, pi, basis, 0.3, "bandlimited")

    def solve(target):
        fs.solve_fixed_point(mdp, pi, basis, 0.3, target)

    def all_metrics(target):  # every FixedPoint metric (issue 9, target 2: within 10x)
        fp = fs.solve_fixed_point(mdp, pi, basis, 0.3, target)
        fp.omega_lowres, fp.coupling_norm, fp.radius  # noqa: B018

    def one(target, name):    # one metric of a fresh fixed point, timed alone
        fp = fs.solve_fixed_point(mdp, pi, basis, 0.3, target)
        t0 = time.perf_counter()
        getattr(fp, name)
        return Seconds(time.perf_counter() - t0)

    fns = {"gmres": lambda: baseline(mdp, pi, "gmres"),
           "scipy": lambda: baseline(mdp, pi, "bicgstab"),
           "own": lambda: baseline(mdp, pi, "toolkit"),
           "q": lambda: fs.exact_soft_q(mdp, pi, 0.3),
           "classic": lambda: solve("classic"), "bandlimited": lambda: solve("bandlimited"),
           "low": lambda: fs.solve_fixed_point(mdp, pi, basis, 0.3, "bandlimited").omega_lowres}
    metric_names = ("omega_lowres", "coupling_norm", "radius")
    for target in ("classic", "bandlimited"):
        fns[f"all_{target}"] = lambda t=target: all_metrics(t)
        for name in metric_names:
            fns[f"{target}_{name}"] = lambda t=target, m=name: one(t, m)
    best = interleaved(fns, repeat)
    t_gm, t_scipy, t_own = best["gmres"], best["scipy"], best["own"]
    # the floor is the faster of the two BiCGSTABs: a faster Krylov method inside the
    # toolkit speeds the floor as much as the solves
    t_base = min(t_scipy, t_own)
    t_q, t_c, t_b, t_low = best["q"], best["classic"], best["bandlimited"], best["low"]
    metrics = {target: dict(all_metrics_s=best[f"all_{target}"],
                            all_metrics_ratio=best[f"all_{target}"] / t_base,
                            **{f"{name}_s": best[f"{target}_{name}"] for name in metric_names})
               for target in ("classic", "bandlimited")}
    tracemalloc.start()
    fs.solve_fixed_point(mdp, pi, basis, 0.3, "bandlimited")
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return dict(
        S=S, A=A, K=basis.n_columns, nnz=mdp.nnz,
        baseline_s=t_base, baseline_scipy_bicgstab_s=t_scipy,
        baseline_toolkit_bicgstab_s=t_own,
        baseline_gmres_s=t_gm, exact_soft_q_s=t_q,
        classic_s=t_c, bandlimited_s=t_b, bandlimited_with_lowres_s=t_low,
        exact_ratio=t_q / t_base, classic_ratio=t_c / t_base, bandlimited_ratio=t_b / t_base,
        bandlimited_with_lowres_ratio=t_low / t_base,
        classic_ratio_vs_gmres_baseline=t_c / t_gm,
        peak_traced_MB=peak / 1e6, classic_residual=fc.residual,
        bandlimited_residual=fb.residual, solver=fc.solve_info.method,
        all_metrics=metrics,
    ), mdp


def quantecon_ratio(mdp, repeat: int):
    try:
        from quantecon.markov import DiscreteDP
    except ImportError:
        return None
    S, A = mdp.n_states, mdp.n_actions
    s_idx = np.repeat(np.arange(S), A)
    a_idx = np.tile(np.arange(A), S)
    ddp = DiscreteDP(mdp.rewards.ravel(), mdp.flat_transitions, mdp.discount, s_idx, a_idx)
    sigma = mdp.rewards.argmax(1)
    pi = np.zeros((S, A))
    pi[np.arange(S), sigma] = 1.0
    t_qe, v_qe = best_of(lambda: ddp.evaluate_policy(sigma), 1)
    t_fs, v_fs = best_of(lambda: fs.exact_soft_v(mdp, pi, 0.0), repeat)
    return dict(quantecon_s=t_qe, fourier_sac_s=t_fs, speedup=t_qe / t_fs,
                max_abs_diff=float(np.abs(v_qe - v_fs).max()))


def dense_reference(S: int, A: int):
    mdp = fs.garnet(S, A, 5, discount=0.99, sparse=False, rng=1)
    basis = fs.FourierBasis(A, cutoff=2, max_frequency=8, kind="dft")
    pi = fs.boltzmann_policy(mdp.rewards, 0.3)
    out = {}
    for target in ("classic", "bandlimited"):
        t_fast, fp = best_of(lambda t=target: fs.solve_fixed_point(mdp, pi, basis, 0.3, t), 3)
        t0 = time.perf_counter()
        blk = fs.projected_blocks(mdp, pi, basis, 0.3, target)
        omega = fs.dense_fixed_point(blk)
        t_dense = time.perf_counter() - t0
        out[target] = dict(structured_s=t_fast, dense_s=t_dense, speedup=t_dense / t_fast,
                           max_abs_diff=float(np.abs(omega - fp.omega).max()))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=10_000)
    ap.add_argument("--actions", type=int, default=128)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skip-dense", action="store_true")
    ap.add_argument("--skip-quantecon", action="store_true")
    args = ap.parse_args(argv)
    res, mdp = large(args.states, args.actions, args.repeat)
    report = {"large": res}
    if not args.skip_quantecon:
        report["quantecon"] = quantecon_ratio(mdp, args.repeat)
    if not args.skip_dense:
        report["dense_reference_S200_A64"] = dense_reference(200, 64)
    print(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
