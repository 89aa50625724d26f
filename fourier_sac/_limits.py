"""Every size threshold of the toolkit, named once, with the reason for its value.

Dense linear algebra on an ``n x n`` float64 matrix needs ``8 n^2`` bytes and ``O(n^3)``
time; the structured, sparse or iterative routes cost more per unknown but scale. Each
threshold below is where one route hands over to the other, or where memory would run
out. Timings are single-threaded OpenBLAS on the development machine (one core of a
shared two-core box); they set the scale, not a contract.
"""

from __future__ import annotations

__all__ = [
    "DIVERGENCE_FACTOR",
    "DENSE_SOLVE_MAX",
    "DENSE_SPECTRAL_MAX",
    "COUPLING_LOWRANK_MAX",
    "RADIUS_DENSE_MAX",
    "TD_DENSE_EIG_MAX",
    "TD_DENSE_SA_MAX",
    "DENSE_FACTOR_MAX",
    "GRAM_STATE_MAJOR_MIN",
    "GRAM_HOLD_MAX_BYTES",
    "BLOCK_COPY_MAX_BYTES",
    "DENSITY_HOLD_MAX_BYTES",
    "GRAM_BLOCK_STATES",
    "MANY_RHS",
    "SPARSE_FACTOR_RHS_FRACTION",
    "NOISE_DENSE_SA_MAX",
    "NOISE_CHUNK_ELEMENTS",
    "NOISE_SOLVE_COLUMNS",
    "LANCZOS_BASIS_MAX_BYTES",
    "SAMPLE_CHUNK",
    "ROW_BLOCK_ELEMENTS",
    "GENERATOR_DENSE_MAX_BYTES",
    "TO_DENSE_MAX_BYTES",
    "DENSE_REFERENCE_MAX_BYTES",
]

# ------------------------------------------------------------- dense or not (counts)
#: Sparse ``S x S`` systems (the projected system ``I - discount P_G``, the stationary
#: system) up to this size are solved densely: a dense LU with a LAPACK condition
#: estimate takes about 6 ms and 2 MB at 500 and gives a condition number, which a
#: Krylov solve (with its true-residual checks and fallbacks) does not. Dense input is
#: always solved densely.
DENSE_SOLVE_MAX = 500

#: Exact dense spectral quantities of the low-band blocks up to this many rows: the
#: 2-norm condition of ``M_LL`` (``S * n_low`` rows) and the SVD norm of ``Gamma^LH``
#: (``S * n_high`` columns), about 50 ms at 600. Above, reproducible operator estimates
#: (``onenormest``, ``svds``) that never form the matrix.
DENSE_SPECTRAL_MAX = 600

#: ``Gamma^LH`` is applied in its block-diagonal-plus-rank-``S`` form (``D + F G^T``, with
#: the dense ``S x S`` inverse of the low system inside ``F``) up to this many states:
#: ``F`` holds ``S^2 n_low`` numbers (10 MB at 500 states and 5 low columns) and each
#: product is a few BLAS calls instead of a solve and a dozen small array operations
#: (``coupling_norm`` at ``S = 200``: 16 -> 3 ms). Above, a solve per product.
COUPLING_LOWRANK_MAX = DENSE_SOLVE_MAX

#: Next-state maps ``P_G`` up to this many states get dense eigenvalues for the spectral
#: radius (about 1.4 s and 18 MB at 1500): ARPACK on the highly non-normal ``P_G`` of a projected
#: system can miss or invent the largest eigenvalue, so it is used only above, and checked
#: there against a power-method growth rate.
RADIUS_DENSE_MAX = 1500

#: ``td_step_size(method="auto")`` takes dense eigenvalues of the ``S*K x S*K`` matrix
#: ``M(G)`` up to this size (about 5 s at 2500, ``O((SK)^3)``), else a Gershgorin bound.
TD_DENSE_EIG_MAX = 2500
#: ... and only while ``projected_blocks`` may form the ``SA x SA`` matrix ``P_pi``
#: (128 MB at 4000; the blocks it builds from it are as large again).
TD_DENSE_SA_MAX = 4000

#: When a sparse ``S x S`` system must be factorised (many right-hand sides, or Krylov
#: failed), a dense LU is used up to this many unknowns (about 1.3 s and 128 MB at 4000);
#: above, a sparse LU, since a random transition graph fills a sparse LU in badly and the
#: dense one stays cheaper up to here.
DENSE_FACTOR_MAX = 4000
#: Gram blocks ``V_s`` (``K x K``, one per state) with at least this many basis columns
#: are stored state-major and factorised (and solved) by one LAPACK call per state;
#: narrower ones state-last, by loops over the ``K`` columns vectorised over the states
#: (``_batched``). The loops move ``O(K^3 S)`` data through numpy vector operations and
#: win while a block is small next to the ~5 us of a LAPACK call; the per-state calls
#: win once ``K^3 / 6`` flops dominate. Gram + factor + two solves on random blocks,
#: S = 200 .. 10^4: 0.4-0.6x at K = 17-24, 0.75x at 33, 0.9-1.1x at 48-56, 1.15-1.5x at
#: 64 and 1.25-1.55x at 81 (state-major over state-last time).
GRAM_STATE_MAJOR_MIN = 64

#: A projected system holds its Gram blocks ``V_s`` with their Cholesky factors (one
#: ``8 K^2 S``-byte buffer) up to this many bytes. Above, it keeps only ``O(S K)`` pieces
#: and rebuilds the blocks where they are used, :data:`GRAM_BLOCK_STATES` states at a
#: time (a fixed point uses them twice; at ``K = 17`` a rebuild costs about 3 ms per
#: 1000 states): at ``S = 2 x 10^5, K = 17`` they would take 462 MB, more than the
#: density and policy together. 256 MB keeps them held for every in-memory benchmark
#: (``S = 10^5, A = 256, K = 17``: 231 MB).
GRAM_HOLD_MAX_BYTES = 2**28

