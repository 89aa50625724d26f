"""Random and structured test MDPs whose actions sit on a grid (one axis or a product).

Five families, each returning arrays or :class:`~fourier_sac.mdp.TabularMDP`:

* :func:`reward_shape`: reward arrays ``(S, A)`` that are smooth (band-limited), rough
  (white), smooth plus noise, or multi-peaked along the action axis (or axes);
* :func:`garnet`: random sparse transition graphs whose probabilities change along the
  action axis (every axis of a product grid) at a controlled rate (the ``bandwidth`` of
  their logits);
* :func:`chain_world`: a line or ring of states where the action coordinate is a step size;
* :func:`inverted_pendulum`: the linearised pendulum of the paper's Appendix D on a
  ``(theta, theta_dot)`` grid;
* :func:`point_mass`: a point mass in the plane pushed by a 2-D force, on a
  ``(x, y, vx, vy)`` grid with a ``(n_forces, n_forces)`` product action grid.

On a product grid ``A = A_1 x ... x A_d`` (``n_actions`` a tuple, actions flattened in
row-major order, see :class:`~fourier_sac.mdp.TabularMDP`) the smooth shapes are tensor
products of the per-axis modes below, each of frequency ``<= bandwidth`` (a box in
frequency: :class:`~fourier_sac.basis.FourierBasis`'s ``band="max"``).

Frequencies follow the geometry of the action grid (:func:`~fourier_sac.mdp.action_grid`):
on a periodic grid mode ``k`` is ``cos / sin(pi k (x + 1))`` (the real DFT's modes), on an
interval grid ``cos(pi k (x + 1) / 2)`` (the DCT-II's modes), so "band-limited to ``b``"
means exactly "no energy above frequency ``b``" in :class:`~fourier_sac.basis.FourierBasis`.

Transitions are dense ``(S, A, S)`` when that array fits in :data:`DENSE_MAX_BYTES`
(:data:`~fourier_sac._limits.GENERATOR_DENSE_MAX_BYTES`) and
CSR ``(S*A, S)`` otherwise (``sparse=None``); a sparse build never allocates the dense array.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.polynomial.hermite_e import hermegauss

from ._limits import GENERATOR_DENSE_MAX_BYTES as DENSE_MAX_BYTES
from ._validation import (
    as_float_array,
    as_rng,
    check_action_shape,
    check_grid,
    check_int,
    check_real,
    check_shape,
)
from .errors import ValidationError, ValidationTypeError
from .mdp import TabularMDP, action_grid

__all__ = [
    "REWARD_KINDS",
    "DENSE_MAX_BYTES",
    "reward_shape",
    "garnet",
    "chain_world",
    "inverted_pendulum",
    "point_mass",
]

#: Reward shapes understood by :func:`reward_shape`.
REWARD_KINDS = ("smooth", "rough", "smooth+noise", "multipeak")

# Multipeak rewards: heights are drawn in [_PEAK_LOW, 1] and the valleys sit at
# -_VALLEY before the final rescaling, so every peak is positive and every valley negative.
_PEAK_LOW = 0.5
_VALLEY = 0.5


# --------------------------------------------------------------------------- helpers
def _want_sparse(n_states: int, n_actions: int, sparse) -> bool:
    if sparse is None:
        return 8.0 * n_states * n_states * n_actions > DENSE_MAX_BYTES
    if not isinstance(sparse, (bool, np.bool_)):
        raise ValidationTypeError(f"sparse must be None, True or False, got {sparse!r}")
    return bool(sparse)


def _action_modes(n_actions: int, grid: str, bandwidth: int) -> np.ndarray:
    """Fourier modes of frequency ``<= bandwidth`` on the action grid, ``(A, K)``.

    Frequencies the grid cannot hold (above ``A // 2`` periodic, ``A - 1`` interval) would
    only alias onto lower ones, so they are dropped.
    """
    x = action_grid(n_actions, grid)
    if grid == "periodic":
        kmax = min(bandwidth, n_actions // 2)
        arg = np.pi * np.outer(x + 1.0, np.arange(1, kmax + 1))
        sines = np.sin(arg)
        if kmax >= 1 and 2 * kmax == n_actions:
            # The Nyquist sine vanishes on the grid; keeping it would only add rounding noise.
            sines = sines[:, :-1]
        return np.column_stack([np.ones(n_actions), np.cos(arg), sines])
    kmax = min(bandwidth, n_actions - 1)
    return np.cos(0.5 * np.pi * np.outer(x + 1.0, np.arange(kmax + 1)))


def _product_modes(shape: tuple[int, ...], grid: str, bandwidth: int) -> np.ndarray:
    """Tensor products of the per-axis modes of frequency ``<= bandwidth``, ``(A, K)``.

    Rows are the actions in row-major order, columns the mode index vectors in row-major
    order (``np.kron``); one axis gives :func:`_action_modes` itself.
    """
    modes = _action_modes(shape[0], grid, bandwidth)
    for n in shape[1:]:
        modes = np.kron(modes, _action_modes(n, grid, bandwidth))
    return modes


def _as_action_shape(n_actions, name: str = "n_actions") -> tuple[int, ...]:
    """``n_actions`` (an int, or a tuple of axis sizes) as a tuple of axis sizes."""
    if isinstance(n_actions, (tuple, list, np.ndarray)):
        return check_action_shape(n_actions, name)
    return (check_int(n_actions, name, minimum=1),)


def _scale_unit(r: np.ndarray) -> np.ndarray:
    m = np.abs(r).max()
    return r / m if m > 0 else r


def _distinct_draws(n_rows: int, k: int, n: int, rng: np.random.Generator) -> np.ndarray:
    """``k`` distinct integers in ``[0, n)`` per row, ``(n_rows, k)``, uniform over subsets.

    Floyd's algorithm: a loop over the ``k`` columns only, vectorised over rows, so it
    needs neither an ``(n_rows, n)`` array nor rejection rounds.
    """
    out = np.empty((n_rows, k), dtype=np.int64)
    for i, j in enumerate(range(n - k, n)):
        t = rng.integers(0, j + 1, size=n_rows)
        taken = (out[:, :i] == t[:, None]).any(axis=1)
        out[:, i] = np.where(taken, j, t)
    return out


def _assemble(rows, cols, vals, n_states: int, n_actions: int, sparse: bool):
    """Transitions from (row ``s*A + a``, next state, probability) triples; duplicates add."""
    shape = (n_states * n_actions, n_states)
    if sparse:
        P = sp.coo_matrix((vals, (rows, cols)), shape=shape).tocsr()
        P.eliminate_zeros()
        return P
    P = np.zeros(shape)
    np.add.at(P, (rows, cols), vals)
    return P.reshape(n_states, n_actions, n_states)


def _rewards_for(reward, n_states: int, n_actions: int, grid: str, rng, reward_kwargs: dict,
                 action_shape: tuple[int, ...] | None = None):
    if isinstance(reward, str):
        unknown = sorted(set(reward_kwargs) - set(REWARD_OPTIONS))
        if unknown:
            raise ValidationTypeError(
                f"{', '.join(unknown)}: not a reward option (the reward shapes take "
                f"{', '.join(REWARD_OPTIONS)}; see reward_shape)")
        if action_shape is not None and len(action_shape) > 1:
            reward_kwargs = dict(reward_kwargs, action_shape=action_shape)
        return reward_shape(reward, n_states, n_actions, grid=grid, rng=rng, **reward_kwargs)
    if reward_kwargs:
        raise ValidationTypeError(
            f"reward keyword arguments {sorted(reward_kwargs)} only apply when reward names "
            f"one of {REWARD_KINDS}, got an array"
        )
    r = as_float_array(reward, "reward", ndim=2)
    check_shape(r, (n_states, n_actions), "reward")
    return r


# ---------------------------------------------------------------------- reward_shape
#: The keyword options of :func:`reward_shape` a generator passes on (``reward_kwargs``).
REWARD_OPTIONS = ("noise", "bandwidth", "n_peaks", "peak_width")


def reward_shape(kind: str, n_states: int, n_actions, *, grid: str = "periodic",
                 noise: float = 0.1, bandwidth: int = 2, n_peaks: int = 3,
                 peak_width: float = 0.05, rng=None,
                 action_shape: tuple | None = None) -> np.ndarray:
    """A random reward array with a prescribed shape along the action axis (or axes).

    Parameters
    ----------
    kind : {"smooth", "rough", "smooth+noise", "multipeak"}
        ``"smooth"``: per state, a combination of the grid's Fourier modes of frequency
        ``<= bandwidth`` with independent standard normal coefficients, so it has no
        energy above ``bandwidth`` in :class:`~fourier_sac.basis.FourierBasis` (on a
        product grid: the tensor products of the per-axis modes, frequency
        ``<= bandwidth`` on every axis, a box).
        ``"rough"``: independent standard normal values per ``(s, a)`` (white along the
        axis). ``"smooth+noise"``: the smooth shape (scaled to ``max |r| = 1``) plus
        ``noise`` times white standard normal noise. ``"multipeak"``: the failure the
        paper reports for recommendation systems, ``n_peaks`` narrow maxima with valleys
        of low value between them (see Notes; on a product grid narrow isotropic N-D
        bumps).
    n_states : int
        ``S >= 1``.
    n_actions : int or tuple of int
        ``A >= 1``, or the axis sizes ``(A_1, ..., A_d)`` of a product grid (as
        ``action_shape``).
    grid : {"periodic", "interval"}
        Geometry of the action axis (mode shapes, wrapped or plain peak distances).
    noise : float, >= 0
        Noise level of ``"smooth+noise"`` relative to the smooth part's maximum.
    bandwidth : int, >= 0
        Highest frequency of ``"smooth"`` and ``"smooth+noise"`` (capped at what the grid
        holds: ``A // 2`` periodic, ``A - 1`` interval).
    n_peaks : int, >= 1
        Number of maxima of ``"multipeak"``; needs ``n_actions >= 3 * n_peaks``.
    peak_width : float, > 0
        Standard deviation of each ``"multipeak"`` bump, in action units (the axis has
        length 2); at most a quarter of the guaranteed peak separation (see Notes).
    rng : int, numpy.random.Generator or None
        Seed or generator.
    action_shape : tuple of int, optional
        ``(A_1, ..., A_d)`` with product ``A``: the rewards live on that product grid
        (actions flattened in row-major order, as in
        :class:`~fourier_sac.mdp.TabularMDP`). Default ``(A,)``, or ``n_actions`` when
        that is a tuple; giving both, they must agree. One axis is the 1-D case exactly
        (the same draws).

    Returns
    -------
    r : (S, A) ndarray
        Scaled so that ``max |r| = 1`` over the whole array (a comparable range across
        kinds; the relative sizes of states are kept).

    Notes
    -----
    ``"multipeak"`` is ``1.5 * sum_j h_j exp(-d(x, c_j)^2 / (2 w^2)) - 0.5`` before
    scaling, with heights ``h_j ~ U[0.5, 1]``, ``w = peak_width`` and ``d`` the distance on
    the grid's geometry (wrapped on a periodic grid): peaks are positive, valleys sit at
    -0.5. The centres ``c_j`` are grid points, one per block of ``m = A // n_peaks`` points
    with a random offset, so consecutive centres are at least ``ceil(m / 2)`` grid steps
    apart; centres lie on the grid because a bump between two grid points can tie its two
    neighbours or vanish from the grid altogether. With ``peak_width`` at most a quarter
    of that separation every state has exactly ``n_peaks`` strict local maxima.

    On a product grid the bumps are isotropic Gaussians in the action coordinates,
    ``d`` the Euclidean distance (wrapped per axis on a periodic grid). Along the longest
    axis (the first of the longest) the centres follow the 1-D rule above, so any two
    centres are at least ``ceil(m / 2)`` of that axis' grid steps apart whatever their
    other coordinates, which are uniform grid indices; ``n_peaks`` and ``peak_width``
    are bounded as in 1-D by that axis' size.

    Examples
    --------
    >>> r = reward_shape("multipeak", 2, 32, n_peaks=3, rng=0)
    >>> r.shape, float(np.abs(r).max())
    ((2, 32), 1.0)
    >>> int(((r > np.roll(r, 1, 1)) & (r > np.roll(r, -1, 1))).sum(axis=1)[0])
    3
    >>> s = reward_shape("smooth", 1, 16, bandwidth=2, rng=0)
    >>> bool(np.abs(np.fft.rfft(s[0])[3:]).max() < 1e-12)
    True

    On a 16 x 8 product grid, a smooth reward has no energy above frequency 2 on
    either axis:

    >>> s2 = reward_shape("smooth", 1, (16, 8), bandwidth=2, rng=0).reshape(16, 8)
    >>> e = np.abs(np.fft.rfft2(s2))
    >>> bool(e[3:14].max() < 1e-12 and e[:, 3:].max() < 1e-12)
    True
    """
    if kind not in REWARD_KINDS:
        raise ValidationError(f"kind must be one of {REWARD_KINDS}, got {kind!r}")
    S = check_int(n_states, "n_states", minimum=1)
    shape = _as_action_shape(n_actions)
    A = int(np.prod(shape))
    if action_shape is not None:
        given = check_action_shape(action_shape)
        if int(np.prod(given)) != A:
            raise ValidationError(
                f"action_shape {given} holds {int(np.prod(given))} actions but n_actions is "
                f"{A}; the product of the axis sizes must equal n_actions")
        if len(shape) > 1 and given != shape:
            raise ValidationError(f"action_shape {given} differs from n_actions {shape}; give "
                                  "the product grid once")
        shape = given
    grid = check_grid(grid)
    noise = check_real(noise, "noise", low=0.0)
    bandwidth = check_int(bandwidth, "bandwidth", minimum=0)
    n_peaks = check_int(n_peaks, "n_peaks", minimum=1)
    peak_width = check_real(peak_width, "peak_width", low=0.0, low_open=True)
    rng = as_rng(rng)

    if kind == "rough":
        return _scale_unit(rng.standard_normal((S, A)))
    if kind in ("smooth", "smooth+noise"):
        modes = _product_modes(shape, grid, bandwidth)
        r = _scale_unit(rng.standard_normal((S, modes.shape[1])) @ modes.T)
        if kind == "smooth+noise":
            r = _scale_unit(r + noise * rng.standard_normal((S, A)))
        return r
    if len(shape) > 1:
        return _multipeak_nd(S, shape, grid, n_peaks, peak_width, rng)
    return _multipeak(S, A, grid, n_peaks, peak_width, rng)


def _multipeak(S: int, A: int, grid: str, n_peaks: int, width: float, rng) -> np.ndarray:
    m = A // n_peaks
    if m < 3:
        raise ValidationError(
            f"n_peaks must be <= n_actions // 3 = {A // 3} so that valleys separate the peaks "
            f"on the grid, got {n_peaks}"
        )
    gap = m - m // 2  # guaranteed index distance between consecutive centres
    limit = gap * (2.0 / A) / 4.0
    if width > limit:
        raise ValidationError(
            f"peak_width must be <= {limit:.6g} (a quarter of the guaranteed peak separation "
            f"on {A} actions with n_peaks={n_peaks}) so the peaks stay distinct maxima, "
            f"got {width}"
        )
    jitter = rng.integers(0, m // 2 + 1, size=(S, n_peaks))
    if grid == "periodic":
        offset = rng.integers(0, A, size=(S, 1))
    else:
        offset = rng.integers(0, A - n_peaks * m + 1, size=(S, 1))
    centres = (offset + m * np.arange(n_peaks) + jitter) % A
    heights = rng.uniform(_PEAK_LOW, 1.0, size=(S, n_peaks))
    x = action_grid(A, grid)
    d = x[None, :, None] - x[centres][:, None, :]  # (S, A, n_peaks)
    if grid == "periodic":
        d = (d + 1.0) % 2.0 - 1.0
    bumps = (heights[:, None, :] * np.exp(-0.5 * (d / width) ** 2)).sum(axis=2)
    return _scale_unit((1.0 + _VALLEY) * bumps - _VALLEY)


def _multipeak_nd(S: int, shape: tuple[int, ...], grid: str, n_peaks: int, width: float,
                  rng) -> np.ndarray:
    """Narrow isotropic bumps on a product grid; the 1-D centre rule on the longest axis."""
    axis = int(np.argmax(shape))
    n = shape[axis]
    m = n // n_peaks
    where = f"the longest action axis (axis {axis}, {n} of {shape})"
    if m < 3:
        raise ValidationError(
            f"n_peaks must be <= {n // 3} (a third of {where}) so that valleys separate the "
            f"peaks on the grid, got {n_peaks}")
    gap = m - m // 2
    limit = gap * (2.0 / n) / 4.0
    if width > limit:
        raise ValidationError(
            f"peak_width must be <= {limit:.6g} (a quarter of the guaranteed peak separation "
            f"along {where} with n_peaks={n_peaks}) so the peaks stay distinct maxima, "
            f"got {width}")
    jitter = rng.integers(0, m // 2 + 1, size=(S, n_peaks))
    if grid == "periodic":
        offset = rng.integers(0, n, size=(S, 1))
    else:
        offset = rng.integers(0, n - n_peaks * m + 1, size=(S, 1))
    heights = rng.uniform(_PEAK_LOW, 1.0, size=(S, n_peaks))
    centre = [(offset + m * np.arange(n_peaks) + jitter) % n if i == axis
              else rng.integers(0, size, size=(S, n_peaks)) for i, size in enumerate(shape)]
    coords = action_grid(shape, grid)  # (A, d)
    d2 = np.zeros((S, coords.shape[0], n_peaks))
    for i, size in enumerate(shape):
        diff = coords[None, :, i, None] - action_grid(size, grid)[centre[i]][:, None, :]
        if grid == "periodic":
            diff = (diff + 1.0) % 2.0 - 1.0
        d2 += diff**2
    bumps = (heights[:, None, :] * np.exp(-0.5 * d2 / width**2)).sum(axis=2)
    return _scale_unit((1.0 + _VALLEY) * bumps - _VALLEY)


# ---------------------------------------------------------------------------- garnet
def garnet(n_states: int, n_actions, n_successors: int = 5, *, bandwidth: int | None = 2,
           reward="smooth", discount: float = 0.9, grid: str = "periodic",
           irreducible: bool = True, sparse: bool | None = None, rng=None,
           **reward_kwargs) -> TabularMDP:
    """A Garnet MDP whose transition probabilities vary smoothly along the action axis.

    Each state ``s`` has ``n_successors`` distinct successor states, shared by all its
    actions. For successor ``j``, ``p(j | s, a) = softmax_j(L[s, j, a])`` where
    ``L[s, j, .]`` is a combination of the grid's Fourier modes of frequency
    ``<= bandwidth`` with coefficients ``N(0, 1 / K)`` (``K`` modes, so every logit has unit
    variance whatever the bandwidth): ``bandwidth`` sets how fast the transitions change
    with the action, not how random they are. On a product grid the modes are the tensor
    products of the per-axis modes of frequency ``<= bandwidth`` on every axis (a box,
    ``K = K_1 ... K_d``), so the transitions vary at that rate along each axis.

    Parameters
    ----------
    n_states : int
        ``S >= 1``.
    n_actions : int or tuple of int
        ``A >= 1``, or the axis sizes ``(A_1, ..., A_d)`` of a product action grid
        (``A = A_1 ... A_d`` actions in row-major order; the MDP's ``action_shape``).
        ``(A,)`` gives the same MDP as ``A`` for the same seed.
    n_successors : int
        Successors per state, in ``[1, S]``.
    bandwidth : int >= 0 or None
        Highest logit frequency (on every axis); ``0`` makes the transitions independent
        of the action. ``None`` draws ``p(. | s, a)`` independently per action from a
        flat Dirichlet.
    reward : str or (S, A) array_like
        A :func:`reward_shape` kind (drawn from the same generator after the transitions,
        with ``reward_kwargs``, on the same action grid; its own bandwidth is
        ``reward_shape``'s, not this one) or an explicit reward array.
    discount : float
        In ``[0, 1)``.
    grid : {"periodic", "interval"}
        Geometry of the action axis (of every axis).
    irreducible : bool
        If true (and ``S > 1``), successor 0 of state ``s`` is ``(s + 1) mod S`` and
        keeps probability ``>= 1 / (2 n_successors)`` for every action (half its share
        under a uniform draw), so under *any* policy the cycle ``0 -> 1 -> ... -> S-1 -> 0``
        has positive probability: every state forms one closed communicating class.
    sparse : bool or None
        CSR ``(S*A, S)`` transitions if true, dense ``(S, A, S)`` if false; ``None``
        picks CSR when the dense array would exceed :data:`DENSE_MAX_BYTES`.
    rng : int, numpy.random.Generator or None
        Seed or generator.
    **reward_kwargs
        Passed to :func:`reward_shape` (e.g. ``noise``, ``n_peaks``).

    Returns
    -------
    TabularMDP
        With ``action_shape`` the action grid's axis sizes, and ``S * A * n_successors``
        stored transition entries when sparse.

    Examples
    --------
    >>> mdp = garnet(50, 8, 3, rng=0)
    >>> mdp.n_states, mdp.n_actions, mdp.is_sparse
    (50, 8, False)
    >>> int((mdp.transitions[0] > 0).sum(axis=1).max())
    3
    >>> big = garnet(10_000, 128, 5, rng=0)
    >>> big.is_sparse, big.nnz
    (True, 6400000)

    A 16 x 16 action grid (256 actions, transitions smooth along both axes):

    >>> grid2 = garnet(20, (16, 16), 3, rng=0)
    >>> grid2.n_actions, grid2.action_shape, grid2.actions.shape
    (256, (16, 16), (256, 2))
    """
    S = check_int(n_states, "n_states", minimum=1)
    shape = _as_action_shape(n_actions)
    A = int(np.prod(shape))
    if "action_shape" in reward_kwargs:
        raise ValidationTypeError("garnet takes its action grid as n_actions=(A_1, ..., A_d), "
                                  "not as action_shape")
    k = check_int(n_successors, "n_successors", minimum=1, maximum=S)
    if bandwidth is not None:
        bandwidth = check_int(bandwidth, "bandwidth", minimum=0)
    grid = check_grid(grid)
    if not isinstance(irreducible, (bool, np.bool_)):
        raise ValidationTypeError(f"irreducible must be True or False, got {irreducible!r}")
    use_sparse = _want_sparse(S, A, sparse)
    rng = as_rng(rng)
    ((_, _, succ, p),) = _garnet_blocks(S, shape, k, bandwidth, grid, irreducible, rng, S)
    if use_sparse:
        # 32-bit indices while they fit (scipy would convert 64-bit ones, a copy)
        index = np.int32 if S * A * k < np.iinfo(np.int32).max else np.int64
        indices = np.broadcast_to(succ.astype(index)[:, None, :], (S, A, k)).ravel()
        indptr = np.arange(0, S * A * k + 1, k, dtype=index)
        P = sp.csr_matrix((p.ravel(), indices, indptr), shape=(S * A, S))
    else:
        P = np.zeros((S, A, S))
        P[np.arange(S)[:, None, None], np.arange(A)[None, :, None], succ[:, None, :]] = p
    r = _rewards_for(reward, S, A, grid, rng, reward_kwargs, shape)
    return TabularMDP(P, r, discount, grid=grid, action_shape=shape)


#: Entries of logits :func:`_logits` forms at a time (256 kB, in cache).
_LOGIT_ENTRIES = 2**15


def _logits(coef: np.ndarray, modes_t: np.ndarray) -> np.ndarray:
    """``coef @ modes_t``, (m, K) x (K, A) -> (m, A), by a sum over the ``K`` modes in a
    fixed order: every entry is rounded the same whatever ``m``, so :func:`garnet`'s blocks
    of any size give the same MDP bit for bit (a BLAS product's rounding depends on the
    number of rows, through the kernel that computes each one)."""
    m = coef.shape[0]
    step = max(1, _LOGIT_ENTRIES // modes_t.shape[1])
    out = np.empty((m, modes_t.shape[1]))
    term = np.empty((min(m, step), modes_t.shape[1]))
    for r0 in range(0, m, step):
        r1 = min(m, r0 + step)
        rows, t = out[r0:r1], term[:r1 - r0]
        np.multiply(coef[r0:r1, :1], modes_t[0], out=rows)
        for j in range(1, modes_t.shape[0]):
            np.multiply(coef[r0:r1, j:j + 1], modes_t[j], out=t)
            rows += t
    return out


def _garnet_blocks(S: int, shape: tuple, k: int, bandwidth, grid: str, irreducible: bool,
                   rng: np.random.Generator, chunk_states: int):
    """The transitions of :func:`garnet`, ``chunk_states`` states at a time:
    ``(s0, s1, successors (n, k) sorted, p (n, A, k))`` per block.

    The successors of every state are drawn first, then the logit coefficients (or the
    Dirichlet draws) block after block, each block the next part of one stream: any
    ``chunk_states`` gives the same MDP as one block, and leaves the generator where one
    block leaves it (the rewards are drawn after).
    """
    A = int(np.prod(shape))
    chained = bool(irreducible) and S > 1
    if chained:
        # Offsets 2..S from s cover every state except s + 1, which is pinned as successor 0.
        others = (np.arange(S)[:, None] + 2 + _distinct_draws(S, k - 1, S - 1, rng)) % S
        succ_all = np.concatenate([((np.arange(S) + 1) % S)[:, None], others], axis=1)
    else:
        succ_all = _distinct_draws(S, k, S, rng)
    if bandwidth is not None:
        modes_t = np.ascontiguousarray(_product_modes(shape, grid, bandwidth).T)
        n_modes = modes_t.shape[0]
    for s0 in range(0, S, chunk_states):
        s1 = min(S, s0 + chunk_states)
        n = s1 - s0
        if bandwidth is None:
            g = rng.standard_gamma(1.0, size=(n, A, k))
            p = np.moveaxis(g / g.sum(axis=2, keepdims=True), 2, 1)     # (n, k, A) view
        else:
            coef = rng.standard_normal((n, k, n_modes)) / np.sqrt(n_modes)
            # (n, k, A): successor-major, so the softmax over successors works on
            # contiguous rows of actions
            p = _logits(coef.reshape(n * k, n_modes), modes_t).reshape(n, k, A)
            p -= p.max(axis=1, keepdims=True)
            np.exp(p, out=p)
            p /= p.sum(axis=1, keepdims=True)
        if chained:
            floor = 0.5 / k
            p *= 1.0 - floor
            p[:, 0, :] += floor
        # Canonical CSR wants sorted column indices; permute the probabilities along.
        succ = succ_all[s0:s1]
        order = np.argsort(succ, axis=1)
        succ = np.take_along_axis(succ, order, axis=1)
        p = np.ascontiguousarray(np.swapaxes(p[np.arange(n)[:, None], order], 1, 2))
        yield s0, s1, succ, p


# ----------------------------------------------------------------------- chain_world
def chain_world(n_states: int, n_actions: int, *, ring: bool = False, max_step: int = 2,
                slip: float = 0.1, goal: int | None = None, reward="goal",
                discount: float = 0.9, grid: str = "interval", sparse: bool | None = None,
                rng=None, **reward_kwargs) -> TabularMDP:
    """States on a line or a ring; the action coordinate is a signed step size.

    Action ``a`` at coordinate ``x_a`` moves the agent by
    ``round(x_a * max_step)`` states (rounded half away from zero) with probability
    ``1 - slip``; with probability ``slip`` the move is lost and the agent instead stays,
    steps one state left or one state right, each with probability ``slip / 3``. Moves
    are clamped at the ends of a line and wrap on a ring.

    The action grid has one axis only (a step along a line has one coordinate); for
    product action grids see :func:`garnet` and :func:`point_mass`.

    Parameters
    ----------
    n_states, n_actions : int
        ``S >= 1`` and ``A >= 1`` (an int: one action axis).
    ring : bool
        Wrap around instead of clamping.
    max_step : int, >= 0
        The largest move, taken at ``x = +-1`` (reached up to rounding at the outermost
        grid points).
    slip : float in [0, 1]
    goal : int, optional
        The rewarded state for ``reward="goal"``: default ``S - 1`` on a line, ``S // 2``
        on a ring.
    reward : "goal", a :func:`reward_shape` kind, or (S, A) array_like
        ``"goal"``: ``r(goal, a) = 1`` for every action, 0 elsewhere.
    discount : float
    grid : {"periodic", "interval"}
        Action-grid geometry (``"interval"``: a step size is not periodic).
    sparse : bool or None
        As in :func:`garnet`.
    rng : int, numpy.random.Generator or None
        Used only to draw a :func:`reward_shape` reward; the transitions and the goal
        reward are deterministic functions of the arguments.
    **reward_kwargs
        Passed to :func:`reward_shape`.

    Returns
    -------
    TabularMDP

    Examples
    --------
    >>> mdp = chain_world(5, 3, max_step=1, slip=0.0)
    >>> mdp.actions
    array([-0.66666667,  0.        ,  0.66666667])
    >>> mdp.transitions[2].argmax(axis=1)
    array([1, 2, 3])
    >>> mdp.transitions[4, 2]
    array([0., 0., 0., 0., 1.])
    >>> mdp.rewards[:, 0]
    array([0., 0., 0., 0., 1.])
    """
    S = check_int(n_states, "n_states", minimum=1)
    if isinstance(n_actions, (tuple, list, np.ndarray)):
        raise ValidationTypeError(f"n_actions must be an integer: chain_world has one action "
                                  f"axis (a step size), got {n_actions!r}")
    A = check_int(n_actions, "n_actions", minimum=1)
    if not isinstance(ring, (bool, np.bool_)):
        raise ValidationTypeError(f"ring must be True or False, got {ring!r}")
    max_step = check_int(max_step, "max_step", minimum=0)
    slip = check_real(slip, "slip", low=0.0, high=1.0)
    grid = check_grid(grid)
    if goal is None:
        goal = S // 2 if ring else S - 1
    goal = check_int(goal, "goal", minimum=0, maximum=S - 1)
    use_sparse = _want_sparse(S, A, sparse)
    rng = as_rng(rng)     # checked even when the goal reward draws nothing

    v = action_grid(A, grid) * max_step
    # The slack keeps exact halves (x * max_step = 0.5 up to rounding) rounding outward.
    step = (np.sign(v) * np.floor(np.abs(v) + 0.5 + 1e-9)).astype(np.int64)

    s = np.arange(S)[:, None, None]
    moves = np.concatenate([np.broadcast_to(step[:, None], (A, 1)),
                            np.broadcast_to(np.array([[0, -1, 1]]), (A, 3))], axis=1)
    target = s + moves[None, :, :]  # (S, A, 4): the intended move, then the three slips
    target = target % S if ring else np.clip(target, 0, S - 1)
    probs = np.broadcast_to(np.array([1.0 - slip] + [slip / 3.0] * 3), target.shape)
    rows = np.broadcast_to((np.arange(S)[:, None] * A + np.arange(A))[:, :, None], target.shape)
    P = _assemble(rows.ravel(), target.ravel(), probs.ravel(), S, A, use_sparse)

    if isinstance(reward, str) and reward == "goal":
        if reward_kwargs:
            raise ValidationTypeError(
                f"reward keyword arguments {sorted(reward_kwargs)} only apply when reward "
                f"names one of {REWARD_KINDS}, got 'goal'"
            )
        r = np.zeros((S, A))
        r[goal] = 1.0
    else:
        if isinstance(reward, str) and reward not in REWARD_KINDS:
            raise ValidationError(f"reward must be 'goal' or one of {REWARD_KINDS}, got {reward!r}")
        r = _rewards_for(reward, S, A, grid, rng, reward_kwargs)
    return TabularMDP(P, r, discount, grid=grid)


# ------------------------------------------------------------------ inverted_pendulum
def inverted_pendulum(n_angles: int = 15, n_velocities: int = 15, n_actions: int = 21, *,
                      dt: float = 0.05, z1: float = 9.81, z2: float = 1.0,
                      noise_std: float = 0.0, noise_nodes: int = 5, max_angle: float = 0.5,
                      max_velocity: float = 2.0, max_control: float = 10.0,
                      angle_cost: float = 1.0, velocity_cost: float = 0.1,
                      control_cost: float = 0.01, discount: float = 0.95,
                      grid: str = "interval", sparse: bool | None = None) -> TabularMDP:
    """The linearised inverted pendulum of the paper's Appendix D on a state grid.

    Near the upright position the appendix writes ``theta'' = Z1 theta + Z2 u + Z3 eps_u``.
    One semi-implicit Euler step of length ``dt`` gives

    ``theta_dot' = theta_dot + dt (z1 theta + z2 u + e)``, ``theta' = theta + dt theta_dot'``

    with ``e = Z3 eps_u ~ N(0, noise_std^2)``. The next continuous state, clipped to the
    grid's box, is spread onto the 4 corners of its grid cell with bilinear weights, which
    are exact probabilities and keep the mean of the next state on the grid (away from
    the clipped edges). With ``noise_std > 0`` the spread is averaged over the
    ``noise_nodes`` nodes of a Gauss-Hermite rule for ``e``.

    Parameters
    ----------
    n_angles, n_velocities : int, >= 2
        Grid sizes. The state index is ``s = i * n_velocities + j`` for the angle
        ``linspace(-max_angle, max_angle, n_angles)[i]`` and the angular velocity
        ``linspace(-max_velocity, max_velocity, n_velocities)[j]``; odd sizes put the
        upright state ``(0, 0)`` on the grid, at ``s = S // 2``.
    n_actions : int, >= 1
        Action grid size; the control is ``u = max_control * x_a``. An odd interval grid
        (or an even periodic one) contains ``u = 0``.
    dt : float, > 0
        Time step (s).
    z1 : float
        ``Z1 = g / l`` (1/s^2): default a 1 m pendulum under ``g = 9.81``. Positive
        makes the upright state unstable.
    z2 : float
        ``Z2 = 1 / (m l^2)``: default unit mass and length, ``u`` a torque (N m).
    noise_std : float, >= 0
        Standard deviation of the angular-acceleration disturbance ``Z3 eps_u``
        (rad/s^2; ``Z3`` is absorbed into it).
    noise_nodes : int, >= 1
        Gauss-Hermite nodes used when ``noise_std > 0``.
    max_angle, max_velocity, max_control : float, > 0
        Half-widths of the angle (rad) and velocity (rad/s) grids, and the largest
        control. The defaults satisfy ``z2 max_control > z1 max_angle``: the control can
        overcome gravity everywhere on the grid.
    angle_cost, velocity_cost, control_cost : float, >= 0
        ``r(s, a) = -(angle_cost theta^2 + velocity_cost theta_dot^2 + control_cost u^2)``,
        the appendix's quadratic reward read as a cost: ``r <= 0``, 0 at the upright
        state with zero control.
    discount : float
    grid : {"periodic", "interval"}
        Action-grid geometry (``"interval"``: a control range is not periodic).
    sparse : bool or None
        As in :func:`garnet`.

    Returns
    -------
    TabularMDP

    Examples
    --------
    >>> mdp = inverted_pendulum(5, 5, 3)
    >>> mdp.n_states, mdp.n_actions
    (25, 3)
    >>> float(mdp.transitions[12, 1, 12])  # upright, no control: stays upright
    1.0
    >>> float(mdp.rewards.max()), int(mdp.rewards.argmax())
    (0.0, 37)
    """
    na = check_int(n_angles, "n_angles", minimum=2)
    nv = check_int(n_velocities, "n_velocities", minimum=2)
    A = check_int(n_actions, "n_actions", minimum=1)
    dt = check_real(dt, "dt", low=0.0, low_open=True)
    z1 = check_real(z1, "z1")
    z2 = check_real(z2, "z2")
    noise_std = check_real(noise_std, "noise_std", low=0.0)
    noise_nodes = check_int(noise_nodes, "noise_nodes", minimum=1)
    max_angle = check_real(max_angle, "max_angle", low=0.0, low_open=True)
    max_velocity = check_real(max_velocity, "max_velocity", low=0.0, low_open=True)
    max_control = check_real(max_control, "max_control", low=0.0, low_open=True)
    angle_cost = check_real(angle_cost, "angle_cost", low=0.0)
    velocity_cost = check_real(velocity_cost, "velocity_cost", low=0.0)
    control_cost = check_real(control_cost, "control_cost", low=0.0)
    grid = check_grid(grid)
    S = na * nv
    use_sparse = _want_sparse(S, A, sparse)

    theta_axis = np.linspace(-max_angle, max_angle, na)
    omega_axis = np.linspace(-max_velocity, max_velocity, nv)
    theta = np.repeat(theta_axis, nv)[:, None, None]  # (S, 1, 1)
    omega = np.tile(omega_axis, na)[:, None, None]
    u = (max_control * action_grid(A, grid))[None, :, None]  # (1, A, 1)
    if noise_std > 0:
        z, w = hermegauss(noise_nodes)
        e, we = noise_std * z, w / w.sum()
    else:
        e, we = np.zeros(1), np.ones(1)
    e = e[None, None, :]  # (1, 1, n_nodes)

    omega_next = omega + dt * (z1 * theta + z2 * u + e)  # (S, A, n_nodes)
    theta_next = theta + dt * omega_next
    i, ti = _cell(theta_next, -max_angle, max_angle, na)
    j, tj = _cell(omega_next, -max_velocity, max_velocity, nv)

    # The 4 corners of each cell, last axis: (i, j), (i+1, j), (i, j+1), (i+1, j+1).
    cols = np.stack([i * nv + j, (i + 1) * nv + j, i * nv + j + 1, (i + 1) * nv + j + 1], -1)
    vals = np.stack([(1 - ti) * (1 - tj), ti * (1 - tj), (1 - ti) * tj, ti * tj], -1)
    vals = vals * we[None, None, :, None]
    rows = np.broadcast_to((np.arange(S)[:, None] * A + np.arange(A))[:, :, None, None],
                           cols.shape)
    P = _assemble(rows.ravel(), cols.ravel(), vals.ravel(), S, A, use_sparse)

    r = -(angle_cost * theta[:, :, 0] ** 2 + velocity_cost * omega[:, :, 0] ** 2
          + control_cost * u[:, :, 0] ** 2)
    return TabularMDP(P, r, discount, grid=grid)


def _cell(y: np.ndarray, lo: float, hi: float, n: int):
    """Lower cell index in ``[0, n - 2]`` and fraction in ``[0, 1]`` of ``y`` on ``linspace``."""
    pos = (np.clip(y, lo, hi) - lo) / (hi - lo) * (n - 1)
    # Snap rounding dust so that a state landing on a grid point (the upright state at
    # rest) gets probability exactly 1 there rather than 1 - 1e-16 and a stray neighbour.
    near = np.rint(pos)
    pos = np.where(np.abs(pos - near) < 1e-9, near, pos)
    idx = np.clip(np.floor(pos).astype(np.int64), 0, n - 2)
    return idx, pos - idx


# ------------------------------------------------------------------------ point_mass
def point_mass(n_positions: int = 5, n_velocities: int = 5, n_forces: int = 5, *,
               dt: float = 0.1, mass: float = 1.0, friction: float = 0.5,
               max_position: float = 1.0, max_velocity: float = 1.0, max_force: float = 1.0,
               position_cost: float = 1.0, velocity_cost: float = 0.1,
               force_cost: float = 0.01, discount: float = 0.95, grid: str = "interval",
               sparse: bool | None = None) -> TabularMDP:
    """A point mass in the plane pushed by a 2-D force: a product action grid.

    The state is the position and velocity ``(x, y, vx, vy)``, the action the force
    ``(ux, uy)`` on a ``(n_forces, n_forces)`` grid. One semi-implicit Euler step of
    length ``dt`` with linear friction gives, per axis,

    ``v' = v + dt (u / mass - friction v)``, ``p' = p + dt v'``.

    Positions and velocities are then clipped to their grids' boxes: the walls of the
    square ``[-max_position, max_position]^2`` stop the mass there (it does not wrap
    around), and the speed per axis saturates at ``max_velocity``. As in
    :func:`inverted_pendulum`, the next continuous state is spread onto the 16 corners of
    its 4-D grid cell with multilinear weights (a product of the per-axis linear
    weights), which are exact probabilities and keep the mean of the next state on the
    grid away from the clipped edges. The dynamics are deterministic otherwise.

    Parameters
    ----------
    n_positions, n_velocities : int, >= 2
        Grid points per position and per velocity axis; ``S = n_positions^2
        n_velocities^2``. The state index is row-major over ``(x, y, vx, vy)``:
        ``s = ((i * n_positions + j) * n_velocities + k) * n_velocities + l`` for
        ``x = linspace(-max_position, max_position, n_positions)[i]``, ``y`` its ``j``-th
        point, and ``vx, vy`` the ``k``-th and ``l``-th points of
        ``linspace(-max_velocity, max_velocity, n_velocities)``. Odd sizes put the rest
        state at the origin on the grid, at ``s = S // 2``.
    n_forces : int, >= 1
        Force grid points per axis: ``action_shape = (n_forces, n_forces)``, action
        ``a = p * n_forces + q`` the force ``max_force * (x_p, x_q)`` on the action grid
        (:func:`~fourier_sac.mdp.action_grid`). An odd interval grid contains ``u = 0``
        (at ``a = A // 2``).
    dt : float, > 0
        Time step (s).
    mass : float, > 0
    friction : float, >= 0
        Linear friction rate (1/s): the velocity decays as ``exp(-friction t)`` without
        force.
    max_position, max_velocity, max_force : float, > 0
        Half-widths of the position and velocity grids, and the largest force per axis.
    position_cost, velocity_cost, force_cost : float, >= 0
        ``r(s, a) = -(position_cost |p|^2 + velocity_cost |v|^2 + force_cost |u|^2)``: a
        quadratic cost, 0 at rest at the origin with zero force.
    discount : float
    grid : {"periodic", "interval"}
        Action-grid geometry of both force axes (``"interval"``: a force range is not
        periodic).
    sparse : bool or None
        As in :func:`garnet`; at most ``16`` stored entries per row.

    Returns
    -------
    TabularMDP
        With ``action_shape = (n_forces, n_forces)``.

    Examples
    --------
    >>> mdp = point_mass(3, 3, 3)
    >>> mdp.n_states, mdp.n_actions, mdp.action_shape
    (81, 9, (3, 3))
    >>> float(mdp.transitions[40, 4, 40])  # at rest at the origin, no force: stays
    1.0
    >>> mdp.actions[4].tolist(), float(mdp.rewards.max()), int(mdp.rewards.argmax())
    ([0.0, 0.0], 0.0, 364)
    """
    npos = check_int(n_positions, "n_positions", minimum=2)
    nvel = check_int(n_velocities, "n_velocities", minimum=2)
    nf = check_int(n_forces, "n_forces", minimum=1)
    dt = check_real(dt, "dt", low=0.0, low_open=True)
    mass = check_real(mass, "mass", low=0.0, low_open=True)
    friction = check_real(friction, "friction", low=0.0)
    max_position = check_real(max_position, "max_position", low=0.0, low_open=True)
    max_velocity = check_real(max_velocity, "max_velocity", low=0.0, low_open=True)
    max_force = check_real(max_force, "max_force", low=0.0, low_open=True)
    position_cost = check_real(position_cost, "position_cost", low=0.0)
    velocity_cost = check_real(velocity_cost, "velocity_cost", low=0.0)
    force_cost = check_real(force_cost, "force_cost", low=0.0)
    grid = check_grid(grid)
    shape = (nf, nf)
    S, A = npos**2 * nvel**2, nf * nf
    use_sparse = _want_sparse(S, A, sparse)

    p_axis = np.linspace(-max_position, max_position, npos)
    v_axis = np.linspace(-max_velocity, max_velocity, nvel)
    sizes = (npos, npos, nvel, nvel)
    idx = np.indices(sizes).reshape(4, S)
    x, y = p_axis[idx[0]][:, None], p_axis[idx[1]][:, None]  # (S, 1)
    vx, vy = v_axis[idx[2]][:, None], v_axis[idx[3]][:, None]
    u = max_force * action_grid(shape, grid)  # (A, 2)
    ux, uy = u[None, :, 0], u[None, :, 1]  # (1, A)

    vx_next = vx + dt * (ux / mass - friction * vx)  # (S, A)
    vy_next = vy + dt * (uy / mass - friction * vy)
    x_next = x + dt * vx_next
    y_next = y + dt * vy_next
    cells = [_cell(x_next, -max_position, max_position, npos),
             _cell(y_next, -max_position, max_position, npos),
             _cell(vx_next, -max_velocity, max_velocity, nvel),
             _cell(vy_next, -max_velocity, max_velocity, nvel)]
    cols, vals = _multilinear(cells, sizes)  # (S, A, 16)
    rows = np.broadcast_to((np.arange(S)[:, None] * A + np.arange(A))[:, :, None], cols.shape)
    P = _assemble(rows.ravel(), cols.ravel(), vals.ravel(), S, A, use_sparse)

    # 0.0 - cost rather than -cost: the rest state's reward is +0.0, not -0.0
    r = 0.0 - (position_cost * (x**2 + y**2) + velocity_cost * (vx**2 + vy**2)
               + force_cost * (ux**2 + uy**2))
    return TabularMDP(P, r, discount, grid=grid, action_shape=shape)


def _multilinear(cells, sizes):
    """Corners and weights of multilinear interpolation on a row-major product grid.

    ``cells`` holds one ``(index, fraction)`` pair per axis (from :func:`_cell`), each
    ``(...)``; returns the flat corner indices and their weights, ``(..., 2^k)``, corners
    in row-major order of their ``{0, 1}^k`` offsets.
    """
    strides = np.cumprod((1,) + tuple(sizes[:0:-1]))[::-1]
    cols = np.zeros(cells[0][0].shape + (1,), dtype=np.int64)
    vals = np.ones(cells[0][0].shape + (1,))
    for (i, t), stride in zip(cells, strides, strict=True):
        cols = np.concatenate([cols + (i * stride)[..., None],
                               cols + ((i + 1) * stride)[..., None]], axis=-1)
        vals = np.concatenate([vals * (1.0 - t)[..., None], vals * t[..., None]], axis=-1)
    return cols, vals
