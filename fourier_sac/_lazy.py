"""Modules imported on first use: ``pandas`` costs 70 MB of resident memory and a quarter
of a second, which a streamed ``fourier-sac solve`` never needs (the analyses that return
DataFrames import it when they run)."""

from __future__ import annotations

import importlib


class LazyModule:
    """A stand-in for a module, imported (once, by :mod:`importlib`) when an attribute is
    first read: ``pd = LazyModule("pandas"); pd.DataFrame(...)``."""

    def __init__(self, name: str):
        self._name = name

    def __getattr__(self, attr: str):
        return getattr(importlib.import_module(self._name), attr)

    def __repr__(self) -> str:
        return f"LazyModule({self._name!r})"


pandas = LazyModule("pandas")
