"""Sphinx configuration of the fourier_sac documentation (numpydoc, autosummary, myst-nb).

Build: ``sphinx-build -W -b html docs docs/_build/html``. Everything runs offline
(intersphinx is off). Code cells and the notebooks in ``notebooks/`` (linked into the
source tree by ``docs/notebooks``, a symlink) are executed at build time at their small
size (``FOURIER_SAC_SMALL=1``), in temporary directories, by a kernel that runs this
interpreter.
"""

import atexit
import inspect
import json
import os
import re
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import fourier_sac  # noqa: E402

# -- execution environment (inherited by the kernels myst-nb starts) -------------------
os.environ["FOURIER_SAC_SMALL"] = "1"  # the notebooks' small size
os.environ.setdefault("OMP_NUM_THREADS", "1")  # tiny problems: no BLAS oversubscription
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "agg")

# A kernelspec that runs the interpreter building the docs, so the executed pages import
# the same fourier_sac whatever kernels the machine has (as tests/test_notebooks.py does).
KERNEL_NAME = "fourier-sac-docs"
_kernel_root = Path(tempfile.mkdtemp(prefix="fourier-sac-docs-kernel-"))
atexit.register(shutil.rmtree, _kernel_root, ignore_errors=True)
(_kernel_root / "kernels" / KERNEL_NAME).mkdir(parents=True)
(_kernel_root / "kernels" / KERNEL_NAME / "kernel.json").write_text(json.dumps({
    "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
    "display_name": "Python 3 (fourier_sac docs)",
    "language": "python",
}))
os.environ["JUPYTER_PATH"] = os.pathsep.join(
    [str(_kernel_root), *[p for p in os.environ.get("JUPYTER_PATH", "").split(os.pathsep) if p]])

# -- project -----------------------------------------------------------------------------
project = "fourier_sac"
author = "fourier_sac contributors"
copyright = "fourier_sac contributors"
release = fourier_sac.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "myst_nb",
]

templates_path = ["_templates"]
exclude_patterns = ["_build", "jupyter_execute", "**.ipynb_checkpoints", "Thumbs.db",
                    ".DS_Store"]

# -- API reference -------------------------------------------------------------------------
autosummary_generate = True
autodoc_default_options = {"member-order": "bysource"}
autodoc_typehints = "none"  # numpydoc's Parameters sections give the types
autodoc_inherit_docstrings = False  # e.g. gymnasium's Google-style Env.step docstring
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_attributes_as_param_list = False
numpydoc_validation_checks = set()


# The API index is written from the packages' ``__all__`` (so a new public name is never
# missing), one section per defining module, in the order of ``__all__``.
SECTION_TITLES = {
    "fourier_sac.mdp": "MDPs",
    "fourier_sac.generators": "MDP generators",
    "fourier_sac.basis": "Fourier basis",
    "fourier_sac.policies": "Policies",
    "fourier_sac.densities": "Densities",
    "fourier_sac.bellman": "Exact soft Bellman ground truth",
    "fourier_sac.targets": "Targets",
    "fourier_sac.filters": "Action-axis filters",
    "fourier_sac.fixed_point": "Projected fixed points",
    "fourier_sac.errors": "Errors",
    "fourier_sac._linalg": "Solver diagnostics",
    "fourier_sac._version": "Version",
    "fourier_sac.provenance": "Provenance of output files",
    "fourier_sac.store": "MDPs on disk",
    "fourier_sac.continuous_control": "The continuous-control claim",
    "fourier_sac.deep.control": "The continuous-control experiment",
    "fourier_sac.analysis.sweeps": "Coupling sweeps",
    "fourier_sac.analysis.dynamics": "Learning dynamics",
    "fourier_sac.analysis.noise": "Reward-noise gains",
    "fourier_sac.analysis.policy_iteration": "Soft policy iteration",
    "fourier_sac.analysis.convex": "Convex ground truth",
    "fourier_sac.deep.config": "Configuration",
    "fourier_sac.deep.runner": "Training and experiments",
    "fourier_sac.deep.filter": "The target filter",
    "fourier_sac.deep.envs": "Environments",
    "fourier_sac.deep.sac": "Agent and networks",
    "fourier_sac.deep": "Command line",
}
SECTION_PAGES = {  # the narrative page of a section
    "fourier_sac.analysis.sweeps": "../analyses/sweeps",
    "fourier_sac.analysis.dynamics": "../analyses/dynamics",
    "fourier_sac.analysis.noise": "../analyses/noise",
    "fourier_sac.analysis.policy_iteration": "../analyses/policy_iteration",
    "fourier_sac.analysis.convex": "../analyses/convex",
    "fourier_sac.store": "../analyses/store",
    "fourier_sac.continuous_control": "../analyses/continuous_control",
    "fourier_sac.deep.control": "../analyses/continuous_control",
}


