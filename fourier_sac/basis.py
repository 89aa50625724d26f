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

__all__ = ["FourierBasis", "cutoff_from_std", "angular_cutoff", "KINDS", "BANDS"]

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


BANDS = ("max", "l1", "l2")


def _as_shape(n_actions) -> tuple[int, ...]:
    """``n_actions`` (an int or a tuple of ints) as a tuple of axis sizes."""
    if isinstance(n_actions, (tuple, list)):
        if len(n_actions) == 0:
            raise ValidationError("n_actions must be an int or a non-empty tuple of ints, "
                                  "got ()")
        return tuple(check_int(a, f"n_actions[{i}]", minimum=1)
                     for i, a in enumerate(n_actions))
    return (check_int(n_actions, "n_actions", minimum=1),)


def _per_axis(value, d: int, name: str) -> tuple[int, ...]:
    """An int or a length-``d`` tuple of ints, as a tuple."""
    if isinstance(value, (tuple, list)):
        if len(value) != d:
            raise ValidationError(f"{name} must be an int or a tuple of {d} ints (one per "
                                  f"action axis), got {tuple(value)}")
        return tuple(check_int(v, f"{name}[{i}]", minimum=0) for i, v in enumerate(value))
    return (check_int(value, name, minimum=0),) * d


def _band_norm(freqs: np.ndarray, band: str) -> np.ndarray:
    """The ``band`` norm of integer frequency vectors ``(N, d)`` (squared for ``l2``, so
    that integer comparisons stay exact)."""
    if band == "max":
        return freqs.max(axis=1)
    if band == "l1":
        return freqs.sum(axis=1)
    return (freqs**2).sum(axis=1)


def _in_band(freqs: np.ndarray, limits: tuple[int, ...], band: str) -> np.ndarray:
    """Whether each frequency vector lies within ``limits`` in the ``band`` norm: a box for
    ``"max"``; for ``"l1"``/``"l2"`` the scaled ball ``|f / limits|_p <= 1`` (the plain
    ball ``|f|_p <= m`` when every limit is ``m``)."""
    lim = np.asarray(limits)
    if band == "max":
        return (freqs <= lim).all(axis=1)
    if (lim == lim[0]).all():
        m = int(lim[0])
        return _band_norm(freqs, band) <= (m if band == "l1" else m * m)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(freqs == 0, 0.0, freqs / lim)
    p = 1 if band == "l1" else 2
    return (ratio**p).sum(axis=1) <= 1.0 + 1e-12


