"""The claims atlas: every claim decided over a grid of problem families.

A verdict reached on one seeded family can be wrong in general. :func:`claims_atlas`
evaluates every claim of :data:`ATLAS_CLAIMS` in every cell of a grid over the axes of
:data:`AXES` (MDP family, how the transitions vary along the action axis, the reward's
shape, the density, the temperature, the discount, the basis, the cutoff and the number
of action axes), on ``n_seeds`` random problems per cell, and returns a tidy table with
one row per (claim, cell): the claim's measure aggregated over the seeds (``value``, the
median) and the fraction of seeds where the claim holds (``holds``).
:func:`atlas_verdicts` reads from that table the region where each claim holds.

Every measure is computed by a route that does not assume the claim's answer: a closed
form is checked against dense linear algebra on the explicit ``SA x SA`` matrices; a
statement about an algorithm is checked by running the algorithm (projected value
iteration, expected TD); a filter's response is measured by applying its matrix to the
grid's modes, a kernel's transform by an FFT of the sampled kernel. The column
:attr:`AtlasClaim.route` of :func:`atlas_claims` says which.

The grid is a union of planes through a base cell (:data:`BASE`): every axis varied alone,
and the pairs of :data:`PLANES` crossed. An axis a claim does not depend on (the filter
claims do not depend on the MDP) is left empty in its rows.

Examples
--------
>>> import fourier_sac as fs
>>> df = fs.claims_atlas(claims=["C3"], small=True, progress=False)
>>> list(df.columns[:4])
['claim', 'family', 'mdp', 'transitions']
>>> bool((df.holds == 0).all())          # classic = band-limited without high-band content
True
"""

from __future__ import annotations

import itertools
import json
import math
import os
import time
import warnings
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import scipy.linalg as sla

from ._lazy import pandas as pd
from ._linalg import IllConditionedWarning
from ._validation import check_int
from .basis import FourierBasis
from .bellman import exact_soft_q, soft_value_iteration
from .densities import density_by_name
from .errors import SingularSystemError, ValidationError
from .filters import gaussian_kernel_filter, separable_sinc_filter, sinc_filter
from .fixed_point import block_closed_form, dense_fixed_point, projected_blocks, solve_fixed_point
from .generators import chain_world, garnet, inverted_pendulum, point_mass, reward_shape
from .mdp import TabularMDP
from .policies import uniform_policy
from .provenance import append_csv_rows, first_difference, read_provenance
from .targets import Target

__all__ = ["AXES", "BASE", "PLANES", "SMALL_AXES", "AtlasClaim", "ATLAS_CLAIMS", "atlas_grid",
           "atlas_problem", "claims_atlas", "atlas_verdicts", "atlas_claims", "atlas_plane",
           "ATLAS_COLUMNS"]

#: The axes of the atlas and their values in the default grid.
AXES: dict[str, tuple] = {
    "mdp": ("garnet", "chain", "ring", "pendulum", "point-mass"),
    "transitions": ("independent", "smooth1", "smooth2", "smooth4", "per-action"),
    "reward": ("smooth", "multipeak", "rough"),
    "density": ("on-policy", "discounted", "broader", "narrower", "replay"),
    "temperature": (0.1, 0.3, 2.0),
    "discount": (0.5, 0.9, 0.99),
    "basis": ("dft", "dct"),
    "cutoff": (1, 2),
    "action_dims": (1, 2),
}

#: The values of the ``small=True`` grid (a minute on two cores, for the tests).
SMALL_AXES: dict[str, tuple] = {
    "mdp": ("garnet", "chain", "point-mass"),
    "transitions": ("independent", "smooth2", "per-action"),
    "reward": ("smooth", "rough"),
    "density": ("on-policy", "broader", "narrower"),
    "temperature": (0.3, 2.0),
    "discount": (0.5, 0.9),
    "basis": ("dft", "dct"),
    "cutoff": (1,),
    "action_dims": (1, 2),
}

#: The cell every plane passes through.
BASE: dict = dict(mdp="garnet", transitions="smooth2", reward="smooth", density="on-policy",
                  temperature=0.3, discount=0.9, basis="dft", cutoff=1, action_dims=1)

#: Pairs of axes crossed in full (the other axes at :data:`BASE`).
PLANES: tuple[tuple[str, str], ...] = (
    ("density", "temperature"), ("mdp", "density"), ("transitions", "reward"),
    ("discount", "temperature"), ("mdp", "temperature"), ("basis", "action_dims"),
    ("transitions", "density"), ("mdp", "discount"), ("cutoff", "action_dims"),
    ("density", "discount"),
)
SMALL_PLANES: tuple[tuple[str, str], ...] = (("density", "temperature"), ("mdp", "density"))

#: Seeds per cell: every cell of the default grid costs well under a second per seed.
N_SEEDS = 10
SMALL_SEEDS = 3

#: The transitions axis: Garnet logit bandwidth (``None``: independent per action).
_BANDWIDTH = {"independent": 0, "smooth1": 1, "smooth2": 2, "smooth4": 4, "per-action": None}
#: Families whose transitions come from their own dynamics, and their action axes.
_DYNAMICS = {"chain": 1, "ring": 1, "pendulum": 1, "point-mass": 2}
#: Actions per axis for one and for two action axes; problem sizes (dense routes need
#: ``S A`` up to about a thousand).
_ACTIONS = {1: (16,), 2: (6, 6)}
_N_STATES = 10
#: The density axis: ``broader`` / ``narrower`` behaviour policies at these temperature factors.
_BEHAVIOUR_FACTOR = {"broader": 4.0, "narrower": 0.25}
#: A Gram matrix ``V = Phi^T N Phi`` worse conditioned than this leaves a cell undecided: the
#: dense measures (eigenvalues of ``V^{-1} Delta``, ``Gamma^LH``) lose more than six of
#: sixteen digits there (a density that all but vanishes on some actions).
GRAM_CONDITION_MAX = 1e10
#: Temperature of claim C4's "high entropy".
_HOT = 1e4

AXIS_NAMES = tuple(AXES)
ATLAS_COLUMNS = ("claim", "family") + AXIS_NAMES + ("n_seeds", "n_decided", "value", "holds",
                                                   "seconds", "undecided")
#: Bumped whenever a measure or rule changes: a results file of another version is refused.
ATLAS_VERSION = 2


# ----------------------------------------------------------------------------- problems

def _canonical(cell: dict) -> dict:
    """Fill the axes a family fixes itself (its dynamics, its number of action axes)."""
    cell = dict(cell)
    if cell.get("mdp") in _DYNAMICS:
        cell["transitions"] = "dynamics"
        cell["action_dims"] = _DYNAMICS[cell["mdp"]]
    return cell


