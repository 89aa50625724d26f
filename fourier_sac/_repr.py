"""One-line ``repr``s: sizes and key numbers, never whole arrays.

The result objects of the toolkit hold arrays of ``S x A`` or ``S x K`` numbers; their
``repr`` shows what they are (sizes, targets, residuals, status) on one short line, and
never computes anything lazy (a cached quantity is shown only once it has been computed).
"""

from __future__ import annotations

import numbers

import numpy as np

__all__ = ["one_line", "shape", "number", "cached", "Raw"]


class Raw(str):
    """A value :func:`one_line` prints verbatim (already formatted)."""


def number(x) -> str:
    """A scalar: exact when short, else to 4 significant digits (``inf``, ``nan`` as is)."""
    if isinstance(x, Raw):
        return str(x)
    if x is None or isinstance(x, (bool, np.bool_)):
        return str(None if x is None else bool(x))
    if isinstance(x, numbers.Integral):
        return str(int(x))
    if isinstance(x, numbers.Real):
        short = repr(float(x))  # 0.9, 0.99999, 1e-10 exactly; long decimals to 4 digits
        return short if len(short) <= 8 else f"{float(x):.4g}"
    if isinstance(x, str):
        return repr(x)
    return shape(x) if hasattr(x, "shape") else repr(x)


def shape(a) -> str:
    """``(200, 17)`` for an array or sparse matrix, ``sparse (200, 200), nnz=1000`` for sparse."""
    dims = "(" + ", ".join(str(int(d)) for d in a.shape) + ("," if len(a.shape) == 1 else "") + ")"
    nnz = getattr(a, "nnz", None)
    return f"sparse {dims} nnz={int(nnz)}" if nnz is not None else dims


def cached(obj, *names: str) -> dict:
    """The ``functools.cached_property`` values among ``names`` already computed on ``obj``."""
    d = getattr(obj, "__dict__", {})
    return {n: d[n] for n in names if n in d}


def one_line(obj, *parts: str, **fields) -> str:
    """``Name(part, ..., key=value, ...)``: ``parts`` verbatim, values by :func:`number`.

    >>> one_line(np.zeros(1), "dense", size=3, mean=1 / 3, x=np.zeros((2, 5)))
    'ndarray(dense, size=3, mean=0.3333, x=(2, 5))'
    """
    items = list(parts) + [f"{k}={number(v)}" for k, v in fields.items()]
    return f"{type(obj).__name__}({', '.join(items)})"
