"""The README's Python examples run as written and print what their comments say."""

import contextlib
import io
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_examples_run_and_print(tmp_path, monkeypatch):
    blocks = [b for b in _python_blocks() if "dask.distributed" not in b]
    assert len(blocks) >= 4
    namespace: dict = {}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        for block in blocks:
            exec(compile(block, str(README), "exec"), namespace)
    printed = out.getvalue().splitlines()
    assert printed[0].startswith("FixedPoint(") and "target='bandlimited'" in printed[0]
    assert printed[1] == "(200, 5) (200, 12) (200, 64)"
    assert float(printed[3]) < 1e-10                     # structured = the paper's closed form
    assert printed[4] == "True True" and printed[5] == "True"
    # the product-grid example: shape, (K, d) frequencies, one (A, A) filter per state
    assert printed[6] == "(8, 8) (25, 2) (100, 64, 64) True"


def test_readme_dask_example_names_real_functions():
    import fourier_sac as fs

    (block,) = [b for b in _python_blocks() if "dask.distributed" in b]
    for name in re.findall(r"fs\.(\w+(?:\.\w+)?)\(", block):
        obj = fs
        for part in name.split("."):
            if part == "plotting":
                import fourier_sac.plotting as obj
                continue
            obj = getattr(obj, part, None)
            if obj is None:
                pytest.fail(f"README's dask example calls fs.{name}, which does not exist")