def atlas_problem(cell: dict, seed: int) -> tuple[TabularMDP, FourierBasis]:
    """The MDP and basis of one atlas cell and seed.

    ``cell`` holds the MDP axes of :data:`AXES` (``mdp``, ``transitions``, ``reward``,
    ``discount``, ``basis``, ``cutoff``, ``action_dims``; missing ones from :data:`BASE`).
    Sizes: 10 states (the pendulum 5 x 5, the point mass 2^4 = 16), 16 actions on one axis
    or 6 x 6 on two; the basis has maximum frequency ``cutoff + 2`` per axis (box band), or
    the highest the grid holds (cutoff 2 on a 6 x 6 DFT grid gives the complete basis),
    DFT on a periodic grid or DCT on an interval. The reward is drawn by
    :func:`~fourier_sac.generators.reward_shape` for every family (the physical families'
    own costs are replaced, so that the reward axis means the same everywhere) and scaled
    to ``max |r| = 1``, so temperatures compare across families. Transitions and reward
    are drawn from separate streams of the seed: cells that differ only in the density,
    temperature, discount or cutoff share the MDP, and cells that differ only in the
    transitions share the reward's random numbers.

    Examples
    --------
    >>> mdp, basis = atlas_problem(dict(mdp="ring"), 0)
    >>> mdp.n_states, mdp.n_actions, mdp.grid, basis.n_low, basis.n_columns
    (10, 16, 'periodic', 3, 7)
    """
    c = _canonical({**BASE, **cell})
    for name in ("mdp", "transitions", "reward", "basis"):
        known = AXES[name] + (("dynamics",) if name == "transitions" else ())
        if c[name] not in known:
            raise ValidationError(f"{name}: unknown value {c[name]!r}; known: {', '.join(known)}")
    if c["action_dims"] not in _ACTIONS:
        raise ValidationError(f"action_dims must be one of {sorted(_ACTIONS)}, got "
                              f"{c['action_dims']!r}")
    grid = "periodic" if c["basis"] == "dft" else "interval"
    shape = _ACTIONS[int(c["action_dims"])]
    A = int(np.prod(shape))
    # separate streams, so that the reward of a seed does not depend on how many numbers
    # the transitions drew
    rng = np.random.default_rng([int(seed), 1])
    reward_rng = np.random.default_rng([int(seed), 2])
    discount = float(c["discount"])
    kind = c["mdp"]
    if kind == "garnet":
        n_actions = shape if len(shape) > 1 else A
        mdp = garnet(_N_STATES, n_actions, 4, bandwidth=_BANDWIDTH[c["transitions"]],
                     discount=discount, grid=grid, rng=rng)
    elif kind in ("chain", "ring"):
        mdp = chain_world(_N_STATES, A, ring=kind == "ring", discount=discount, grid=grid)
    elif kind == "pendulum":
        mdp = inverted_pendulum(5, 5, A, discount=discount, grid=grid)
    else:
        mdp = point_mass(2, 2, shape[0], discount=discount, grid=grid)
    reward = reward_shape(c["reward"], mdp.n_states, A, grid=grid, rng=reward_rng,
                          action_shape=shape if len(shape) > 1 else None)
    reward = reward / max(np.abs(reward).max(), 1e-300)
    mdp = TabularMDP(mdp.transitions, reward, discount, initial=mdp.initial, grid=grid,
                     action_shape=mdp.action_shape)
    cutoff = int(c["cutoff"])
    # two frequencies above the cutoff, or as many as the grid holds (then complete)
    top = shape[0] // 2 if c["basis"] == "dft" else shape[0] - 1
    basis = FourierBasis(shape if len(shape) > 1 else A, cutoff, min(cutoff + 2, top),
                         kind=c["basis"], band="max")
    return mdp, basis


class _Problem:
    """One (cell, seed): the MDP, its soft-optimal policy, densities and dense blocks,
    computed once and shared by every claim evaluated there."""

    def __init__(self, cell: dict, seed: int):
        self.cell = _canonical({**BASE, **cell})
        self.seed = int(seed)
        self.mdp, self.basis = atlas_problem(self.cell, seed)
        self.temperature = float(self.cell["temperature"])
        self._blocks: dict = {}

    @cached_property
    def policy(self) -> np.ndarray:
        return soft_value_iteration(self.mdp, self.temperature).policy

    def density(self, policy=None) -> np.ndarray:
        pi = self.policy if policy is None else policy
        name = self.cell["density"]
        if name in _BEHAVIOUR_FACTOR:
            return density_by_name(self.mdp, pi, "behaviour",
                                   behaviour_factor=_BEHAVIOUR_FACTOR[name])
        return density_by_name(self.mdp, pi, name)

    def blocks(self, target="classic", policy_key="soft", temperature=None,
               density_policy=None):
        """Dense projected blocks (explicit ``P_pi`` and ``Phi``) for a target and policy,
        weighted by the cell's density of that policy (or of ``density_policy``)."""
        key = (str(target), policy_key, temperature, density_policy)
        if key not in self._blocks:
            pi = self.policy_for(policy_key, temperature)
            weights = pi if density_policy is None else self.policy_for(density_policy)
            tgt = target
            if target == "raw-sinc":
                tgt = Target.sinc(pi, self.mdp.grid, 2, normalize=False,
                                  action_shape=self.mdp.action_shape
                                  if len(self.mdp.action_shape) > 1 else None)
            T = self.temperature if temperature is None else temperature
            blk = projected_blocks(self.mdp, pi, self.basis, T, tgt, self.density(weights))
            cond = np.linalg.cond(blk.V)
            if not cond <= GRAM_CONDITION_MAX:
                raise SingularSystemError(f"the Gram matrix V has condition {cond:.3g}")
            self._blocks[key] = blk
        return self._blocks[key]

    def policy_for(self, key, temperature=None) -> np.ndarray:
        if key == "soft" and temperature is None:
            return self.policy
        if key == "soft":
            return soft_value_iteration(self.mdp, temperature).policy
        if key == "uniform":
            return uniform_policy(self.mdp.n_states, self.mdp.n_actions)
        if key == "low-band":
            return self.low_band_policy
        raise ValueError(key)

    @cached_property
    def low_band_policy(self) -> np.ndarray:
        """A non-uniform policy with no high-band content (random low-band perturbation)."""
        rng = np.random.default_rng([self.seed, 1])
        low = self.basis.low
        pert = rng.standard_normal((self.mdp.n_states, low.shape[1] - 1)) @ low[:, 1:].T
        A = self.mdp.n_actions
        return 1 / A + 0.5 / A * pert / np.abs(pert).max(axis=1, keepdims=True)


# --------------------------------------------------------------------- the measures

_EPS = np.finfo(float).eps


def _coupling_matrix(blk) -> np.ndarray:
    """Dense ``Gamma^LH = M_LL^{-1} M_LH`` from the explicit blocks (band-major)."""
    return np.linalg.solve(blk.block("M", "LL"), blk.block("M", "LH"))