@dataclass(frozen=True, eq=False)
class FourierBasis:
    """An orthonormal Fourier basis on the action grid, split at ``cutoff``.

    On a product grid ``A = A_1 x ... x A_d`` (``n_actions`` a tuple; actions flattened
    in row-major order) the columns are the tensor products of the 1-D grid modes of
    each axis, holding every mode whose integer frequency vector has norm at most
    ``max_frequency`` in the ``band`` norm and split ``[low | high]`` by norm at most
    ``cutoff``.

    Parameters
    ----------
    n_actions : int or tuple of int
        Grid size ``A``, or the axis sizes ``(A_1, ..., A_d)``.
    cutoff : int or tuple of int
        Highest frequency of the low band (the constant, frequency 0, is always low);
        per axis when a tuple.
    max_frequency : int or tuple of int
        Highest frequency in the basis, per axis when a tuple. DFT: at most ``A_i // 2``;
        DCT: at most ``A_i - 1``.
    kind : {"dft", "dct"}
        Real DFT on a periodic grid or DCT-II on an interval grid (every axis).
    band : {"max", "l1", "l2"}
        The norm of the frequency vector that the band limits bound: ``"max"`` (a box in
        frequency: what an axis-wise low-pass passes; the default), ``"l1"`` (a diamond),
        ``"l2"`` (a ball). With per-axis limits, ``"l1"``/``"l2"`` bound
        ``|f / limits|_p <= 1``. All three agree for ``d = 1``.

    Attributes
    ----------
    matrix : (A, K) ndarray
        ``phi``, columns ``[all low | all high]``, ``phi.T @ phi = I``; within each band
        sorted by frequency norm (then by axis index, row-major).
    frequencies : (K,) or (K, d) ndarray of int
        The frequency (vector) of each column; ``(K,)`` on a one-axis grid.
    n_low : int
        Number of low columns.
    action_shape : tuple of int
        ``(A,)`` or ``(A_1, ..., A_d)``; ``n_actions`` is their product.

    Examples
    --------
    >>> b = FourierBasis(n_actions=16, cutoff=2, max_frequency=6, kind="dft")
    >>> b.matrix.shape, b.n_low, b.n_high
    ((16, 13), 5, 8)
    >>> b.frequencies
    array([0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6])
    >>> bool(np.allclose(b.matrix.T @ b.matrix, np.eye(13)))
    True

    A 16 x 16 grid, the box band of side 4 (81 columns, 25 of them low):

    >>> b2 = FourierBasis((16, 16), cutoff=2, max_frequency=4)
    >>> b2.matrix.shape, b2.n_low, b2.frequencies[:3].tolist()
    ((256, 81), 25, [[0, 0], [0, 1], [0, 1]])
    >>> bool(np.allclose(b2.matrix.T @ b2.matrix, np.eye(81)))
    True
    """

    n_actions: int | tuple
    cutoff: int | tuple
    max_frequency: int | tuple
    kind: str = "dft"
    band: str = "max"
    matrix: np.ndarray = field(init=False, repr=False)
    frequencies: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        shape = _as_shape(self.n_actions)
        d = len(shape)
        check_kind(self.kind)
        if self.band not in BANDS:
            raise ValidationError(f"band must be one of {', '.join(BANDS)}, got {self.band!r}")
        kmax = _per_axis(self.max_frequency, d, "max_frequency")
        cut = _per_axis(self.cutoff, d, "cutoff")
        tops = tuple(self.top_frequency(A, self.kind) for A in shape)
        ball = d > 1 and self.band != "max" and not isinstance(self.max_frequency,
                                                              (tuple, list))
        if ball:
            # a scalar l1/l2 ball may reach past an axis' top frequency (the grid clips
            # it there), but not past the grid's farthest mode
            corner = np.asarray(tops)
            reach = int(corner.sum()) if self.band == "l1" else int(
                np.ceil(np.sqrt((corner**2).sum())))
            if kmax[0] > reach:
                raise ValidationError(
                    f"max_frequency must be <= {reach} for a {self.band} band of a "
                    f"{self.kind} basis on {shape} actions (the grid's farthest mode), got "
                    f"{kmax[0]}")
        for i, (A, m, c) in enumerate(zip(shape, kmax, cut, strict=True)):
            axis = "" if d == 1 else f" on axis {i}"
            top = tops[i]
            if ball:
                continue
            if m > top:
                raise ValidationError(
                    f"max_frequency must be <= {top} for a {self.kind} basis on {A} actions"
                    f"{axis} (the grid cannot hold higher frequencies), got {m}"
                )
            if c > m:
                raise ValidationError(f"cutoff must be <= max_frequency={m}{axis}, got {c}")
        if ball and cut[0] > kmax[0]:
            raise ValidationError(f"cutoff must be <= max_frequency={kmax[0]}, got {cut[0]}")
        columns = [(_dft_columns if self.kind == "dft" else _dct_columns)(A, min(m, top))
                   for A, m, top in zip(shape, kmax, tops, strict=True)]
        factors = None
        if d == 1:
            phi, freqs = columns[0]
            n_low = int(np.count_nonzero(freqs <= cut[0]))
        else:
            phi, freqs, n_low, index = self._tensor_columns(columns, shape, kmax, cut)
            factors = (tuple(cols for cols, _ in columns), index)
            for a in (*factors[0], index):
                a.setflags(write=False)
        phi.setflags(write=False)
        freqs.setflags(write=False)
        object.__setattr__(self, "n_actions", int(np.prod(shape)))
        object.__setattr__(self, "action_shape", shape)
        object.__setattr__(self, "matrix", phi)
        object.__setattr__(self, "frequencies", freqs)
        object.__setattr__(self, "_n_low", n_low)
        object.__setattr__(self, "_factors", factors)

    def _tensor_columns(self, columns, shape, kmax, cut):
        """Tensor products of the per-axis columns inside the band, low ones first."""
        sizes = [f.size for _, f in columns]
        index = np.indices(sizes).reshape(len(sizes), -1).T          # (N, d), row-major
        freqs = np.stack([columns[i][1][index[:, i]] for i in range(len(sizes))], axis=1)
        keep = _in_band(freqs, kmax, self.band)
        low = _in_band(freqs, cut, self.band) & keep
        norm = _band_norm(freqs, self.band)
        # low first, then by norm, then row-major axis index (np.lexsort: last key first)
        order = np.lexsort((np.arange(len(freqs)), norm, ~low))
        order = order[keep[order]]
        index, freqs = index[order], freqs[order]
        coords = np.indices(shape).reshape(len(shape), -1)           # (d, A), row-major
        phi = np.ones((coords.shape[1], len(order)))
        for i, (cols, _) in enumerate(columns):
            phi *= cols[coords[i]][:, index[:, i]]
        return phi, freqs, int(np.count_nonzero(low)), index

    def tensor_factors(self) -> tuple[tuple[np.ndarray, ...], np.ndarray] | None:
        """The tensor-product structure of the columns: ``(columns, index)``, or None on a
        one-axis grid.

        ``columns[i]`` is the ``(A_i, k_i)`` matrix of the 1-D grid modes of axis ``i``
        and ``index`` the ``(K, d)`` integer array with
        ``matrix[a, c] = prod_i columns[i][a_i, index[c, i]]`` (``a`` flattened row-major
        from ``(a_1, ..., a_d)``). The Gram blocks of a product basis are computed from
        these (``fourier_sac._batched.gram_blocks_t``) with far fewer flops.

        Examples
        --------
        >>> b = FourierBasis((4, 6), cutoff=1, max_frequency=(2, 1))
        >>> columns, index = b.tensor_factors()
        >>> [c.shape for c in columns], index.shape
        ([(4, 4), (6, 3)], (12, 2))
        >>> bool(np.allclose(b.matrix, (columns[0][:, None, index[:, 0]]
        ...                             * columns[1][None, :, index[:, 1]]).reshape(24, -1)))
        True
        >>> FourierBasis(8, 1, 3).tensor_factors() is None
        True
        """
        return getattr(self, "_factors", None)  # None too for a basis pickled before

    def __repr__(self) -> str:
        shape = self.action_shape if len(self.action_shape) > 1 else self.n_actions
        extra = {} if self.band == "max" else {"band": self.band}
        return one_line(self, n_actions=shape, cutoff=self.cutoff,
                        max_frequency=self.max_frequency, kind=self.kind, **extra,
                        K=self.n_columns, n_low=self.n_low)

    @staticmethod
    def top_frequency(n_actions, kind: str = "dft"):
        """The highest frequency a ``kind`` basis on ``n_actions`` grid points can hold.

        ``A // 2`` for the DFT (the Nyquist mode), ``A - 1`` for the DCT-II; a basis with
        ``max_frequency`` equal to it is complete (``K == A``). A tuple of axis sizes
        gives a tuple.

        Examples
        --------
        >>> FourierBasis.top_frequency(16, "dft"), FourierBasis.top_frequency(16, "dct")
        (8, 15)
        >>> FourierBasis.top_frequency((8, 5))
        (4, 2)
        """
        check_kind(kind)
        if isinstance(n_actions, (tuple, list)):
            return tuple(FourierBasis.top_frequency(a, kind) for a in _as_shape(n_actions))
        A = check_int(n_actions, "n_actions", minimum=1)
        return A // 2 if kind == "dft" else A - 1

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
    def complete(cls, n_actions, cutoff=0, kind: str = "dft",
                 band: str = "max") -> FourierBasis:
        """The complete basis (every grid mode: ``K == A``), split at ``cutoff``.

        Examples
        --------
        >>> b = FourierBasis.complete(9, cutoff=1, kind="dft")
        >>> b.max_frequency, b.is_complete
        (4, True)
        >>> FourierBasis.complete((4, 6), 1, band="l1").is_complete
        True
        """
        top = cls.top_frequency(n_actions, kind)
        if not isinstance(top, tuple):
            return cls(n_actions, cutoff, top, kind, band)
        if band == "max":
            return cls(n_actions, cutoff, top, kind, band)
        # the smallest scalar ball holding the corner (top_1, ..., top_d)
        corner = np.asarray(top)
        m = int(corner.sum()) if band == "l1" else int(np.ceil(np.sqrt((corner**2).sum())))
        return cls(n_actions, cutoff, m, kind, band)

    @property
    def n_columns(self) -> int:
        """``K``, the number of basis columns."""
        return self.matrix.shape[1]

    @property
    def n_low(self) -> int:
        return self._n_low

    @property
    def n_dims(self) -> int:
        """Number of action axes ``d``."""
        return len(self.action_shape)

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
        """The low band alone as a basis (``max_frequency = cutoff``), columns in the same
        order as :attr:`low`."""
        shape = self.action_shape if self.n_dims > 1 else self.n_actions
        return FourierBasis(shape, self.cutoff, self.cutoff, self.kind, self.band)
