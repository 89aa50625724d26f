"""Benchmark of the on-disk MDP store (issue: problems larger than memory).

    OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 python benchmarks/bench_store.py [--states 20000]

Writes a Garnet (``A = 128``, 5 successors) straight to a zarr store (``garnet_store``,
one block of states at a time) and as an ``.npz``, then runs ``fourier-sac solve`` on each
(classic and band-limited targets, cutoff 2, max frequency 8) in a fresh process, and
reports the wall time and peak resident memory of each, with the store's size on disk and
the largest difference between the two solutions (``--store-only``: the store alone, for
sizes whose ``.npz`` twin would not fit). Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def run(cmd: list[str]) -> dict:
    """Wall time and peak RSS (MB) of a command, from ``/usr/bin/time -v``."""
    t0 = time.perf_counter()
    proc = subprocess.run(["/usr/bin/time", "-v", *cmd], capture_output=True, text=True,
                          env=dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1"))
    wall = time.perf_counter() - t0
    if proc.returncode:
        raise RuntimeError(proc.stderr[-2000:])
    rss = next(int(line.split()[-1]) for line in proc.stderr.splitlines()
               if "Maximum resident set size" in line)
    return dict(wall_s=round(wall, 2), peak_rss_MB=round(rss / 1024, 1))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=20_000)
    ap.add_argument("--actions", type=int, default=128)
    ap.add_argument("--store-only", action="store_true",
                    help="skip the .npz twin and the comparison (sizes beyond memory)")
    args = ap.parse_args(argv)
    exe = [sys.executable, "-m", "fourier_sac"]
    gen = ["generate", "--states", str(args.states), "--actions", str(args.actions),
           "--successors", "5", "--seed", "0"]
    solve = ["--targets", "classic,bandlimited", "--cutoff", "2", "--max-frequency", "8"]
    report = dict(S=args.states, A=args.actions)
    with tempfile.TemporaryDirectory() as tmp:
        store, npz = Path(tmp) / "g.zarr", Path(tmp) / "g.npz"
        report["generate_store"] = run(exe + gen + ["--out", str(store)])
        report["store_MB"] = round(sum(p.stat().st_size for p in store.rglob("*")
                                       if p.is_file()) / 1e6, 1)
        report["baseline_import"] = run([sys.executable, "-c", "import fourier_sac"])
        report["solve_store"] = run(exe + ["solve", str(store), *solve,
                                           "--out", f"{tmp}/a.npz"])
        if args.store_only:
            print(json.dumps(report, indent=2))
            return report
        report["generate_npz"] = run(exe + gen + ["--out", str(npz)])
        report["solve_npz"] = run(exe + ["solve", str(npz), *solve, "--out", f"{tmp}/b.npz"])
        import numpy as np

        with np.load(f"{tmp}/a.npz", allow_pickle=False) as a, \
                np.load(f"{tmp}/b.npz", allow_pickle=False) as b:
            report["max_abs_difference"] = max(float(np.abs(a[k] - b[k]).max())
                                               for k in a.files if k.endswith("__omega"))
    print(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