def _pvi_growth(blk, n_iter: int = 600) -> float:
    """Run projected value iteration ``omega <- omega + V^{-1}(r_soft - M omega)`` on its
    error from a seeded random start; the growth rate of the error per iteration."""
    B = np.eye(blk.M.shape[0]) - np.linalg.solve(blk.V, blk.M)
    e = np.random.default_rng(0).standard_normal(B.shape[0])
    e /= np.linalg.norm(e)
    logs = np.empty(n_iter)
    for i in range(n_iter):
        e = B @ e
        ne = np.linalg.norm(e)
        if ne == 0.0 or not np.isfinite(ne):
            return 0.0 if ne == 0.0 else np.inf
        logs[i] = np.log(ne)
        e /= ne
    return float(np.exp(logs[n_iter // 2:].mean()))


def _td_iterations(blk, step: float, tol: float = 1e-6, max_power: int = 24) -> float:
    """Iterations of expected TD ``omega <- omega + step (r_soft - M omega)`` from zero until
    the low-band error first falls below ``tol`` times its start (``inf`` past ``2^24``).

    The iterates are exact: ``e_n = B^n e_0`` with ``B = I - step M``, found at ``n = 2^k``
    by repeated squaring and then by bisection on products of the stored powers.
    """
    star = np.linalg.solve(blk.M, blk.r_soft)
    low = slice(0, blk.n_states * blk.n_low)
    e0 = -star
    start = np.linalg.norm(e0[low])
    if start == 0:
        return 0.0
    B = np.eye(len(star)) - step * blk.M
    powers = [B]
    e = B @ e0
    if np.linalg.norm(e[low]) <= tol * start:
        return 1.0
    for k in range(1, max_power + 1):  # noqa: B007 (k, the power reached, is used below)
        powers.append(powers[-1] @ powers[-1])
        if not np.all(np.isfinite(powers[-1])):
            return np.inf
        if np.linalg.norm((powers[-1] @ e0)[low]) <= tol * start:
            break
    else:
        return np.inf
    # the first n in (2^(k-1), 2^k]: bisection over the bits below 2^(k-1)
    n, base = 2 ** (k - 1), powers[k - 1] @ e0
    for j in range(k - 2, -1, -1):
        trial = powers[j] @ base
        if np.linalg.norm(trial[low]) > tol * start:
            base, n = trial, n + 2 ** j
    return float(n + 1)


def _gen_min_eig(blk) -> float:
    sym = 0.5 * (blk.Delta + blk.Delta.T)
    return float(sla.eigh(sym, blk.V, eigvals_only=True).min())


def _rel_scale(x) -> float:
    return max(float(np.abs(x).max()), 1e-300)


def _c1(p: _Problem):
    worst, tol = 0.0, np.inf
    for target in ("classic", "bandlimited"):
        blk = p.blocks(target)
        ref = dense_fixed_point(blk)
        wl, wh = block_closed_form(blk)
        fp = solve_fixed_point(p.mdp, p.policy, p.basis, p.temperature, target,
                               p.density())
        scale = _rel_scale(ref)
        worst = max(worst, np.abs(np.hstack([wl, wh]) - ref).max() / scale,
                    np.abs(fp.omega - ref).max() / scale)
        # backward-stable solves: relative error <= c eps cond(M), c = 1000
        tol = min(tol, 1e3 * _EPS * np.linalg.cond(blk.M))
    return worst, bool(worst <= max(tol, 1e-12))


def _c2(p: _Problem):
    """The uniform policy, weighted by the cell's density: on-policy that of the uniform
    policy, any other the density of that name for the cell's soft-optimal policy (a
    behaviour that is not uniform), so that "for any density" is exercised."""
    blk = p.blocks("classic", "uniform",
                   density_policy=None if p.cell["density"] == "on-policy" else "soft")
    scale = _rel_scale(blk.V)
    v_lh = np.abs(blk.block("V", "LH")).max() / scale
    d_lh = np.abs(blk.block("Delta", "LH")).max() / scale
    return d_lh, bool(v_lh <= 1e-12 and d_lh > 1e-9)


def _c3(p: _Problem):
    qc = dense_fixed_point(p.blocks("classic", "low-band"))
    qb = dense_fixed_point(p.blocks("bandlimited", "low-band"))
    phi = p.basis.matrix
    qc, qb = qc @ phi.T, qb @ phi.T
    value = float(np.abs(qc - qb).max() / _rel_scale(qc))
    return value, value > 1e-8  # the claim: they differ for a non-uniform policy


def _coupling_norms(p: _Problem, temperature=None):
    return {t: float(np.linalg.norm(_coupling_matrix(p.blocks(t, "soft", temperature)), 2))
            for t in ("classic", "bandlimited")}


def _c4(p: _Problem):
    n = _coupling_norms(p, _HOT)
    if n["classic"] == 0:
        return np.nan, None
    ratio = n["bandlimited"] / n["classic"]
    return ratio, bool(ratio < 0.1)  # band-limited null next to the classic coupling


def _c5(p: _Problem):
    blk = p.blocks("classic")
    v = np.linalg.norm(blk.block("V", "LH"))
    d = np.linalg.norm(blk.block("Delta", "LH"))
    if d == 0:
        return np.nan, None
    return float(v / d), bool(v < d)


def _c7(p: _Problem):
    value = _gen_min_eig(p.blocks("classic"))
    return value, bool(value > 0)


def _c8(p: _Problem):
    value = _gen_min_eig(p.blocks("classic"))
    return value, bool(value > 0)


def _c9(p: _Problem):
    c, b = p.blocks("classic"), p.blocks("bandlimited")
    # the common step size of mean_path_td: min Re(1 / lambda) over the classic eigenvalues,
    # which keeps every |1 - step lambda| < 1 (the classic iteration stable with margin)
    lam = np.linalg.eigvals(c.M)
    if not (lam.real > 0).all():
        raise _Undecided("no stable common step")
    step = float((1.0 / lam).real.min())
    n_c, n_b = _td_iterations(c, step), _td_iterations(b, step)
    if not np.isfinite(n_c):
        raise _Undecided("classic TD not converged in 2^24 iterations")
    ratio = n_b / n_c   # inf when only the band-limited run does not converge: it fails
    return float(ratio), bool(ratio < 0.9)


def _c10(p: _Problem):
    from .analysis.noise import noise_gain

    gains = [noise_gain(p.mdp, p.policy, p.basis, t, 0.2, p.density(), method="dense").omega_low
             for t in ("classic", "bandlimited")]
    ratio = gains[1] / gains[0]
    return float(ratio), bool(ratio < 0.9)


def _filter_draw(p: _Problem, taps_range=(2, 6), std_range=(0.05, 0.3)):
    rng = np.random.default_rng([p.seed, 11])
    return int(rng.integers(taps_range[0], taps_range[1] + 1)), float(rng.uniform(*std_range))


#: Fine grids for measuring filter responses (actions per axis).
_FINE = {1: 512, 2: 48}


def _filter_matrix(p: _Problem, std, taps, normalize):
    d = int(p.cell["action_dims"])
    grid = "periodic" if p.cell["basis"] == "dft" else "interval"
    if d == 1:
        return sinc_filter(_FINE[1], std, taps, grid=grid, normalize=normalize), grid, (_FINE[1],)
    shape = (_FINE[2],) * d
    return (separable_sinc_filter(shape, std, taps, grid=grid, normalize=normalize), grid,
            shape)


def _c11(p: _Problem):
    taps, std = _filter_draw(p)
    H, _, _ = _filter_matrix(p, std, taps, normalize=False)
    gain = float((H @ np.ones(H.shape[1])).mean())  # applied to a constant critic
    return gain, bool(abs(gain - 1.0) < 1e-6)


def _axis_mode(shape, grid, freq) -> np.ndarray:
    """The cosine grid mode of frequency ``freq`` along axis 0, constant on the others:
    angular frequency ``pi freq`` (periodic, actions on [-1, 1)) or ``pi freq / 2`` (DCT-II
    on the interval grid)."""
    n = shape[0]
    i = np.arange(n)
    if grid == "periodic":
        v = np.cos(np.pi * freq * (-1 + 2 * i / n))
    else:
        v = np.cos(np.pi * freq * (i + 0.5) / n)
    for m in shape[1:]:
        v = np.kron(v, np.ones(m))
    return v


def _gain(H, shape, grid, omega) -> float:
    """Gain of ``H`` on the grid mode nearest angular frequency ``omega`` (Rayleigh quotient)."""
    per = np.pi if grid == "periodic" else np.pi / 2
    freq = int(round(omega / per))
    freq = min(max(freq, 0), shape[0] // 2 if grid == "periodic" else shape[0] - 1)
    v = _axis_mode(shape, grid, freq)
    return float(v @ (H @ v) / (v @ v))


def _c12(p: _Problem):
    taps, std = _filter_draw(p, (2, 8), (0.06, 0.2))
    H, grid, shape = _filter_matrix(p, std, taps, normalize=True)
    w_c = np.pi / (2 * std)
    at, below, above = (_gain(H, shape, grid, f * w_c) for f in (1.0, 0.5, 1.5))
    return at, bool(below >= 0.95 and above <= 0.05)


def _c13(p: _Problem):
    """The transform's std of the Gaussian kernel, measured and fitted, times sigma / pi."""
    rng = np.random.default_rng([p.seed, 13])
    std = float(rng.uniform(0.05, 0.2))
    d = int(p.cell["action_dims"])
    if p.cell["basis"] == "dft":
        n = 1024  # the kernel sampled on a fine periodic grid of [-1, 1), then its FFT
        x = -1 + 2 * np.arange(n) / n
        kern = np.exp(-0.5 * (x / std) ** 2)
        if d == 1:
            F = np.abs(np.fft.fft(np.fft.ifftshift(kern)))
        else:  # the 2-D product kernel, its 2-D FFT along (f, 0)
            n = 256
            x = -1 + 2 * np.arange(n) / n
            k1 = np.exp(-0.5 * (x / std) ** 2)
            F = np.abs(np.fft.fft2(np.fft.ifftshift(np.outer(k1, k1))))[:, 0]
        gains = F[: n // 2] / F[0]
        omega = np.pi * np.arange(n // 2)
    else:  # the tabular kernel on an interval grid, its gains on the DCT modes
        A = 256 if d == 1 else 40
        shape = (A,) * d
        H = gaussian_kernel_filter(shape if d > 1 else A, std, grid="interval")
        freqs = np.arange(A // 4 if d == 1 else A // 2)
        gains = np.array([_gain(H, shape, "interval", np.pi * f / 2) for f in freqs])
        omega = np.pi * freqs / 2
    keep = (gains > 1e-3) & (gains < 0.999)
    # log gain = -omega^2 s^2 / 2 for a Gaussian of std 1/s in omega: least squares for s^2
    w2 = omega[keep] ** 2
    s2 = -2 * float(w2 @ np.log(gains[keep]) / (w2 @ w2))
    measured_std = 1 / math.sqrt(s2)
    value = measured_std * std / np.pi
    return value, bool(abs(value - 1.0) < 0.05)


def _c14(p: _Problem):
    q = exact_soft_q(p.mdp, p.policy, p.temperature)
    n = p.density()
    phi = p.basis.matrix
    err = {}
    for t in ("classic", "bandlimited"):
        qt = dense_fixed_point(p.blocks(t)) @ phi.T
        err[t] = math.sqrt(float((n * (qt - q) ** 2).sum()))
    scale = math.sqrt(float((n * q**2).sum()))
    value = (err["bandlimited"] - err["classic"]) / scale
    return value, bool(value >= -1e-10)


def _c15(p: _Problem):
    n = _coupling_norms(p)
    if n["classic"] == 0:
        return np.nan, None
    ratio = n["bandlimited"] / n["classic"]
    return ratio, bool(ratio < 1)


def _c16(p: _Problem):
    g = _pvi_growth(p.blocks("bandlimited"))
    return g, bool(g > 1 + 1e-6)


def _c17(p: _Problem):
    g = _pvi_growth(p.blocks("raw-sinc"))
    return g, bool(g > 1 + 1e-6)


def _off_block_share(G, S, L, H) -> float:
    G = G.reshape(S, L, S, H)
    diag = float(np.einsum("slsh->", G**2))
    total = float((G**2).sum())
    return 1.0 - diag / total if total > 0 else np.nan


def _c18(p: _Problem):
    S, L, H = p.mdp.n_states, p.basis.n_low, p.basis.n_high
    shares = {t: _off_block_share(_coupling_matrix(p.blocks(t)), S, L, H)
              for t in ("classic", "bandlimited")}
    if not np.isfinite(shares["classic"]):
        return np.nan, None
    return shares["classic"], bool(shares["classic"] >= 0.5
                                   and shares["bandlimited"] < shares["classic"])


# -------------------------------------------------------------------------- registry

_MDP_AXES = ("mdp", "transitions", "reward", "density", "temperature", "discount", "basis",
             "cutoff", "action_dims")


def _without(*axes):
    return tuple(a for a in _MDP_AXES if a not in axes)


@dataclass(frozen=True)
class AtlasClaim:
    """One claim of the atlas: what it measures, over which axes, by which route.

    ``varies``: the axes it is evaluated over; ``fixed``: axes the claim's statement fixes
    (e.g. on-policy); every other axis is not an input (empty in the atlas rows).
    ``holds``: the rule that decides it per seed.
    """

    id: str
    family: str
    measure: str
    holds: str
    route: str
    varies: tuple
    evaluate: Callable = field(repr=False)
    fixed: dict = field(default_factory=dict)
    #: A "can" claim: one problem where it holds confirms it.
    existential: bool = False


ATLAS_CLAIMS: tuple[AtlasClaim, ...] = (
    AtlasClaim("C1", "identities", "max relative deviation of the block closed forms and of "
               "the structured solver from a dense solve", "deviation <= 1000 eps cond(M)",
               "numpy.linalg.solve on M formed from the explicit SA x SA P_pi and Phi",
               _MDP_AXES, _c1),
    AtlasClaim("C2", "identities", "max |Delta_LH| / max |V| at the uniform policy (weighted "
               "by the cell's density of the soft-optimal policy, on-policy: of the uniform "
               "one)", "V_LH = 0 (<= 1e-12) and Delta_LH != 0 (> 1e-9)",
               "blocks formed densely from the explicit P_pi and Phi",
               _without("reward"), _c2),
    AtlasClaim("C3", "identities", "max relative |q_classic - q_bandlimited| for a random "
               "non-uniform policy with no high-band content", "the two differ (> 1e-8)",
               "two dense solves of the explicit projected equations", _MDP_AXES, _c3),
    AtlasClaim("C4", "coupling", "|Gamma^LH|_2 band-limited / classic at temperature 1e4",
               "ratio < 0.1 (band-limited null next to classic)",
               "Gamma^LH = M_LL^-1 M_LH by a dense solve, its 2-norm by an SVD",
               _without("temperature"), _c4, {"temperature": _HOT}),
    AtlasClaim("C5", "attenuation", "|V_LH|_F / |Delta_LH|_F, on-policy", "ratio < 1",
               "the norms of V_LH and Delta_LH formed densely from the explicit P_pi and Phi",
               _without("density"), _c5, {"density": "on-policy"}),
    AtlasClaim("C6", "attenuation", "|V_LH|_F / |Delta_LH|_F, replay density", "ratio < 1",
               "the norms of V_LH and Delta_LH formed densely from the explicit P_pi and Phi",
               _without("density"), _c5, {"density": "replay"}),
    AtlasClaim("C7", "definiteness", "min generalized eigenvalue of sym(Delta) vs V, "
               "on-policy", "> 0 (positive definite)", "scipy.linalg.eigh on the dense blocks",
               _without("density"), _c7, {"density": "on-policy"}),
    AtlasClaim("C8", "definiteness", "min generalized eigenvalue of sym(Delta) vs V",
               "> 0 (positive definite)", "scipy.linalg.eigh on the dense blocks",
               _MDP_AXES, _c8),
    AtlasClaim("C9", "learning", "expected-TD iterations to a 1e-6 low-band error, "
               "band-limited / classic, at the classic-stable step", "ratio < 0.9",
               "expected TD run (its exact iterates, by repeated squaring)", _MDP_AXES,
               _c9),
    AtlasClaim("C10", "learning", "noise gain of omega^L, band-limited / classic (OU length "
               "0.2)", "ratio < 0.9", "exact trace of J Sigma J^T with J formed from the dense "
               "blocks (tests/test_noise.py checks the trace against Monte Carlo)",
               _MDP_AXES, _c10),
    AtlasClaim("C11", "filter", "DC gain of the raw sinc weights, measured by filtering a "
               "constant (random taps 2-6, std 0.05-0.3)", "|gain - 1| < 1e-6",
               "the filter matrix applied to a constant on a fine grid",
               ("basis", "action_dims"), _c11),
    AtlasClaim("C12", "filter", "normalised sinc filter's gain at w_cutoff = pi / (2 std) "
               "(random taps 2-8, std 0.06-0.2)",
               "gain >= 0.95 at w_cutoff / 2 and <= 0.05 at 1.5 w_cutoff (a sharp low pass)",
               "the filter matrix applied to the grid's modes on a fine grid",
               ("basis", "action_dims"), _c12),
    AtlasClaim("C13", "filter", "std of the Gaussian kernel's transform times std / pi "
               "(1 if the appendix's pi / std holds; random std 0.05-0.2)",
               "|value - 1| < 0.05", "FFT of the sampled kernel (DFT) or the kernel "
               "matrix's gains on the DCT modes, fitted by least squares",
               ("basis", "action_dims"), _c13),
    AtlasClaim("C14", "learning", "(error_bandlimited - error_classic) / |Q|_N, on-policy",
               ">= -1e-10 (band-limited never more accurate)",
               "dense solves against the exact soft Q of an S x S policy evaluation",
               _without("density"), _c14, {"density": "on-policy"}),
    AtlasClaim("C15", "coupling", "|Gamma^LH|_2, band-limited / classic", "ratio < 1",
               "Gamma^LH = M_LL^-1 M_LH by a dense solve, its 2-norm by an SVD", _MDP_AXES,
               _c15),
    AtlasClaim("C16", "stability", "growth rate of band-limited projected value iteration, "
               "on-policy", "> 1 (it diverges)",
               "projected value iteration run for 600 steps from a random start",
               _without("density"), _c16, {"density": "on-policy"}, existential=True),
    AtlasClaim("C17", "stability", "growth rate of projected value iteration with the raw "
               "sinc weights (taps 2) as target filter", "> 1 (it diverges)",
               "projected value iteration run for 600 steps from a random start",
               _MDP_AXES, _c17),
    AtlasClaim("C18", "coupling", "share of the classic |Gamma^LH|_F^2 outside the per-state "
               "blocks", "classic share >= 0.5 and band-limited share below it",
               "Gamma^LH = M_LL^-1 M_LH by a dense solve on the explicit blocks", _MDP_AXES,
               _c18),
)

_BY_ID = {c.id: c for c in ATLAS_CLAIMS}


def atlas_claims() -> pd.DataFrame:
    """The atlas's claims: id, family, measure, rule, route and axes, one row each."""
    return pd.DataFrame([dict(claim=c.id, family=c.family, measure=c.measure, holds=c.holds,
                              route=c.route, varies=", ".join(c.varies),
                              fixed=", ".join(f"{k}={v}" for k, v in c.fixed.items()))
                         for c in ATLAS_CLAIMS])


# ------------------------------------------------------------------------------ grid

def _check_axis_values(axes: dict) -> dict:
    out = {}
    for name, values in axes.items():
        if name not in AXES:
            raise ValidationError(f"axes: unknown axis {name!r}; known: {', '.join(AXES)}")
        values = tuple(values) if isinstance(values, (list, tuple)) else (values,)
        if not values:
            raise ValidationError(f"axes: {name} needs at least one value")
        for v in values:
            if isinstance(AXES[name][0], str):
                if v not in AXES[name]:
                    raise ValidationError(f"axes: unknown {name} {v!r}; known: "
                                          f"{', '.join(map(str, AXES[name]))}")
            elif name in ("temperature", "discount"):
                if not isinstance(v, (int, float)) or isinstance(v, bool) or not np.isfinite(v):
                    raise ValidationError(f"axes: {name} values must be finite numbers, got {v!r}")
                if name == "temperature" and v < 0:
                    raise ValidationError(f"axes: temperature must be >= 0, got {v}")
                if name == "discount" and not 0 <= v < 1:
                    raise ValidationError(f"axes: discount must be in [0, 1), got {v}")
            elif v not in AXES[name]:
                raise ValidationError(f"axes: {name} must be one of "
                                      f"{', '.join(map(str, AXES[name]))}, got {v!r}")
        out[name] = tuple(float(v) if name in ("temperature", "discount") else v
                          for v in values)
    return out


def atlas_grid(*, small: bool = False, axes: dict | None = None,
               planes: tuple | None = None) -> list[dict]:
    """The cells of the atlas: :data:`BASE`, every axis varied alone, and the pairs of
    ``planes`` crossed in full (the other axes at the base), without duplicates.

    Parameters
    ----------
    small : bool
        The values of :data:`SMALL_AXES` and two planes (for the tests).
    axes : dict, optional
        Axis name -> values, replacing the defaults of those axes.
    planes : sequence of (axis, axis), optional
        Default :data:`PLANES` (``SMALL_PLANES`` when small).

    Examples
    --------
    >>> cells = atlas_grid(axes={"mdp": ["garnet"], "density": ["on-policy", "broader"]},
    ...                    planes=[])
    >>> len(cells) > 1 and all(c["mdp"] == "garnet" for c in cells)
    True
    """
    values = dict(SMALL_AXES if small else AXES)
    values.update(_check_axis_values(axes or {}))
    planes = (SMALL_PLANES if small else PLANES) if planes is None else tuple(planes)
    for pair in planes:
        if len(pair) != 2 or any(a not in AXES for a in pair):
            raise ValidationError(f"planes: each is a pair of axis names from "
                                  f"{', '.join(AXES)}, got {pair!r}")
    base = {k: (v if v in values[k] else values[k][0]) for k, v in BASE.items()}
    cells, seen = [], set()

    def add(cell):
        cell = _canonical(cell)
        key = json.dumps(cell, sort_keys=True)
        if key not in seen:
            seen.add(key)
            cells.append(cell)

    add(base)
    for name in AXES:
        for v in values[name]:
            add({**base, name: v})
    for a, b in planes:
        for va, vb in itertools.product(values[a], values[b]):
            add({**base, a: va, b: vb})
    return cells


def _claim_cell(claim: AtlasClaim, cell: dict) -> dict:
    """The cell as the claim sees it: fixed axes set, axes it ignores at the base."""
    out = {a: (cell[a] if a in claim.varies else BASE[a]) for a in _MDP_AXES}
    out.update(claim.fixed)
    return _canonical(out)


def _row_axes(claim: AtlasClaim, cell: dict) -> dict:
    """The axis columns of a row: the values the claim depends on; None where it does not."""
    row = {}
    for a in _MDP_AXES:
        if a in claim.fixed or a in claim.varies:
            row[a] = cell[a]
        else:
            row[a] = None
    if "mdp" in claim.varies and cell["mdp"] in _DYNAMICS:
        row["transitions"] = "dynamics"
        row["action_dims"] = _DYNAMICS[cell["mdp"]]
    return row


def _unit_key(cell: dict) -> str:
    return json.dumps(cell, sort_keys=True)


_UNDECIDED = (SingularSystemError, np.linalg.LinAlgError, sla.LinAlgError, FloatingPointError)


class _Undecided(Exception):
    """A problem where a claim's measure does not exist for a reason other than a singular
    system (e.g. an algorithm that does not converge in the budget); the message says why."""


def _evaluate_unit(cell: dict, claim_ids: list[str], seeds: list[int]) -> list[dict]:
    """Every claim of ``claim_ids`` at one cell over the seeds; one aggregated row each."""
    results = {cid: dict(values=[], holds=[], seconds=0.0, why={}) for cid in claim_ids}
    for seed in seeds:
        try:
            problem = _Problem(cell, seed)
        except _UNDECIDED:
            for cid in claim_ids:
                results[cid]["why"]["singular"] = results[cid]["why"].get("singular", 0) + 1
            continue
        for cid in claim_ids:
            t0 = time.perf_counter()
            reason = None
            try:
                with np.errstate(all="ignore"), warnings.catch_warnings():
                    warnings.simplefilter("ignore", IllConditionedWarning)
                    value, holds = _BY_ID[cid].evaluate(problem)
            except _UNDECIDED:
                value, holds, reason = np.nan, None, "singular"
            except _Undecided as exc:
                value, holds, reason = np.nan, None, str(exc)
            results[cid]["seconds"] += time.perf_counter() - t0
            if holds is None or np.isnan(value):
                reason = reason or "undefined"
                results[cid]["why"][reason] = results[cid]["why"].get(reason, 0) + 1
            else:
                results[cid]["values"].append(float(value))
                results[cid]["holds"].append(bool(holds))
    rows = []
    for cid in claim_ids:
        r = results[cid]
        claim = _BY_ID[cid]
        rows.append(dict(claim=cid, family=claim.family, **_row_axes(claim, cell),
                         n_seeds=len(seeds), n_decided=len(r["holds"]),
                         value=float(np.median(r["values"])) if r["values"] else np.nan,
                         holds=float(np.mean(r["holds"])) if r["holds"] else np.nan,
                         seconds=round(r["seconds"], 4),
                         undecided="; ".join(f"{k}: {v}" for k, v in sorted(r["why"].items()))))
    return rows


def _run_units(units):
    return [(key, _evaluate_unit(cell, cids, seeds)) for key, cell, cids, seeds in units]


def _check_claim_ids(claims) -> list[str]:
    if claims is None:
        return [c.id for c in ATLAS_CLAIMS]
    if isinstance(claims, str):
        claims = [s.strip() for s in claims.split(",") if s.strip()]
    unknown = [c for c in claims if c not in _BY_ID]
    if unknown:
        raise ValidationError(f"claims: unknown claim id(s) {', '.join(unknown)} (known: "
                              f"{', '.join(_BY_ID)})")
    return [c.id for c in ATLAS_CLAIMS if c.id in set(claims)]


def claims_atlas(*, claims=None, small: bool = False, axes: dict | None = None,
                 planes=None, n_seeds: int | None = None, executor: Executor | None = None,
                 workers: int | None = None, results: str | os.PathLike | None = None,
                 overwrite: bool = False, progress: bool | None = None) -> pd.DataFrame:
    """Evaluate the claims over the atlas grid; one row per (claim, cell).

    Parameters
    ----------
    claims : sequence of str or comma-separated str, optional
        Claim ids of :data:`ATLAS_CLAIMS` (default all).
    small : bool
        The small grid (:data:`SMALL_AXES`, 3 seeds): under a minute on two cores.
    axes, planes
        Replace axis values or the crossed planes (:func:`atlas_grid`).
    n_seeds : int, optional
        Random problems per cell (default 10, 3 when small). Seeds are ``0 .. n_seeds - 1``;
        the same seed draws the same MDP in every cell of a family.
    executor : concurrent.futures.Executor, optional
        Where to run the cells (e.g. ``client.get_executor()`` of ``dask.distributed``).
        Default: a local process pool of ``workers`` processes (default the CPU count).
    results : path, optional
        A CSV file that finished cells are appended to; an interrupted atlas resumes from it
        and returns the same table. Its first line records the configuration (the seeds);
        a file written with other seeds is refused unless ``overwrite``.
    overwrite : bool
        Replace a ``results`` file written with another configuration.
    progress : bool, optional
        A progress bar (default on for 20 cells or more).

    Returns
    -------
    pandas.DataFrame
        Columns :data:`ATLAS_COLUMNS`: ``claim``, ``family``, the axes (empty where the
        claim does not depend on one), ``n_seeds``, ``n_decided`` (seeds where the measure
        could be computed: a singular system leaves it undecided), ``value`` (the median
        measure), ``holds`` (the fraction of decided seeds where the claim holds),
        ``seconds`` (compute time of the claim in that cell, all seeds).
    """
    claim_ids = _check_claim_ids(claims)
    n = (SMALL_SEEDS if small else N_SEEDS) if n_seeds is None else check_int(
        n_seeds, "n_seeds", minimum=1)
    seeds = list(range(n))
    cells = atlas_grid(small=small, axes=axes, planes=planes)
    # group the claims by the cell each one sees, so that a problem is built once
    units: dict[str, tuple[dict, list[str]]] = {}
    for cell in cells:
        for cid in claim_ids:
            cc = _claim_cell(_BY_ID[cid], cell)
            key = _unit_key(cc)
            entry = units.setdefault(key, (cc, []))
            if cid not in entry[1]:
                entry[1].append(cid)
    settings = dict(kind="claims_atlas", seeds=seeds, version=ATLAS_VERSION)
    path = Path(results) if results is not None else None
    done: dict[str, list[dict]] = {}
    if path is not None and path.exists() and path.stat().st_size > 0:
        stored = read_provenance(path)
        stored_settings = None if stored is None else stored.get("settings")
        if stored_settings != settings:
            if not overwrite:
                diff = (first_difference(stored_settings, settings)
                        if isinstance(stored_settings, dict) else "no configuration record")
                raise ValidationError(f"results: {path} holds another atlas ({diff}); pass "
                                      "overwrite=True (--force) to replace it")
            path.unlink()
        else:
            old = _read_atlas_file(path)
            for (key, _claim), grp in old.groupby(["unit_key", "claim"], sort=False):
                done.setdefault(key, []).extend(grp.drop(columns="unit_key").to_dict("records"))
    todo = []
    for key, (cell, cids) in units.items():
        have = {r["claim"] for r in done.get(key, [])}
        missing = [c for c in cids if c not in have]
        if missing:
            todo.append((key, cell, missing, seeds))
    show = (len(units) >= 20) if progress is None else progress
    bar = None
    if show:
        from tqdm.auto import tqdm
        bar = tqdm(total=len(units), initial=len(units) - len(todo), desc="claims atlas")

    def finish(key, rows):
        done.setdefault(key, []).extend(rows)
        if path is not None:
            frame = pd.DataFrame(rows).reindex(columns=list(ATLAS_COLUMNS))
            frame.insert(0, "unit_key", key)
            append_csv_rows(path, frame, settings)
        if bar is not None:
            bar.update(1)

    own_pool = None
    n_workers = workers if workers is not None else (os.cpu_count() or 1)
    if executor is None and n_workers > 1 and len(todo) >= 4:
        own_pool = executor = ProcessPoolExecutor(n_workers)
    try:
        if executor is None:
            for unit in todo:
                for key, rows in _run_units([unit]):
                    finish(key, rows)
        else:
            # costly units first, so the pool's tail is short
            order = sorted(todo, key=lambda u: -_unit_cost(u[1], u[2]))
            futures = [executor.submit(_run_units, [u]) for u in order]
            for fut in as_completed(futures):
                for key, rows in fut.result():
                    finish(key, rows)
    finally:
        if own_pool is not None:
            own_pool.shutdown(cancel_futures=True)
        if bar is not None:
            bar.close()
    if path is not None:
        table = _read_atlas_file(path)
        table = table[table.unit_key.isin(units)]
        rows = table.drop(columns="unit_key").to_dict("records")
        by = {(r_key, r["claim"]): r for r_key, r in zip(table.unit_key, rows, strict=True)}
    else:
        by = {(key, r["claim"]): r for key, rs in done.items() for r in rs}
    out, emitted = [], set()
    for cid in claim_ids:  # one row per (claim, distinct cell), in claim then grid order
        for cell in cells:
            key = _unit_key(_claim_cell(_BY_ID[cid], cell))
            if (key, cid) in emitted:
                continue
            emitted.add((key, cid))
            out.append(by[(key, cid)])
    df = pd.DataFrame(out).reindex(columns=list(ATLAS_COLUMNS)).reset_index(drop=True)
    df["n_seeds"] = df["n_seeds"].astype(int)
    df["n_decided"] = df["n_decided"].astype(int)
    return df


def _unit_cost(cell: dict, cids) -> float:
    return (6.0 if int(cell["action_dims"]) > 1 or cell["mdp"] == "pendulum" else 1.0) * len(cids)


def _read_atlas_file(path: Path) -> pd.DataFrame:
    try:
        df = pd.read_csv(path, comment="#", dtype={"unit_key": str})
    except pd.errors.ParserError as exc:
        raise ValidationError(f"results: {path} is not an atlas results file ({exc})") from None
    missing = [c for c in ("unit_key",) + ATLAS_COLUMNS if c not in df.columns]
    if missing:
        raise ValidationError(f"results: {path} is not an atlas results file (missing "
                              f"columns {', '.join(missing)})")
    df = df.dropna(subset=["claim", "n_seeds"])
    return df.astype({"n_seeds": int, "n_decided": int})


# -------------------------------------------------------------------------- verdicts

def _fmt(v) -> str:
    if isinstance(v, float) and v.is_integer() and abs(v) < 1e6:
        v = int(v) if v != 0.99 else v
    return str(v)


def _values_phrase(axis: str, held: list, all_values: list) -> str:
    """``density in {broader, replay}``, or a threshold for a numeric axis."""
    if axis in ("temperature", "discount", "cutoff", "action_dims") and len(held) < len(
            all_values):
        ordered = sorted(all_values)
        hs = sorted(held)
        if hs == ordered[-len(hs):]:
            return f"{axis} >= {_fmt(hs[0])}"
        if hs == ordered[:len(hs)]:
            return f"{axis} <= {_fmt(hs[-1])}"
    if len(held) == 1:
        return f"{axis} = {_fmt(held[0])}"
    rest = [v for v in all_values if v not in held]
    if len(rest) == 1:
        return f"{axis} != {_fmt(rest[0])}"
    if len(rest) < len(held):
        return f"{axis} not in {{{', '.join(_fmt(v) for v in rest)}}}"
    return f"{axis} in {{{', '.join(_fmt(v) for v in held)}}}"


def _axis_values(rows: pd.DataFrame, axis: str) -> list:
    vals = [v for v in pd.unique(rows[axis]) if v is not None and not (
        isinstance(v, float) and np.isnan(v))]
    return sorted(vals, key=lambda v: (str(type(v)), v))


def _split(rows: pd.DataFrame, axes: list[str], hi: float, lo: float):
    """An axis whose values separate cells that hold (>= hi) from those that fail (<= lo)."""
    for axis in axes:
        vals = _axis_values(rows, axis)
        if len(vals) < 2 or rows[axis].isna().any():
            continue
        held, ok = [], True
        for v in vals:
            h = rows.loc[rows[axis] == v, "holds"]
            if (h >= hi).all():
                held.append(v)
            elif not (h <= lo).all():
                ok = False
                break
        if ok and 0 < len(held) < len(vals):
            return axis, held, vals
    return None


def _importance(rows: pd.DataFrame, axes: list[str]) -> list[tuple[str, float]]:
    """Axes ranked by how much the mean fraction of holding seeds differs between values."""
    out = []
    for axis in axes:
        vals = _axis_values(rows, axis)
        if len(vals) < 2:
            continue
        means = rows.groupby(axis, dropna=True)["holds"].mean()
        out.append((axis, float(means.max() - means.min())))
    return sorted(out, key=lambda t: -t[1])


def _cell_description(row, claim_id: str) -> str:
    """``mdp=ring, temperature=0.1``: where a row's cell differs from the claim's base cell."""
    base = _claim_cell(_BY_ID[claim_id], BASE) if claim_id in _BY_ID else BASE
    parts = []
    for axis in AXIS_NAMES:
        v = row[axis] if axis in row else None
        if v is None or (isinstance(v, float) and np.isnan(v)):
            continue
        if axis in ("transitions", "action_dims") and row.get("mdp") in _DYNAMICS:
            continue  # fixed by the family
        b = base[axis]
        same = (str(v) == str(b)) if isinstance(b, str) else np.isclose(float(v), float(b))
        if not same:
            parts.append(f"{axis}={_fmt(v)}")
    return ", ".join(parts) or "the base cell"


def _exceptions(rows: pd.DataFrame, claim_id: str) -> str:
    return "; ".join(f"{_cell_description(r, claim_id)} ({r['holds']:.0%})"
                     for _, r in rows.iterrows())


#: A cell holds when at least this fraction of its seeds do, fails at most 1 - this.
CELL_HOLDS = 0.9
#: At most this many exceptional cells are named one by one.
_NAMED_EXCEPTIONS = 3


def _verdict(cid: str, decided: pd.DataFrame, imp: list) -> tuple[str, list[str]]:
    top = [a for a, _ in imp[:2]]
    claim = _BY_ID.get(cid)
    n = len(decided)
    hold = decided.holds >= CELL_HOLDS - 1e-9      # fractions of whole seeds: compare
    fail = decided.holds <= 1 - CELL_HOLDS + 1e-9  # with a margin, 0.1 is "at most 10 %"
    if claim is not None and claim.existential:
        k = float((decided.holds * decided.n_decided).sum())
        total = int(decided.n_decided.sum())
        shown = decided[decided.holds > 0]
        if shown.empty:
            return f"not shown by any of {total} problems in {n} cells", top
        return (f"holds: {k:.0f} of {total} problems show it, in {len(shown)} of {n} cells: "
                + _exceptions(shown, cid)), top
    if hold.all():
        return f"holds in all {n} cells" + (
            f" (in {decided.holds.mean():.0%} of the seeds)" if (decided.holds < 1).any()
            else ""), []
    if fail.all():
        return f"fails in all {n} cells" + (
            f" (it holds in {decided.holds.mean():.0%} of the seeds)"
            if (decided.holds > 0).any() else ""), []
    split = _split(decided, [a for a, _ in imp], CELL_HOLDS - 1e-9, 1 - CELL_HOLDS + 1e-9)
    if split is not None:
        axis, held, vals = split
        return f"holds iff {_values_phrase(axis, held, vals)}", [axis] + [
            a for a in top if a != axis][:1]
    if (~fail).sum() <= _NAMED_EXCEPTIONS and fail.sum() > (~fail).sum():
        return (f"fails in {int(fail.sum())} of {n} cells; it holds only at "
                + _exceptions(decided[~fail], cid)), top
    if (~hold).sum() <= _NAMED_EXCEPTIONS and hold.sum() > (~hold).sum():
        return (f"holds in {int(hold.sum())} of {n} cells; it fails only at "
                + _exceptions(decided[~hold], cid)), top
    if imp:
        axis = imp[0][0]
        means = decided.groupby(axis)["holds"].mean()
        vals = _axis_values(decided, axis)
        held = [v for v in vals if means.get(v, 0) >= 0.5]
        inside = decided[axis].isin(held)
        if 0 < len(held) < len(vals):
            return (f"holds mostly iff {_values_phrase(axis, held, vals)}: in "
                    f"{decided.holds[inside].mean():.0%} of the seeds there, "
                    f"{decided.holds[~inside].mean():.0%} elsewhere"), top
    for none, word in ((hold, "holds"), (fail, "fails")):
        other = fail if word == "holds" else hold
        if not none.any() and other.any():
            best = ""
            if imp:
                means = decided.groupby(imp[0][0])["holds"].mean()
                pick = means.idxmax() if word == "holds" else means.idxmin()
                best = (f"; {'most' if word == 'holds' else 'least'} at {imp[0][0]}="
                        f"{_fmt(pick)} ({means[pick]:.0%})")
            return (f"{'fails' if word == 'holds' else 'holds'} in {int(other.sum())} of {n} "
                    f"cells and {word} in none (it holds in {decided.holds.mean():.0%} of "
                    f"the seeds){best}"), top
    parts = []
    for axis, _ in imp[:2]:
        means = decided.groupby(axis)["holds"].mean()
        parts.append(f"{axis} ({', '.join(f'{_fmt(k)}: {v:.0%}' for k, v in means.items())})")
    return (f"mixed: holds in {int(hold.sum())}, fails in {int(fail.sum())} of {n} cells "
            f"({decided.holds.mean():.0%} of the seeds)" + ("; by " + "; ".join(parts)
                                                             if parts else "")), top


def atlas_verdicts(atlas: pd.DataFrame) -> pd.DataFrame:
    """The region where each claim holds, read from an atlas table.

    A cell holds when at least 90 % of its decided seeds do (:data:`CELL_HOLDS`), fails
    when at most 10 % do. The verdict is, in this order: for an existence claim ("can
    diverge"), how many problems show it and where; "holds in all N cells"; "fails in all
    N cells"; "holds iff <axis> in {...}" when one axis's values separate the holding
    cells from the failing ones (thresholds for ordered axes: "discount >= 0.9"); the
    majority with up to three exceptional cells named (by how they differ from the base
    cell); "holds mostly iff" the values of the axis that matters most where at least
    half the seeds hold; otherwise the share of cells and seeds per value of the two axes
    that matter most.

    Returns
    -------
    pandas.DataFrame
        ``claim``, ``verdict``, ``n_cells``, ``n_undecided`` (cells without a decided seed),
        ``holds_fraction`` (mean over cells of the fraction of seeds), ``axes`` (the two
        axes that matter most, for the figure; empty when the claim holds or fails
        everywhere).

    Examples
    --------
    >>> df = pd.DataFrame(dict(claim="C8", family="definiteness", density=["on-policy", "broader"],
    ...                        holds=[1.0, 0.0], n_decided=10))
    >>> atlas_verdicts(df).verdict[0]
    'holds iff density = on-policy'
    """
    out = []
    for cid, rows in atlas.groupby("claim", sort=False):
        decided = rows[rows.n_decided > 0]
        n_und = len(rows) - len(decided)
        varying = [a for a in AXIS_NAMES if a in rows and decided[a].notna().all()
                   and len(_axis_values(decided, a)) > 1]
        imp = _importance(decided, varying)
        if not len(decided):
            verdict, top = "undecided in every cell", []
        else:
            verdict, top = _verdict(cid, decided, imp)
        if n_und:
            reasons = sorted({part.split(":")[0] for text in rows.loc[rows.n_decided == 0,
                                                                   "undecided"].fillna("")
                              .astype(str) for part in text.split("; ") if part}) \
                if "undecided" in rows else []
            verdict += f"; {n_und} cells undecided ({', '.join(reasons) or 'singular'})"
        out.append(dict(claim=cid, verdict=verdict, n_cells=len(rows), n_undecided=n_und,
                        holds_fraction=float(decided.holds.mean()) if len(decided) else np.nan,
                        axes=", ".join(top)))
    return pd.DataFrame(out)


def atlas_plane(atlas: pd.DataFrame, claim: str, x: str, y: str | None = None) -> pd.DataFrame:
    """The mean fraction of holding seeds of ``claim`` over one or two axes (the figure's
    data): columns ``claim``, ``x_axis``, ``x``, ``y_axis``, ``y``, ``holds``, ``n_cells``."""
    rows = atlas[(atlas.claim == claim) & (atlas.n_decided > 0)]
    keys = [x] if y is None else [x, y]
    g = rows.groupby(keys, dropna=True)["holds"].agg(["mean", "size"]).reset_index()
    return pd.DataFrame(dict(claim=claim, x_axis=x, x=g[x].astype(str),
                             y_axis=y or "", y=g[y].astype(str) if y else "",
                             holds=g["mean"], n_cells=g["size"]))
