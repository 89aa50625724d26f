"""Fourier bases along the action axis, orthonormal on the grid.

The per-state feature matrix ``phi`` is ``(A, K)``; the full feature matrix of the
paper is ``Phi = I_S kron phi``, never formed. Columns are sorted by integer frequency,
so all low columns (frequency ``<= cutoff``, the constant included) come first.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._repr import one_line
from ._validation import KINDS, check_grid, check_int, check_kind, check_std
from .errors import ValidationError

__all__ = ["FourierBasis", "cutoff_from_std", "angular_cutoff", "KINDS"]

_KIND_OF_GRID = {"periodic": "dft", "interval": "dct"}


def angular_cutoff(std):
    """The paper's cutoff ``w_cutoff = pi / (2 sigma)`` (eq. main_cutoff), in rad per action unit.

    Examples
    --------
    >>> angular_cutoff(0.25)
    6.283185307179586
    """
    out = np.pi / (2.0 * check_std(std))
    return float(out) if out.ndim == 0 else out


def cutoff_from_std(std: float, kind: str = "dft") -> int:
    """Integer basis frequency at the paper's cutoff ``pi / (2 sigma)``.

    Mode ``k`` of the DFT basis oscillates as ``cos(pi k (x + 1))`` on ``x in [-1, 1)``
    (angular frequency ``pi k``), mode ``k`` of the DCT-II basis as
    ``cos(pi k (x + 1) / 2)`` (angular frequency ``pi k / 2``). The cutoff is the largest
    integer frequency whose angular frequency does not exceed ``w_cutoff``.

    Examples
    --------
    >>> cutoff_from_std(0.1, "dft"), cutoff_from_std(0.1, "dct")
    (5, 10)
    """
    check_kind(kind)
    w = angular_cutoff(std)
    unit = np.pi if kind == "dft" else np.pi / 2
    # The tiny slack keeps exact ratios such as 1 / (2 * 0.1) = 5 from rounding down.
    return int(np.floor(w / unit + 1e-9))


def _dft_columns(n_actions: int, max_frequency: int):
    a = np.arange(n_actions)
    cols, freqs = [np.full(n_actions, 1.0 / np.sqrt(n_actions))], [0]
    for k in range(1, max_frequency + 1):
        arg = 2.0 * np.pi * k * a / n_actions
        if 2 * k == n_actions:  # Nyquist: only the cosine survives on the grid
            cols.append(np.cos(arg) / np.sqrt(n_actions))
            freqs.append(k)
        else:
            cols += [np.cos(arg) * np.sqrt(2.0 / n_actions), np.sin(arg) * np.sqrt(2.0 / n_actions)]
            freqs += [k, k]
    return np.column_stack(cols), np.array(freqs)


def _dct_columns(n_actions: int, max_frequency: int):
    a = np.arange(n_actions)
    k = np.arange(max_frequency + 1)
    cols = np.cos(np.pi * np.outer(a + 0.5, k) / n_actions) * np.sqrt(2.0 / n_actions)
    cols[:, 0] = 1.0 / np.sqrt(n_actions)
    return cols, k


@dataclass(frozen=True, eq=False)
class FourierBasis:
    """An orthonormal Fourier basis on the action grid, split at ``cutoff``.

    Parameters
    ----------
    n_actions : int
        Grid size ``A``.
    cutoff : int
        Highest frequency of the low band (the constant, frequency 0, is always low).
    max_frequency : int
        Highest frequency in the basis. DFT: at most ``A // 2``; DCT: at most ``A - 1``.
    kind : {"dft", "dct"}
        Real DFT on a periodic grid or DCT-II on an interval grid.

    Attributes
    ----------
    matrix : (A, K) ndarray
        ``phi``, columns ``[all low | all high]``, ``phi.T @ phi = I``.
    frequencies : (K,) ndarray of int
    n_low : int
        Number of low columns.

    Examples
    --------
    >>> b = FourierBasis(n_actions=16, cutoff=2, max_frequency=6, kind="dft")
    >>> b.matrix.shape, b.n_low, b.n_high
    ((16, 13), 5, 8)
    >>> b.frequencies
    array([0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6])
    >>> bool(np.allclose(b.matrix.T @ b.matrix, np.eye(13)))
    True
    """

    n_actions: int
    cutoff: int
    max_frequency: int
    kind: str = "dft"
    matrix: np.ndarray = field(init=False, repr=False)
    frequencies: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        A = check_int(self.n_actions, "n_actions", minimum=1)
        check_kind(self.kind)
        top = self.top_frequency(A, self.kind)
        kmax = check_int(self.max_frequency, "max_frequency", minimum=0)
        if kmax > top:
            raise ValidationError(
                f"max_frequency must be <= {top} for a {self.kind} basis on {A} actions "
                f"(the grid cannot hold higher frequencies), got {kmax}"
            )
        cut = check_int(self.cutoff, "cutoff", minimum=0)
        if cut > kmax:
            raise ValidationError(f"cutoff must be <= max_frequency={kmax}, got {cut}")
        phi, freqs = (_dft_columns if self.kind == "dft" else _dct_columns)(A, kmax)
        phi.setflags(write=False)
        freqs.setflags(write=False)
        object.__setattr__(self, "matrix", phi)
        object.__setattr__(self, "frequencies", freqs)

    def __repr__(self) -> str:
        return one_line(self, n_actions=self.n_actions, cutoff=self.cutoff,
                        max_frequency=self.max_frequency, kind=self.kind, K=self.n_columns,
                        n_low=self.n_low)

    @staticmethod
    def top_frequency(n_actions: int, kind: str = "dft") -> int:
        """The highest frequency a ``kind`` basis on ``n_actions`` grid points can hold.

        ``A // 2`` for the DFT (the Nyquist mode), ``A - 1`` for the DCT-II; a basis with
        ``max_frequency`` equal to it is complete (``K == A``).

        Examples
        --------
        >>> FourierBasis.top_frequency(16, "dft"), FourierBasis.top_frequency(16, "dct")
        (8, 15)
        """
        A = check_int(n_actions, "n_actions", minimum=1)
        return A // 2 if check_kind(kind) == "dft" else A - 1

    @staticmethod
    def kind_for(grid: str) -> str:
        """The basis kind orthogonal on ``grid``: ``"dft"`` (periodic) or ``"dct"`` (interval).

        Examples
        --------
        >>> FourierBasis.kind_for("interval")
        'dct'
        """
        return _KIND_OF_GRID[check_grid(grid)]

    @classmethod
    def complete(cls, n_actions: int, cutoff: int = 0, kind: str = "dft") -> FourierBasis:
        """The complete basis (``max_frequency = top_frequency``), split at ``cutoff``.

        Examples
        --------
        >>> b = FourierBasis.complete(9, cutoff=1, kind="dft")
        >>> b.max_frequency, b.is_complete
        (4, True)
        """
        return cls(n_actions, cutoff, cls.top_frequency(n_actions, kind), kind)

    @property
    def n_columns(self) -> int:
        """``K``, the number of basis columns."""
        return self.matrix.shape[1]

    @property
    def n_low(self) -> int:
        return int(np.count_nonzero(self.frequencies <= self.cutoff))

    @property
    def n_high(self) -> int:
        return self.n_columns - self.n_low

    @property
    def low(self) -> np.ndarray:
        """``phi^L``, (A, n_low)."""
        return self.matrix[:, : self.n_low]

    @property
    def high(self) -> np.ndarray:
        """``phi^H``, (A, n_high)."""
        return self.matrix[:, self.n_low :]

    @property
    def grid(self) -> str:
        """The action-grid geometry this basis is orthogonal on."""
        return "periodic" if self.kind == "dft" else "interval"

    @property
    def is_complete(self) -> bool:
        """Whether the columns span every function on the grid (``K == A``)."""
        return self.n_columns == self.n_actions

    def coefficients(self, q: np.ndarray) -> np.ndarray:
        """Orthogonal-projection coefficients ``q @ phi`` of critics ``(..., A) -> (..., K)``."""
        return np.asarray(q, dtype=float) @ self.matrix

    def reconstruct(self, omega: np.ndarray) -> np.ndarray:
        """Critic ``omega @ phi.T``: ``(..., K) -> (..., A)``."""
        return np.asarray(omega, dtype=float) @ self.matrix.T

    def band_energy(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Squared norms of the low and high band coefficients of critics ``(..., A)``."""
        c = self.coefficients(q)
        return (c[..., : self.n_low] ** 2).sum(-1), (c[..., self.n_low :] ** 2).sum(-1)

    def lowpass(self) -> np.ndarray:
        """The ideal low-pass ``phi^L phi^L.T``, (A, A)."""
        return self.low @ self.low.T

    def low_band(self) -> FourierBasis:
        """The low band alone as a basis (``max_frequency = cutoff``)."""
        return FourierBasis(self.n_actions, self.cutoff, self.cutoff, self.kind)