#: A projected system keeps contiguous copies of its off-diagonal Gram blocks ``V_LH``
#: and ``V_HL`` (``2 x 8 S L n_high`` bytes, for block-diagonal BSR products: 0.46 and
#: 0.53 ms against 0.75 and 0.79 ms for ``einsum`` on the strided views at ``S = 10^4``,
#: four of them a Lanczos step of ``coupling_norm``) up to this many bytes; above, the
#: products read the views (no copies: up to half the held Gram buffer again).
#: 64 MB keeps the copies for ``S <= 7 x 10^4`` at ``K = 17``.
BLOCK_COPY_MAX_BYTES = 2**26

#: A projected system holds its on-policy density ``N = d pi`` whole (``8 S A`` bytes) up
#: to this size; above, it keeps the state distribution ``d`` and makes ``N``'s rows a
#: block of states at a time from the policy (an ``(S, A)`` product per use, a few per
#: solve), so a streamed solve holds one ``(S, A)`` array, the policy, not two: 205 MB
#: at ``S = 2 x 10^5, A = 128``.
DENSITY_HOLD_MAX_BYTES = 2**27

#: States per block when the Gram blocks are rebuilt (``8 K^2`` bytes each: 9.5 MB at
#: ``K = 17``, with the ``K (K + 1) / 2`` products and the factor in cache-sized pieces).
GRAM_BLOCK_STATES = 4096
#: A solve with more right-hand sides than this factorises a large sparse system once
#: instead of running one Krylov solve per column: a factorisation costs about as much as
#: a few dozen Krylov solves at the sizes where Krylov is chosen, and is then reused.
MANY_RHS = 8
#: Above ``DENSE_FACTOR_MAX`` unknowns a sparse LU (with its fill-in on a random transition
#: graph: about a minute at 10^4 states) is worth it only for at least ``n / 10`` right-hand
#: sides; fewer (a Monte Carlo batch) are solved by Krylov one column at a time (a few
#: milliseconds each at 10^4 states with 5 entries a row).
SPARSE_FACTOR_RHS_FRACTION = 10

#: The Lanczos basis of ``spectral.top_singular_value`` (``coupling_norm``; vectors of
#: the shorter side, ``S * n_low`` entries) holds at most this many bytes before a thick
#: restart: 6 vectors at ``S = 2 x 10^5`` with 5 low columns, so a streamed store's
#: coupling norm fits beside its policy in 1 GB; a run of a few tens of steps restarts
#: only from ``~4 x 10^4`` states on.
LANCZOS_BASIS_MAX_BYTES = 48 * 1024**2
#: The dense route of ``noise_gain`` forms several ``SA x SA`` matrices (200 MB each at
#: 5000); above, only the structured route.
NOISE_DENSE_SA_MAX = 5000
#: Elements per chunk of ``B @ R[:, chunk]`` in the noise analysis, and of the ``(m, S, A)``
#: draws of ``noise_monte_carlo``: 32 MB of float64, so a chunk and its square stay far
#: below memory (and are reused, not freshly touched) while the products stay BLAS-sized.
NOISE_CHUNK_ELEMENTS = 2**22
#: Columns of ``(I - discount P_G)^{-1}`` solved for at once by the exact noise gains (the
#: unit of work a thread takes): 64 Krylov solves, or one triangular solve with the
#: factorisation; 64 columns of ``S = 10^4`` hold 5 MB, and ``S / 64`` blocks keep two
#: threads evenly busy.
NOISE_SOLVE_COLUMNS = 64
#: Sampled TD draws the transitions of this many samples at once (steps * batch): 32 KB of
#: indices, large enough to amortise the vectorised inverse-CDF draw, small enough that a
#: short run draws nothing it does not use.
SAMPLE_CHUNK = 4096

#: Entries of an ``(S, A)`` array turned into a temporary at a time (``entropy``'s
#: ``x log x``: 4 MB), where a whole temporary would double a large policy's memory.
ROW_BLOCK_ELEMENTS = 2**19

# ------------------------------------------------------------------ memory (bytes)
#: Generators build dense ``(S, A, S)`` transitions up to this size and CSR above
#: (``sparse=None``): 256 MiB keeps a dense Garnet comfortably in memory next to the
#: solver's own arrays, while the sparse route is exact and only slower per entry.
GENERATOR_DENSE_MAX_BYTES = 256 * 1024**2
#: ``TabularMDP.to_dense`` refuses to build dense transitions above this (2 GB): a dense
#: array is only for references and tests, and beyond this it would exhaust a laptop.
TO_DENSE_MAX_BYTES = 2e9
#: The dense references (``FixedPoint.coupling``, ``projected_blocks``) refuse to allocate
#: more than this (4 GB): they are independent checks for small problems, and the
#: operator routes (``coupling_operator``, ``solve_fixed_point``) serve large ones.
DENSE_REFERENCE_MAX_BYTES = 4e9

# ------------------------------------------------------------------ numerical limits
#: Mean-path TD is declared divergent once its coefficient error exceeds this multiple of
#: the initial error (or stops being finite): a million-fold growth is far past any
#: transient of a stable iteration (whose error shrinks geometrically), and stops a
#: diverging one long before float64 overflows.
DIVERGENCE_FACTOR = 1e6
