"""Benchmarks of the deep SAC runner (run by hand).

Speed: environment steps per second during training (after the warm-up), plain SAC
against the band-limited target with K = 2, 3, 4, on one thread, with the overhead ratio
filtered / plain. The target: K = 3 costs at most 1.3x plain on Pendulum-v1 with the
standard 256x2 network.

    OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 python benchmarks/bench_deep.py speed

Comparison: the paper's statistics over 10 seeds on Pendulum-v1, plain against
band-limited, without and with the self-correlated reward noise (resumable; results in
``--out``).

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_deep.py compare --out /tmp/deep-compare
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import time

import pandas as pd

from fourier_sac.deep import (
    Trainer,
    compare_variants,
    plot_learning_curves,
    preset,
    run_experiments,
    run_statistics,
)
from fourier_sac.deep.config import paper_filter_taps


def steps_per_second(cfg, measure: int) -> tuple[float, float]:
    """Training steps per CPU second and per wall second over ``measure`` steps after the
    warm-up.

    On one thread the process CPU time is the robust figure on a shared machine: it
    does not count the time the process waits for a core.
    """
    trainer = Trainer(cfg.replace(steps=cfg.learning_starts + 200 + measure))
    trainer.run(until=cfg.learning_starts + 200)  # warm-up, first updates, allocations
    c, t = time.process_time(), time.perf_counter()
    trainer.run()
    return measure / (time.process_time() - c), measure / (time.perf_counter() - t)


def speed(envs: list[str], measure: int, repeats: int) -> pd.DataFrame:
    rows = []
    for env in envs:
        for label, base in (("fast (64x2, batch 128)", preset("fast", env=env)),
                            ("standard (256x2, batch 256)", preset("standard", env=env))):
            base = base.replace(learning_starts=1000, torch_threads=1, seed=0)
            best, wall = {}, {}
            for _ in range(repeats):  # interleaved, best of: other load on the machine
                for K in (0, 2, 3, 4):
                    cpu, w = steps_per_second(base.replace(filter_taps=K), measure)
                    best[K] = max(best.get(K, 0.0), cpu)
                    wall[K] = max(wall.get(K, 0.0), w)
            for K, sps in best.items():
                rows.append(dict(env=env, network=label, filter_taps=K,
                                 steps_per_cpu_s=sps, overhead=best[0] / sps,
                                 steps_per_wall_s=wall[K], wall_overhead=wall[0] / wall[K]))
                print(f"{env:14s} {label:28s} K={K}  {sps:7.1f} steps/CPU-s  "
                      f"x{best[0] / sps:.2f}   ({wall[K]:.1f} steps/wall-s)", flush=True)
    return pd.DataFrame(rows)


def compare(out: str, seeds: int, steps: int, workers: int) -> None:
    env = "Pendulum-v1"
    K = paper_filter_taps(env)
    base = preset("fast", env=env, steps=steps, eval_every=1000, eval_episodes=5,
                  checkpoint_every=2000, progress_every=0)
    noise = dict(reward_noise=2.0, noise_grid=9, noise_length=0.5, noise_theta=0.1)
    variants = {
        "plain": base,
        f"bandlimited-K{K}": base.replace(filter_taps=K),
        "plain+noise": base.replace(**noise),
        f"bandlimited-K{K}+noise": base.replace(filter_taps=K, **noise),
    }
    df = run_experiments(variants, seeds=range(seeds), out=out, max_workers=workers)
    df.to_csv(os.path.join(out, "all_metrics.csv"), index=False)
    for column in ("eval_return", "episode_return"):
        stats = run_statistics(df, column=column)
        for statistic in ("mean_return", "max_return"):
            for plain, filt in (("plain", f"bandlimited-K{K}"),
                                ("plain+noise", f"bandlimited-K{K}+noise")):
                table = compare_variants(stats[stats.variant.isin([plain, filt])], plain,
                                         statistic)
                print(f"\n{column} / {statistic}:")
                print(table.to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    plot_learning_curves(df, os.path.join(out, "curves.png"), column="eval_return", window=1)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="what", required=True)
    s = sub.add_parser("speed")
    s.add_argument("--measure", type=int, default=2000, help="timed steps per setting")
    s.add_argument("--repeats", type=int, default=2)
    s.add_argument("--env", action="append", help="default: Pendulum-v1 (+ Hopper-v5 "
                   "when mujoco is installed)")
    c = sub.add_parser("compare")
    c.add_argument("--out", required=True)
    c.add_argument("--seeds", type=int, default=10)
    c.add_argument("--steps", type=int, default=10_000)
    c.add_argument("--workers", type=int, default=2)
    args = p.parse_args(argv)
    if args.what == "speed":
        envs = args.env or (["Pendulum-v1"]
                            + (["Hopper-v5"] if importlib.util.find_spec("mujoco") else []))
        table = speed(envs, args.measure, args.repeats)
        print(table.to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    else:
        compare(args.out, args.seeds, args.steps, args.workers)
    return 0


if __name__ == "__main__":
    sys.exit(main())
