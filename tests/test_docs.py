"""The documentation site (``docs/``): complete, free of outside references, and buildable.

The quick tests check the sources: every figure is in the gallery, and no page cites
documents outside the repository. The slow test builds the site with ``sphinx-build -W``
(warnings are errors) into pytest's ``tmp_path``; the code cells and notebooks run at
their small size, in temporary directories.
"""

import html
import inspect
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import missing_docs_module

import fourier_sac as fs

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _page_text(path):
    """The visible text of a built HTML page."""
    body = re.sub(r"(?s)<script.*?</script>|<style.*?</style>", "", path.read_text())
    return html.unescape(re.sub(r"<[^>]+>", "", body))


def test_gallery_shows_every_figure():
    gallery = (DOCS / "gallery.md").read_text()
    for png in sorted((ROOT / "figures").glob("*.png")):
        assert f"../figures/{png.name}" in gallery, png.name


def test_pages_cite_nothing_outside_the_repository():
    nbformat = pytest.importorskip("nbformat")
    texts = {p: p.read_text() for p in [*DOCS.rglob("*.md"), *DOCS.rglob("*.rst")]
             if "_build" not in p.parts and "generated" not in p.parts}
    texts[ROOT / "paper_appendix.md"] = (ROOT / "paper_appendix.md").read_text()
    texts[ROOT / "figures" / "README.md"] = (ROOT / "figures" / "README.md").read_text()
    for nb_path in sorted((ROOT / "notebooks").glob("*.ipynb")):
        nb = nbformat.read(nb_path, as_version=4)
        texts[nb_path] = "\n".join(c.source for c in nb.cells if c.cell_type == "markdown")
    for path, text in texts.items():
        for banned in ("../shared", "theory note"):
            assert banned not in text.lower(), (path, banned)


@pytest.mark.slow
def test_docs_build(tmp_path):
    missing = missing_docs_module()
    if missing is not None:
        pytest.skip(f"building the docs needs {missing} (the docs extra)")
    def listing():  # every file under the docs sources and the notebooks, with its mtime
        return {p: p.stat().st_mtime_ns for d in (ROOT / "notebooks", DOCS)
                for p in d.rglob("*")}

    before = listing()
    # the build generates API stubs beside its sources, so it runs on a copy of them (with
    # the notebooks, figures and appendix they include) under tmp_path
    src = tmp_path / "src"
    skip = shutil.ignore_patterns("_build", "api", "jupyter_execute", ".ipynb_checkpoints")
    shutil.copytree(DOCS, src / "docs", symlinks=True, ignore=skip)
    for folder in ("notebooks", "figures"):
        shutil.copytree(ROOT / folder, src / folder, ignore=skip)
    shutil.copy(ROOT / "paper_appendix.md", src / "paper_appendix.md")
    out = tmp_path / "html"
    proc = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-b", "html",
         "-d", str(tmp_path / "doctrees"), str(src / "docs"), str(out)],
        capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout[-5000:] + proc.stderr[-5000:]

    # the API page of solve_fixed_point, with the function's signature
    page = out / "api" / "generated" / "fourier_sac.solve_fixed_point.html"
    assert page.is_file()
    sig = inspect.signature(fs.solve_fixed_point)
    sig = sig.replace(parameters=[p.replace(annotation=p.empty) for p in sig.parameters.values()],
                      return_annotation=sig.empty)
    text = _page_text(page)
    assert f"fourier_sac.solve_fixed_point{sig}" in text
    assert "Parameters" in text and "Returns" in text

    # a page for every public name
    generated = out / "api" / "generated"
    for name in fs.__all__:
        assert (generated / f"fourier_sac.{name}.html").is_file(), name
    for name in fs.deep.__all__:
        assert (generated / f"fourier_sac.deep.{name}.html").is_file(), name

    # the getting-started page ran its code cells and shows what they printed
    started = _page_text(out / "getting_started.html")
    assert re.search(r"coupling_norm \d+\.\d{4}\s+radius \d+\.\d{4}", started)
    assert "omega_low    (200, 5)" in started

    # every notebook is rendered executed (the only run of the notebooks in a suite that
    # builds the docs: tests/test_notebooks.py leaves them to this build), with no error
    # output, and nothing was written into the repository
    for nb_path in sorted((ROOT / "notebooks").glob("*.ipynb")):
        rendered = (out / "notebooks" / f"{nb_path.stem}.html").read_text()
        assert 'class="cell_output' in rendered, nb_path.stem
        assert "Traceback" not in rendered, nb_path.stem
    assert listing() == before
    assert (tmp_path / "jupyter_execute").is_dir()  # myst-nb's outputs stay under tmp_path