def _defining_module(package, name):
    """The module that defines ``package.name`` (data: the module assigning it)."""
    obj = getattr(package, name)
    module = getattr(obj, "__module__", None)
    if isinstance(module, str) and module.startswith("fourier_sac") and \
            not isinstance(obj, (str, int, float, tuple, list, dict)):
        return module
    assigns = re.compile(rf"^{re.escape(name)}\s*[:=]", re.M)
    for m_name, m in sorted(sys.modules.items()):
        if m_name.startswith(package.__name__ + ".") and getattr(m, name, None) is obj:
            try:
                if assigns.search(inspect.getsource(m)):
                    return m_name
            except (OSError, TypeError):
                continue
    return package.__name__


def _sections(package, names):
    sections = {}
    for name in names:
        sections.setdefault(_defining_module(package, name), []).append(name)
    return sections


def _autosummary(module, title, names, level="-"):
    lines = [title, level * len(title), ""]
    if module in SECTION_PAGES:
        lines += [f"See :doc:`{SECTION_PAGES[module]}`.", ""]
    lines += [".. autosummary::", "   :toctree: generated", ""]
    lines += [f"   {name}" for name in names] + [""]
    return lines


def api_index():
    """The text of ``api/index.rst``."""
    import fourier_sac.analysis as analysis

    lines = ["=============", "API reference", "=============", "",
             "Every public name of ``fourier_sac`` (``fourier_sac.__all__``; import it as",
             "``import fourier_sac as fs``), the extra names of ``fourier_sac.analysis``",
             "and the PyTorch runner ``fourier_sac.deep``, generated from the docstrings.",
             "", "fourier_sac", "===========", "", ".. currentmodule:: fourier_sac", ""]
    for module, names in _sections(fourier_sac, fourier_sac.__all__).items():
        title = SECTION_TITLES.get(module) or (sys.modules[module].__doc__ or module)
        lines += _autosummary(module, title.splitlines()[0].rstrip("."), names)
    extra = [n for n in analysis.__all__ if n not in fourier_sac.__all__]
    if extra:
        lines += [".. currentmodule:: fourier_sac.analysis", ""]
        lines += _autosummary(None, "Only in fourier_sac.analysis", extra)
    try:
        import fourier_sac.deep as deep
    except ImportError:  # torch or gymnasium missing: no deep pages
        return "\n".join(lines)
    lines += ["fourier_sac.deep", "================", "",
              (deep.__doc__ or "").splitlines()[0], "", ".. currentmodule:: fourier_sac.deep",
              ""]
    for module, names in _sections(deep, deep.__all__).items():
        title = SECTION_TITLES.get(module) or (sys.modules[module].__doc__ or module)
        lines += _autosummary(module, title.splitlines()[0].rstrip("."), names)
    return "\n".join(lines)


def _write_if_changed(path, text):
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


def _stub_names(index):
    """``module.name`` of every autosummary entry of the API index."""
    module, stubs = None, set()
    for line in index.splitlines():
        if line.startswith(".. currentmodule:: "):
            module = line.split()[-1]
        elif line.startswith("   ") and not line.strip().startswith(":"):
            stubs.add(f"{module}.{line.strip()}")
    return stubs


_API = Path(__file__).parent / "api"
_index = api_index()
_write_if_changed(_API / "index.rst", _index)
# stubs of names that left ``__all__`` would be orphan pages (a warning, so an error)
for _stub in (_API / "generated").glob("*.rst"):
    if _stub.stem not in _stub_names(_index):
        _stub.unlink()

# -- MyST / myst-nb ------------------------------------------------------------------------
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence"]
myst_heading_anchors = 3
nb_execution_mode = "force"  # always re-run: nothing is cached in the source tree
nb_execution_in_temp = True  # cells run in a temporary directory, not in the repository
nb_execution_timeout = 300
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_kernel_rgx_aliases = {".*": KERNEL_NAME}
nb_merge_streams = True

# -- HTML ------------------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = f"fourier_sac {release}"
html_static_path = []
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "icon_links": [],
}
html_show_sourcelink = False
html_copy_source = False


# -- the figure gallery ----------------------------------------------------------------------
def _figure_links(app, relative_path, parent_docname, content):
    """Point figures/README.md's links to ``NAME.png`` at the images on the gallery page."""
    if Path(relative_path).parts[-2:] == ("figures", "README.md"):
        content[0] = re.sub(r"\]\(([\w-]+)\.png\)", r"](#\1)", content[0])


def _no_type_docstrings(app, what, name, obj, options, lines):
    """Module constants without a docstring of their own: no ``str`` / ``dict`` help text."""
    if what == "data" and getattr(obj, "__doc__", None) is getattr(type(obj), "__doc__", 0):
        lines.clear()


def setup(app):
    app.connect("include-read", _figure_links)
    app.connect("autodoc-process-docstring", _no_type_docstrings)
