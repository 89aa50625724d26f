"""Benchmark of the import time of ``fourier_sac`` and of ``fourier-sac --help``.

    python benchmarks/bench_import.py [--runs 7] [--limit 1.3]

Each command runs in a fresh interpreter (``python -X importtime`` is not used: the wall
time of the whole process is what a user waits for), with compiled bytecode cached as
after a normal install: every command reads and writes its ``.pyc`` files under one
temporary ``PYTHONPYCACHEPREFIX`` (filled by a first, untimed run; nothing is written
into the source tree), and ``PYTHONDONTWRITEBYTECODE`` is cleared, so a checkout whose
bytecode cannot be written is not charged for compiling itself. The runs alternate
between the commands, so a change in the machine's load affects them alike, and the
median of each is
compared with the baseline ``import numpy, scipy.sparse.linalg, scipy.linalg, pandas``,
the libraries the package cannot do without. The script exits with status 1 when
``import fourier_sac`` or ``fourier-sac --help`` takes more than ``--limit`` times the
baseline. A benchmark, not a unit test: the test suite only checks (untimed) that the
heavy optional libraries are not imported, in ``tests/test_import.py``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BASELINE = "import numpy, scipy.sparse.linalg, scipy.linalg, pandas"


def _help_command() -> list[str]:
    """The installed ``fourier-sac`` console script, else the module run as a script."""
    script = Path(sys.executable).with_name("fourier-sac")
    if not script.exists():
        found = shutil.which("fourier-sac")
        script = Path(found) if found else None
    if script is not None:
        return [sys.executable, str(script), "--help"]
    return [sys.executable, "-m", "fourier_sac.cli", "--help"]


def _time(cmd: list[str], env: dict) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env,
                          text=True)
    elapsed = time.perf_counter() - t0
    if proc.returncode != 0:
        tail = "\n".join(proc.stderr.strip().splitlines()[-5:])
        raise SystemExit(f"{' '.join(cmd)} failed (exit {proc.returncode}):\n{tail}")
    return elapsed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=7, help="runs of each command (median)")
    ap.add_argument("--limit", type=float, default=1.3,
                    help="largest accepted ratio to the baseline")
    args = ap.parse_args(argv)

    commands = {
        "baseline": [sys.executable, "-c", BASELINE],
        "import fourier_sac": [sys.executable, "-c", "import fourier_sac"],
        "fourier-sac --help": _help_command(),
    }
    with tempfile.TemporaryDirectory(prefix="fourier_sac_pycache_") as cache:
        env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        env["PYTHONPYCACHEPREFIX"] = cache
        for cmd in commands.values():  # warm the file cache and compile the bytecode
            _time(cmd, env)
        times: dict[str, list[float]] = {name: [] for name in commands}
        for _ in range(args.runs):
            for name, cmd in commands.items():
                times[name].append(_time(cmd, env))

    base = statistics.median(times["baseline"])
    print(f"{'command':<22} {'median [s]':>10} {'min [s]':>8} {'ratio':>6}")
    failed = False
    for name, ts in times.items():
        med = statistics.median(ts)
        ratio = med / base
        flag = ""
        if name != "baseline" and ratio > args.limit:
            failed = True
            flag = f"  > {args.limit}x"
        print(f"{name:<22} {med:>10.3f} {min(ts):>8.3f} {ratio:>6.2f}{flag}")
    print(f"baseline: python -c {BASELINE!r}; {args.runs} alternating runs each, "
          "bytecode cached")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
