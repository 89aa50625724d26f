"""Shared fixtures: small random MDPs built without the generators module."""

import tempfile

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import settings
from hypothesis.configuration import set_hypothesis_home_dir
from threadpoolctl import threadpool_limits

import fourier_sac as fs

# No example database: hypothesis would keep one in .hypothesis/ in the working tree (its
# home directory moves to a temporary one too, where it writes anything else).
set_hypothesis_home_dir(tempfile.mkdtemp(prefix="fourier-sac-hypothesis-"))
settings.register_profile("fourier_sac", database=None)
settings.load_profile("fourier_sac")

# Thousands of tiny dense solves: threaded BLAS on 2 shared cores was seen ~100x slower
# than one thread, so the whole test session runs single-threaded BLAS.
_BLAS_LIMIT = threadpool_limits(limits=1, user_api="blas")


@pytest.fixture(autouse=True)
def _cwd_in_temporary_directory(tmp_path_factory, monkeypatch):
    """Run every test in a fresh temporary directory, so nothing lands in the working tree.

    MuJoCo writes ``MUJOCO_LOG.TXT`` into the current directory, and CLI defaults such as
    ``--out figures`` are relative; tests reach repository files through ``__file__``.
    A directory of its own, not ``tmp_path``, so tests that list ``tmp_path`` see only
    what they wrote there.
    """
    monkeypatch.chdir(tmp_path_factory.mktemp("cwd"))


#: What ``tests/test_docs.py`` needs to build the site; that build executes every notebook
#: (myst-nb, errors raised), so ``tests/test_notebooks.py`` runs them itself only when the
#: build cannot run or is not part of the session.
DOCS_BUILD_MODULES = ("sphinx", "numpydoc", "myst_nb", "pydata_sphinx_theme", "ipykernel",
                      "torch", "gymnasium")


def missing_docs_module():
    """The first of :data:`DOCS_BUILD_MODULES` not installed, or None."""
    import importlib.util

    return next((m for m in DOCS_BUILD_MODULES if importlib.util.find_spec(m) is None), None)


def random_mdp(n_states, n_actions, *, rng=0, discount=0.9, sparse=False, sparsity=None,
               grid="periodic"):
    """A random MDP with every transition row strictly positive (so irreducible)."""
    rng = np.random.default_rng(rng)
    P = rng.random((n_states, n_actions, n_states)) ** 3 + 1e-3
    if sparsity is not None:
        # keep `sparsity` successors per state, shared by its actions, plus the ring edge
        mask = np.zeros((n_states, n_states), bool)
        for s in range(n_states):
            mask[s, rng.choice(n_states, sparsity, replace=False)] = True
            mask[s, (s + 1) % n_states] = True
        P = P * mask[:, None, :]
    P /= P.sum(axis=2, keepdims=True)
    R = rng.standard_normal((n_states, n_actions))
    if sparse:
        P = sp.csr_matrix(P.reshape(n_states * n_actions, n_states))
    return fs.TabularMDP(P, R, discount, grid=grid)


def assert_one_line_repr(obj, *needles):
    """``repr(obj)`` is one short line (< 200 characters) holding each of ``needles``."""
    r = repr(obj)
    assert "\n" not in r and len(r) < 200, r
    assert r.startswith(type(obj).__name__ + "("), r
    for needle in needles:
        assert needle in r, (needle, r)
    return r


def random_policy(n_states, n_actions, temperature=0.5, rng=1):
    rng = np.random.default_rng(rng)
    return fs.boltzmann_policy(rng.standard_normal((n_states, n_actions)), temperature)


@pytest.fixture
def small_mdp():
    return random_mdp(7, 12, rng=3)


def run_cli(argv):
    """Run the ``fourier-sac`` CLI in-process: (exit status, stdout, stderr). Exceptions other
    than SystemExit propagate, so a traceback fails the test that expected one line."""
    import contextlib
    import io

    from fourier_sac.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code
    return code, out.getvalue(), err.getvalue()
