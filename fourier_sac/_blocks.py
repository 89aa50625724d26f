"""Blocks of rows: the one way the toolkit cuts an ``(S, A)`` computation into pieces of
bounded memory (``_limits.ROW_BLOCK_ELEMENTS`` entries, or a given number of rows)."""

from __future__ import annotations

from ._limits import ROW_BLOCK_ELEMENTS


def row_blocks(n_rows: int, row_size: int = 1, *, rows: int | None = None
               ) -> list[tuple[int, int]]:
    """``(r0, r1)`` ranges covering ``n_rows`` rows in order: ``rows`` rows each, or as many
    rows of ``row_size`` entries as :data:`~fourier_sac._limits.ROW_BLOCK_ELEMENTS` holds
    (at least one).

    Examples
    --------
    >>> row_blocks(5, rows=2)
    [(0, 2), (2, 4), (4, 5)]
    >>> row_blocks(3, 2**40)
    [(0, 1), (1, 2), (2, 3)]
    """
    size = rows if rows is not None else max(1, ROW_BLOCK_ELEMENTS // max(int(row_size), 1))
    return [(r0, min(n_rows, r0 + size)) for r0 in range(0, n_rows, size)]
