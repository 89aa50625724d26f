"""``import fourier_sac`` and the CLI parser leave the heavy optional libraries unimported.

Untimed: ``benchmarks/bench_import.py`` measures the import time itself.
"""

import subprocess
import sys

import pytest

HEAVY = ("cvxpy", "matplotlib", "tqdm", "dask", "torch")


def _imported_heavy(code: str) -> str:
    probe = (f"{code}; import sys; "
             f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", probe], check=True, capture_output=True,
                         text=True)
    return out.stdout.strip().splitlines()[-1]


@pytest.mark.parametrize("code", [
    "import fourier_sac",
    "import fourier_sac.cli; fourier_sac.cli.build_parser()",
])
def test_no_heavy_imports(code):
    assert _imported_heavy(code) == "[]"


def test_public_api_without_cvxpy():
    code = ("import fourier_sac as fs; from fourier_sac import ConvexSolverError; "
            "from fourier_sac.analysis.convex import ConvexSolverError as E; "
            "assert issubclass(ConvexSolverError, RuntimeError) and E is ConvexSolverError; "
            "fs.soft_optimal_lp, fs.min_mspbe, fs.MSPBEResult, fs.SoftLPResult")
    assert _imported_heavy(code) == "[]"
