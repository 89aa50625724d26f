"""The data behind every figure of the toolkit, and the driver that renders them.

Each figure is a pair of functions: a *data* function ``make_<name>(small, rng)`` here,
returning a tidy :class:`pandas.DataFrame` that holds exactly what is plotted (it is
also written next to the image as ``<name>.csv``), and a *plot* function
``plot_<name>(df)`` in :mod:`fourier_sac.plotting` that draws it from the DataFrame
alone. :data:`FIGURES` registers the pairs, and :func:`render_figures` (what
``fourier-sac figures`` calls) writes ``<name>.png`` and ``<name>.csv`` for all or some
of them.

Sizes come from :data:`SIZES`: ``"small"`` (``small=True``, every figure together in
well under five minutes on two cores) and ``"full"`` (the default, a few minutes);
``"tiny"`` is what the test-suite uses.
"""

from __future__ import annotations

import contextlib
import functools
import json
import sys
import time
import warnings
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from . import plotting
from ._lazy import pandas as pd
from ._linalg import IllConditionedWarning, SingularSystemError
from ._version import __version__
from .analysis.policy_iteration import soft_policy_iteration
from .analysis.sweeps import aggregate_quantiles, coupling_sweep, point_metrics
from .basis import FourierBasis, angular_cutoff, cutoff_from_std
from .bellman import exact_soft_q, soft_value_iteration
from .densities import density_norm, replay_density, stationary_density
from .errors import ValidationError
from .filters import (
    frequency_response,
    gaussian_kernel_filter,
    gaussian_response,
    ideal_lowpass,
    mode_angular_frequency,
    separable_sinc_filter,
    separable_sinc_response,
    sinc_filter,
    sinc_response,
    tensor_sinc_filter,
    tensor_sinc_response,
)
from .fixed_point import projected_blocks, solve_fixed_point
from .generators import garnet, reward_shape
from .mdp import TabularMDP, action_grid
from .policies import normalized_entropy, uniform_policy
from .provenance import provenance, write_csv
from .targets import Target

__all__ = [
    "FigureSpec",
    "FIGURES",
    "SIZES",
    "render_figures",
    "render_atlas",
    "atlas_family_data",
    "blas_threads",
    "make_coupling_entropy",
    "make_attenuation",
    "make_heatmaps",
    "make_orthogonality",
    "make_filter_response",
    "make_appendix_b",
    "make_error_entropy",
    "make_learning_dynamics",
    "make_noise_gain",
    "make_policy_iteration",
    "make_deep_crosscheck",
    "make_coupling_dimension",
    "make_filter_2d",
]

#: Smallest value drawn on logarithmic axes; exact zeros are plotted there.
FLOOR = 1e-16

_QUANTILES = (0.1, 0.5, 0.9)

#: Problem sizes per figure and preset. ``"small"`` is ``small=True``, ``"full"`` the
#: default; ``"tiny"`` keeps the tests fast. Change an entry (e.g. with
#: ``monkeypatch.setitem``) to resize a figure.
SIZES: dict[str, dict[str, dict]] = {
    "coupling_entropy": {
        "tiny": dict(n_states=6, n_actions=8, cutoff=1, max_frequency=3, n_temperatures=3,
                     n_seeds=2),
        "small": dict(n_states=20, n_actions=16, cutoff=2, max_frequency=5, n_temperatures=14,
                      n_seeds=16),
        "full": dict(n_states=30, n_actions=16, cutoff=2, max_frequency=5, n_temperatures=20,
                     n_seeds=30),
    },
    "attenuation": {
        "tiny": dict(n_states=6, n_actions=8, cutoff=1, max_frequency=3, n_temperatures=3,
                     n_seeds=2),
        "small": dict(n_states=20, n_actions=16, cutoff=2, max_frequency=5, n_temperatures=14,
                      n_seeds=16),
        "full": dict(n_states=30, n_actions=16, cutoff=2, max_frequency=5, n_temperatures=20,
                     n_seeds=30),
    },
    "heatmaps": {
        "tiny": dict(n_states=3, n_actions=8, cutoff=1, max_frequency=3,
                     temperatures=(0.1, 1.0, 10.0)),
        "small": dict(n_states=5, n_actions=8, cutoff=1, max_frequency=4,
                      temperatures=(0.1, 1.0, 10.0)),
        "full": dict(n_states=6, n_actions=8, cutoff=1, max_frequency=4,
                     temperatures=(0.1, 1.0, 10.0)),
    },
    "orthogonality": {
        "tiny": dict(n_states=6, n_actions=8, cutoff=1, max_frequency=3, n_mix=5, n_seeds=1),
        "small": dict(n_states=20, n_actions=16, cutoff=2, max_frequency=5, n_mix=17,
                      n_seeds=3),
        "full": dict(n_states=40, n_actions=16, cutoff=2, max_frequency=5, n_mix=33,
                     n_seeds=5),
    },
    "filter_response": {
        "tiny": dict(n_actions=32, std=0.25, max_frequency=8, taps=(2, 3, 4)),
        "small": dict(n_actions=64, std=0.25, max_frequency=16, taps=(2, 3, 4)),
        "full": dict(n_actions=128, std=0.25, max_frequency=16, taps=(2, 3, 4)),
    },
    "appendix_b": {
        "tiny": dict(n_actions=32, std=0.1, n_peaks=3, peak_width=0.05),
        "small": dict(n_actions=128, std=0.1, n_peaks=3, peak_width=0.05),
        "full": dict(n_actions=256, std=0.1, n_peaks=3, peak_width=0.05),
    },
    "error_entropy": {
        "tiny": dict(n_states=6, n_actions=8, cutoff=1, max_frequency=3, n_temperatures=3,
                     n_seeds=2, taps=3),
        "small": dict(n_states=20, n_actions=16, cutoff=2, max_frequency=5, n_temperatures=12,
                      n_seeds=10, taps=3),
        "full": dict(n_states=30, n_actions=16, cutoff=2, max_frequency=5, n_temperatures=16,
                     n_seeds=16, taps=3),
    },
    "learning_dynamics": {
        "tiny": dict(n_states=6, n_actions=8, cutoff=1, max_frequency=3, temperature=0.3,
                     n_iter=40, n_records=10, taps=3),
        "small": dict(n_states=20, n_actions=16, cutoff=2, max_frequency=5, temperature=0.3,
                      n_iter=3000, n_records=150, taps=3),
        "full": dict(n_states=40, n_actions=16, cutoff=2, max_frequency=5, temperature=0.3,
                     n_iter=10000, n_records=250, taps=3),
    },
    "noise_gain": {
        "tiny": dict(n_states=6, n_actions=8, cutoff=1, max_frequency=3, temperature=0.3,
                     n_lengths=3, taps=3),
        "small": dict(n_states=20, n_actions=16, cutoff=2, max_frequency=5, temperature=0.3,
                      n_lengths=12, taps=3),
        "full": dict(n_states=40, n_actions=16, cutoff=2, max_frequency=5, temperature=0.3,
                     n_lengths=20, taps=3),
    },
    "policy_iteration": {
        "tiny": dict(n_states=6, n_actions=8, cutoff=1, max_frequency=3, n_temperatures=2,
                     n_seeds=1, floors=(0.0, 1e-3), taps=3, max_iter=10),
        "small": dict(n_states=20, n_actions=16, cutoff=2, max_frequency=5, n_temperatures=10,
                      n_seeds=4, floors=(0.0, 1e-3), taps=3, max_iter=50),
        "full": dict(n_states=30, n_actions=16, cutoff=2, max_frequency=5, n_temperatures=14,
                     n_seeds=8, floors=(0.0, 1e-3), taps=3, max_iter=50),
    },
    "deep_crosscheck": {
        "tiny": dict(n_states=3, n_actions=8, cutoff=1, steps=400, learning_starts=100,
                     taps=2, episode=20, every=100),
        "small": dict(n_states=6, n_actions=16, cutoff=2, steps=3000, learning_starts=500,
                      taps=3, episode=25, every=250),
        "full": dict(n_states=8, n_actions=16, cutoff=2, steps=20000, learning_starts=1000,
                     taps=3, episode=50, every=1000),
    },
    # d = 1, 2, 3 on 64 actions each, the same box basis per axis (cutoff 1, max
    # frequency 2), transitions of bandwidth 1 (inside the low band) on every axis
    "coupling_dimension": {
        "tiny": dict(n_states=4, shapes=((64,), (8, 8), (4, 4, 4)), cutoff=1, max_frequency=2,
                     bandwidth=1, n_temperatures=3, n_seeds=2),
        "small": dict(n_states=12, shapes=((64,), (8, 8), (4, 4, 4)), cutoff=1,
                      max_frequency=2, bandwidth=1, n_temperatures=10, n_seeds=6),
        "full": dict(n_states=20, shapes=((64,), (8, 8), (4, 4, 4)), cutoff=1,
                     max_frequency=2, bandwidth=1, n_temperatures=14, n_seeds=12),
    },
    # std = taps / n_actions puts every tap shift 2 std k / taps on a grid point
    "filter_2d": {
        "tiny": dict(n_actions=16, std=0.25, taps=4),
        "small": dict(n_actions=32, std=0.125, taps=4),
        "full": dict(n_actions=64, std=0.0625, taps=4),
    },
}

#: Temperature range of the entropy sweeps: low enough for sharp policies, high enough
#: for nearly uniform ones, and where the on-policy densities are mostly defined.
T_RANGE = (0.02, 20.0)


# ------------------------------------------------------------------------ helpers
def _size(name: str, small: bool) -> dict:
    return dict(SIZES[name]["small" if small else "full"])


def _seeds(rng, n: int) -> list[int]:
    return [int(s) for s in np.random.default_rng(rng).integers(0, 2**31 - 1, size=n)]


def _garnet(sz: dict, seed: int, **kw) -> TabularMDP:
    S = sz["n_states"]
    return garnet(S, sz["n_actions"], min(5, S), rng=seed, **kw)


def _basis(sz: dict) -> FourierBasis:
    return FourierBasis(sz["n_actions"], sz["cutoff"], sz["max_frequency"])


def _replay(mdp: TabularMDP, temperature: float) -> np.ndarray:
    """What a replay buffer holds: the soft policy iteration path from uniform to pi*."""
    return replay_density(mdp, soft_policy_iteration(mdp, temperature).policies)


def _temperatures(n: int) -> np.ndarray:
    return np.geomspace(T_RANGE[0], T_RANGE[1], n)


def _entropy_sweep(name: str, small: bool, rng) -> pd.DataFrame:
    sz = _size(name, small)
    return coupling_sweep(functools.partial(_garnet, sz), _basis(sz),
                          temperatures=_temperatures(sz["n_temperatures"]),
                          seeds=_seeds(rng, sz["n_seeds"]), density=["on-policy", "replay"],
                          progress=False, workers=1)


def _quantile_table(df: pd.DataFrame, by: Sequence[str], columns: Sequence[str]) -> pd.DataFrame:
    """Quantiles (10/50/90 %) per group, wide: ``<column>_q10``, ``_q50``, ``_q90``."""
    q = aggregate_quantiles(df, by=list(by), columns=list(columns), quantiles=_QUANTILES)
    wide = q.pivot_table(index=list(by), columns="quantile", values=list(columns),
                         dropna=False)
    wide.columns = [f"{c}_q{round(100 * p):02d}" for c, p in wide.columns]
    grouped = df.groupby(list(by))
    counts = grouped.size().rename("n_mdps")
    # MDPs whose metric is defined (not singular): quantiles are over these only
    valid = grouped[columns[-1]].count().rename("n_valid")
    return wide.join(counts).join(valid).reset_index()


# ------------------------------------------------------------------ 1. coupling
def make_coupling_entropy(small: bool = False, rng=None) -> pd.DataFrame:
    """``|Gamma^LH|_2`` against the policy's entropy, quantiles over random Garnet MDPs.

    Boltzmann policies of the soft optimum at temperatures in :data:`T_RANGE`, evaluated
    on-policy and under a replay density (the soft policy iteration path), for the
    classic and band-limited targets.

    Parameters
    ----------
    small : bool
        The ``"small"`` preset of :data:`SIZES` instead of ``"full"``.
    rng : int, numpy.random.Generator or None
        Draws the MDP seeds.

    Returns
    -------
    pandas.DataFrame
        One row per (temperature, density, target): ``value`` (the temperature),
        ``density``, ``target``, quantiles ``entropy_q10/q50/q90`` and
        ``coupling_norm_q10/q50/q90`` over the MDPs whose system was regular,
        ``n_mdps`` (MDPs in the group), ``n_valid`` (regular ones) and ``n_singular``.
    """
    df = _entropy_sweep("coupling_entropy", small, rng)
    by = ["value", "density", "target"]
    out = _quantile_table(df, by, ["entropy", "coupling_norm"])
    sing = df.groupby(by).singular.sum().rename("n_singular").reset_index()
    out = out.merge(sing, on=by)
    return out.rename(columns={"value": "temperature"})


# ---------------------------------------------------------------- 2. attenuation
def make_attenuation(small: bool = False, rng=None) -> pd.DataFrame:
    """``|V_LH|_F`` and ``|Delta_LH|_F`` against entropy: the attenuation inequality.

    The same sweep as :func:`make_coupling_entropy` (the norms do not depend on the
    target). The paper claims ``|V_LH| < |Delta_LH|``; ``ratio`` is
    ``|V_LH|_F / |Delta_LH|_F`` per MDP, and ``frac_holds`` the fraction of MDPs where
    the inequality holds.

    Parameters
    ----------
    small : bool
    rng : int, numpy.random.Generator or None

    Returns
    -------
    pandas.DataFrame
        One row per (temperature, density): quantiles of ``entropy``, ``v_lh_norm``,
        ``delta_lh_norm``, ``u_lh_norm`` and ``ratio`` over the regular MDPs,
        ``frac_holds`` (among those), ``n_mdps`` and ``n_valid``.
    """
    df = _entropy_sweep("attenuation", small, rng)
    df = df[df.target == "classic"].copy()
    df["ratio"] = df.v_lh_norm / df.delta_lh_norm
    by = ["value", "density"]
    out = _quantile_table(df, by, ["entropy", "v_lh_norm", "delta_lh_norm", "u_lh_norm",
                                   "ratio"])
    ok = df[np.isfinite(df.ratio)]
    holds = (ok.assign(h=ok.v_lh_norm < ok.delta_lh_norm).groupby(by).h.mean()
             .rename("frac_holds").reset_index())
    return out.merge(holds, on=by, how="left").rename(columns={"value": "temperature"})


# ------------------------------------------------------------------- 3. heatmaps
def make_heatmaps(small: bool = False, rng=None) -> pd.DataFrame:
    """Entries of ``V``, ``Delta`` and ``Gamma^LH`` of one small Garnet MDP at three temperatures.

    On-policy density, Boltzmann policy of the soft optimum. ``V`` and ``Delta`` are in
    the paper's band-major order (all low ``(s, k)`` first, state-major within a band).
    ``Gamma^LH = M_LL^{-1} M_LH`` of the classic target (``Delta_LL^{-1} Delta_LH``) and
    of the band-limited target (``Delta_LL^{-1} V_LH``) have rows ``(s, k)`` of the low
    band and columns ``(s, k)`` of the high band, both state-major (the order of the
    low and high blocks of ``V``).

    On-policy the classic coupling is block diagonal over states,
    ``Gamma_s = V_{LL,s}^{-1} V_{LH,s}`` (the regression of the high modes on the low
    ones under ``pi(.|s)``), because the constant is a low mode; the band-limited one
    is not.

    Parameters
    ----------
    small : bool
    rng : int, numpy.random.Generator or None

    Returns
    -------
    pandas.DataFrame
        Long format: ``temperature``, ``entropy``, ``matrix`` (``"V"``, ``"Delta"``,
        ``"Gamma_LH classic"``, ``"Gamma_LH bandlimited"``), ``row``, ``col``, ``value``
        (signed) and ``n_low_rows`` (``S * n_low``, where the low block ends in ``V`` and
        ``Delta``).
    """
    sz = _size("heatmaps", small)
    basis = _basis(sz)
    mdp = _garnet(sz, _seeds(rng, 1)[0])
    frames = []
    cut = mdp.n_states * basis.n_low
    for T in sz["temperatures"]:
        pi = soft_value_iteration(mdp, T).policy
        blk = projected_blocks(mdp, pi, basis, T, "classic")
        mats = [("V", blk.V), ("Delta", blk.Delta)]
        for target in ("classic", "bandlimited"):
            mats.append((f"Gamma_LH {target}",
                         solve_fixed_point(mdp, pi, basis, T, target).coupling))
        for name, mat in mats:
            r, c = np.indices(mat.shape)
            frames.append(pd.DataFrame(dict(
                temperature=float(T), entropy=float(normalized_entropy(pi).mean()),
                matrix=name, row=r.ravel(), col=c.ravel(), value=mat.ravel(),
                n_low_rows=cut)))
    return pd.concat(frames, ignore_index=True)


# -------------------------------------------------------------- 4. orthogonality
def make_orthogonality(small: bool = False, rng=None) -> pd.DataFrame:
    """``max |q_classic - q_bandlimited|`` against the policy's high-band content.

    Policies ``(1 - lam) uniform + lam pi_sharp`` with ``pi_sharp`` the Boltzmann policy
    of ``Q*`` at temperature 0.1, for ``lam = 0`` and ``lam`` from ``1e-6`` to 1,
    evaluated at temperature 0.3 on-policy and under a fixed arbitrary off-policy
    density. At ``lam = 0`` (no high-band content) the two fixed points must coincide
    for *any* density, since ``P_pi Phi^H = 0`` then.

    Parameters
    ----------
    small : bool
    rng : int, numpy.random.Generator or None

    Returns
    -------
    pandas.DataFrame
        ``seed``, ``density`` (``"on-policy"``, ``"off-policy"``), ``mix`` (``lam``),
        ``high_content`` ``|pi phi^H|_F``, ``max_diff`` ``max |q_c - q_b|`` (NaN where a
        system was singular), ``q_scale`` ``max |q_c|``, ``temperature`` (of the
        evaluation) and ``floor`` (where zeros are drawn on the log axes).
    """
    sz = _size("orthogonality", small)
    basis = _basis(sz)
    S, A = sz["n_states"], sz["n_actions"]
    mixes = np.concatenate([[0.0], np.geomspace(1e-6, 1.0, sz["n_mix"] - 1)])
    T_eval, T_sharp = 0.3, 0.1
    rows = []
    for seed in _seeds(rng, sz["n_seeds"]):
        mdp = _garnet(sz, seed)
        sharp = soft_value_iteration(mdp, T_sharp).policy
        uni = uniform_policy(S, A)
        g = np.random.default_rng(seed)
        off = g.uniform(0.2, 1.0, size=(S, A))
        off /= off.sum()
        for lam in mixes:
            pi = (1.0 - lam) * uni + lam * sharp
            content = float(np.linalg.norm(pi @ basis.high))
            for dname, dens in (("on-policy", None), ("off-policy", off)):
                try:
                    qc = solve_fixed_point(mdp, pi, basis, T_eval, "classic", dens).q
                    qb = solve_fixed_point(mdp, pi, basis, T_eval, "bandlimited", dens).q
                    diff, scale = float(np.abs(qc - qb).max()), float(np.abs(qc).max())
                except SingularSystemError:  # a sharp policy's on-policy Gram blocks
                    diff = scale = np.nan
                rows.append(dict(seed=seed, density=dname, mix=float(lam),
                                 high_content=content, max_diff=diff, q_scale=scale,
                                 temperature=T_eval, floor=FLOOR))
    return pd.DataFrame(rows)


# ------------------------------------------------------------ 5. filter response
def make_filter_response(small: bool = False, rng=None) -> pd.DataFrame:
    """Gains of the sinc filter (``taps`` = 2, 3, 4; raw and normalised) on the DFT modes.

    Closed-form curves (:func:`~fourier_sac.filters.sinc_response`,
    :func:`~fourier_sac.filters.gaussian_response`, the ideal low-pass step) on a fine
    angular-frequency grid, and the gains of the grid filters
    (:func:`~fourier_sac.filters.frequency_response` of
    :func:`~fourier_sac.filters.sinc_filter`,
    :func:`~fourier_sac.filters.gaussian_kernel_filter`,
    :func:`~fourier_sac.filters.ideal_lowpass`) on each basis mode. ``rng`` is unused
    (nothing is random).

    Parameters
    ----------
    small : bool
    rng : ignored

    Returns
    -------
    pandas.DataFrame
        ``filter`` (``"sinc K=2"``, ..., ``"gaussian kernel"``, ``"ideal low-pass"``),
        ``normalized`` (bool; the Gaussian and ideal filters appear in both panels),
        ``source`` (``"closed form"`` or ``"grid"``), ``omega`` (rad per action unit),
        ``gain``, plus ``std``, ``w_cutoff = pi / (2 std)``, ``n_actions``.
    """
    sz = _size("filter_response", small)
    A, std = sz["n_actions"], sz["std"]
    w_cut = angular_cutoff(std)
    basis = FourierBasis(A, cutoff_from_std(std, "dft"), sz["max_frequency"])
    om_grid = mode_angular_frequency(basis)
    keep = np.r_[0, np.flatnonzero(np.diff(om_grid) > 0) + 1]  # one column per frequency
    om_grid = om_grid[keep]
    om = np.linspace(0.0, om_grid[-1], 401)
    rows = []

    def add(name, normalized, source, omega, gain):
        rows.append(pd.DataFrame(dict(filter=name, normalized=normalized, source=source,
                                      omega=np.asarray(omega, float),
                                      gain=np.asarray(gain, float))))

    for normalized in (False, True):
        for taps in sz["taps"]:
            name = f"sinc K={taps}"
            add(name, normalized, "closed form", om, sinc_response(om, taps, std, normalized))
            H = sinc_filter(A, std, taps, normalize=normalized)
            add(name, normalized, "grid", om_grid, frequency_response(H, basis)[keep])
        add("gaussian kernel", normalized, "closed form", om, gaussian_response(om, std))
        add("gaussian kernel", normalized, "grid", om_grid,
            frequency_response(gaussian_kernel_filter(A, std), basis)[keep])
        add("ideal low-pass", normalized, "closed form", om, (om <= w_cut + 1e-9).astype(float))
        add("ideal low-pass", normalized, "grid", om_grid,
            frequency_response(ideal_lowpass(basis), basis)[keep])
    out = pd.concat(rows, ignore_index=True)
    return out.assign(std=std, w_cutoff=w_cut, n_actions=A)


# ----------------------------------------------------------------- 6. appendix B
def make_appendix_b(small: bool = False, rng=None) -> pd.DataFrame:
    """Appendix B on one critic: a multipeak ``Q`` along the action axis, smoothed two ways.

    ``E_{a ~ N(mu, sigma)} Q(a)`` as a function of ``mu`` (the Gaussian policy kernel
    applied to ``Q``) against the ideal low-pass of ``Q`` at ``w_cutoff = pi / (2 sigma)``
    (the DFT basis cut at :func:`~fourier_sac.basis.cutoff_from_std`), with the
    amplitude spectra of all three.

    Parameters
    ----------
    small : bool
    rng : int, numpy.random.Generator or None
        Draws the multipeak shape.

    Returns
    -------
    pandas.DataFrame
        ``panel`` (``"action"``: ``x`` the action or policy mean; ``"spectrum"``: ``x``
        the integer frequency ``k``, angular frequency ``pi k``), ``curve``
        (``"Q"``, ``"Gaussian policy"``, ``"ideal low-pass"``), ``value`` (the critic,
        or the root energy ``sqrt(sum of squared coefficients)`` at frequency ``k``),
        ``std``, ``cutoff`` (integer frequency), ``w_cutoff``.
    """
    sz = _size("appendix_b", small)
    A, std = sz["n_actions"], sz["std"]
    q = reward_shape("multipeak", 1, A, n_peaks=sz["n_peaks"], peak_width=sz["peak_width"],
                     rng=_seeds(rng, 1)[0])[0]
    cut = cutoff_from_std(std, "dft")
    basis = FourierBasis.complete(A, cut)
    curves = {"Q": q, "Gaussian policy": gaussian_kernel_filter(A, std) @ q,
              "ideal low-pass": basis.lowpass() @ q}
    x = action_grid(A, "periodic")
    freqs = np.arange(basis.max_frequency + 1)
    rows = []
    for name, c in curves.items():
        rows.append(pd.DataFrame(dict(panel="action", x=x, curve=name, value=c)))
        coef = basis.coefficients(c)
        energy = np.bincount(basis.frequencies, weights=coef**2, minlength=freqs.size)
        rows.append(pd.DataFrame(dict(panel="spectrum", x=freqs.astype(float), curve=name,
                                      value=np.sqrt(energy))))
    return pd.concat(rows, ignore_index=True).assign(std=std, cutoff=cut,
                                                     w_cutoff=angular_cutoff(std))


# ----------------------------------------------------------- 7. error vs entropy
def make_error_entropy(small: bool = False, rng=None) -> pd.DataFrame:
    """Relative ``N``-norm error of each target's fixed point against the exact soft Q.

    Targets: classic, band-limited, the paper's normalised sinc filter (``taps`` from
    :data:`SIZES`, width the policy's own std per state, clipped as in
    :meth:`~fourier_sac.targets.Target.sinc`) and the low-resolution
    solution (the classic target on the low band alone); ``best`` is the
    ``N``-projection of the exact soft Q on the whole basis (the best any critic in the
    basis can do). Boltzmann policies of ``Q*`` over :data:`T_RANGE`, on-policy and
    replay densities, quantiles over random Garnet MDPs.

    Parameters
    ----------
    small : bool
    rng : int, numpy.random.Generator or None

    Returns
    -------
    pandas.DataFrame
        One row per (temperature, density, target): quantiles ``entropy_q*``,
        ``error_q*`` (over the regular MDPs), ``n_mdps``, ``n_valid`` and ``n_singular``.
    """
    sz = _size("error_entropy", small)
    basis = _basis(sz)
    low = basis.low_band()
    rows = []
    for seed in _seeds(rng, sz["n_seeds"]):
        mdp = _garnet(sz, seed)
        for T in _temperatures(sz["n_temperatures"]):
            pi = soft_value_iteration(mdp, T).policy
            ent = float(normalized_entropy(pi).mean())
            targets = ["classic", "bandlimited", Target.sinc(pi, mdp.grid, sz["taps"],
                                                           action_shape=mdp.action_shape)]
            names = ["classic", "bandlimited", targets[2].name, "lowres", "best"]
            for dname in ("on-policy", "replay"):
                base = dict(seed=seed, temperature=float(T), density=dname, entropy=ent)
                try:
                    n = stationary_density(mdp, pi) if dname == "on-policy" else _replay(mdp, T)
                    res = point_metrics(mdp, basis, pi, T, targets, n)
                except (SingularSystemError, ValueError):
                    rows += [dict(base, target=t, error=np.nan, singular=True) for t in names]
                    continue
                for r in res:
                    rows.append(dict(base, target=r["target"], error=r["error"],
                                     singular=bool(r["singular"])))
                best = next((r["best_error"] for r in res if not r["singular"]), np.nan)
                rows.append(dict(base, target="best", error=best, singular=bool(np.isnan(best))))
                try:
                    q_low = solve_fixed_point(mdp, pi, low, T, "classic", n).q
                    exact = exact_soft_q(mdp, pi, T)
                    err = density_norm(q_low - exact, n) / (density_norm(exact, n) or 1.0)
                    rows.append(dict(base, target="lowres", error=err, singular=False))
                except SingularSystemError:
                    rows.append(dict(base, target="lowres", error=np.nan, singular=True))
    df = pd.DataFrame(rows)
    by = ["temperature", "density", "target"]
    out = _quantile_table(df, by, ["entropy", "error"])
    sing = df.groupby(by).singular.sum().rename("n_singular").reset_index()
    order = {t: i for i, t in enumerate(pd.unique(df.target))}
    out = out.merge(sing, on=by)
    return (out.assign(_o=out.target.map(order)).sort_values(["density", "_o", "temperature"])
            .drop(columns="_o").reset_index(drop=True))


# ---------------------------------------------------------- 8. learning dynamics
def make_learning_dynamics(small: bool = False, rng=None) -> pd.DataFrame:
    """Per-band errors of expected (mean-path) TD(0) over iterations, for every target.

    One Garnet MDP, the Boltzmann policy of ``Q*`` at the preset's temperature,
    on-policy density, the common step size of
    :func:`~fourier_sac.analysis.dynamics.td_step_size` (stable for the classic target)
    for all targets: classic, band-limited, the normalised sinc filter and the
    low-resolution problem (the classic target on the low band alone, which has no high
    band). Errors are against each target's own closed-form fixed point.

    Parameters
    ----------
    small : bool
    rng : int, numpy.random.Generator or None

    Returns
    -------
    pandas.DataFrame
        :func:`~fourier_sac.analysis.dynamics.mean_path_td`'s columns (``iteration``,
        ``target``, ``error_low``, ``error_high``, ``error``, ``error_q``,
        ``error_exact``, ``step_size``, ``diverged``) plus the initial errors
        ``error_low0``, ``error_high0`` per target, ``temperature`` and ``entropy``
        (``error_high`` is NaN for ``lowres``).
    """
    from .analysis.dynamics import mean_path_td, td_step_size

    sz = _size("learning_dynamics", small)
    basis = _basis(sz)
    mdp = _garnet(sz, _seeds(rng, 1)[0])
    T = sz["temperature"]
    pi = soft_value_iteration(mdp, T).policy
    eta = td_step_size(mdp, pi, basis)
    every = max(1, sz["n_iter"] // sz["n_records"])
    targets = ["classic", "bandlimited", Target.sinc(pi, mdp.grid, sz["taps"],
                                                           action_shape=mdp.action_shape)]
    df = mean_path_td(mdp, pi, basis, T, targets, step_size=eta, n_iter=sz["n_iter"],
                      record_every=every)
    low = mean_path_td(mdp, pi, basis.low_band(), T, ["classic"], step_size=eta,
                       n_iter=sz["n_iter"], record_every=every)
    low = low.assign(target="lowres", error_high=np.nan)
    df = pd.concat([df, low], ignore_index=True)
    first = df[df.iteration == 0].set_index("target")
    df["error_low0"] = df.target.map(first.error_low)
    df["error_high0"] = df.target.map(first.error_high)
    return df.assign(temperature=T, entropy=float(normalized_entropy(pi).mean()))


# ------------------------------------------------------------------ 9. noise gain
def make_noise_gain(small: bool = False, rng=None) -> pd.DataFrame:
    """Noise gain of every target's fixed point against the reward noise's correlation length.

    :func:`~fourier_sac.analysis.noise.noise_sweep` on one Garnet MDP, the Boltzmann
    policy of ``Q*`` at the preset's temperature, on-policy density, for the classic,
    band-limited and normalised sinc-filter targets, correlation lengths from 0.02 to 2
    action units (the axis has length 2).

    Parameters
    ----------
    small : bool
    rng : int, numpy.random.Generator or None

    Returns
    -------
    pandas.DataFrame
        ``noise_sweep``'s rows (``length``, ``target``, ``gain_low``, ``gain_high``,
        ``gain_q``, ``gain_value``, ...) plus ``temperature`` and ``entropy``.
    """
    from .analysis.noise import noise_sweep

    sz = _size("noise_gain", small)
    basis = _basis(sz)
    mdp = _garnet(sz, _seeds(rng, 1)[0])
    T = sz["temperature"]
    pi = soft_value_iteration(mdp, T).policy
    targets = ["classic", "bandlimited", Target.sinc(pi, mdp.grid, sz["taps"],
                                                           action_shape=mdp.action_shape)]
    lengths = np.geomspace(0.02, 2.0, sz["n_lengths"])
    df = noise_sweep(mdp, pi, basis, targets, lengths=lengths, white=0.0)
    return df.assign(temperature=T, entropy=float(normalized_entropy(pi).mean()))


# ----------------------------------------------------------- 10. policy iteration
def make_policy_iteration(small: bool = False, rng=None) -> pd.DataFrame:
    """True soft return of soft policy iteration's final policy, per evaluator and temperature.

    Evaluators: ``"exact"`` (reaches the soft optimum), ``"classic"``,
    ``"bandlimited"``, ``"lowres"`` and the normalised sinc filter (``taps`` from
    :data:`SIZES`) at the width ``sigma = 1 / (2 cutoff)`` whose cutoff
    ``pi / (2 sigma)`` is the basis's band limit. Each run starts from the uniform
    policy; every improved policy is mixed with an exploration ``floor`` (one run per
    floor of the preset, e.g. none and ``1e-3``). Temperatures from 0.01 to 5.

    Parameters
    ----------
    small : bool
    rng : int, numpy.random.Generator or None

    Returns
    -------
    pandas.DataFrame
        ``seed``, ``floor``, ``temperature``, ``evaluator``, ``status`` (``"converged"``,
        ``"cycle"``, ``"singular"``, ``"diverged"`` or ``"max_iter"``), ``iterations``,
        ``soft_return`` (true soft return ``mu . V^pi`` of the last policy),
        ``optimal_return`` (of the soft optimum, the same for every evaluator),
        ``gap = optimal_return - soft_return`` (>= 0 up to rounding) and
        ``rel_gap = gap / |optimal_return|``.
    """
    sz = _size("policy_iteration", small)
    basis = _basis(sz)
    std = 1.0 / (2 * sz["cutoff"])
    temps = np.geomspace(0.01, 5.0, sz["n_temperatures"])
    rows = []
    for seed in _seeds(rng, sz["n_seeds"]):
        mdp = _garnet(sz, seed)
        H = sinc_filter(mdp.n_actions, std, sz["taps"], grid=mdp.grid)
        evaluators = ["exact", "classic", "bandlimited", "lowres",
                      Target("filtered", H, label=f"sinc K={sz['taps']}")]
        for T in temps:
            opt = float(mdp.initial @ soft_value_iteration(mdp, T).v)
            for floor in sz["floors"]:
                for ev in evaluators:
                    res = soft_policy_iteration(mdp, T, ev, basis, floor=floor,
                                                max_iter=sz["max_iter"])
                    ret = float(res.history.soft_return.iloc[-1])
                    name = ev if isinstance(ev, str) else ev.name
                    rows.append(dict(seed=seed, floor=float(floor), temperature=float(T),
                                     evaluator=name, status=res.status,
                                     iterations=int(res.history.iteration.max()),
                                     soft_return=ret, optimal_return=opt, gap=opt - ret,
                                     rel_gap=(opt - ret) / abs(opt)))
    return pd.DataFrame(rows)


# ---------------------------------------------------------- 11. deep cross-check
def make_deep_crosscheck(small: bool = False, rng=None) -> pd.DataFrame:
    """Deep SAC critics along training against the linear theory's prediction for them.

    Plain SAC and band-limited SAC (the paper's sinc filter, ``taps`` from :data:`SIZES`)
    are trained on the continuous-action lift of one Garnet MDP
    (:class:`~fourier_sac.deep.envs.TabularMDPEnv`, the ``fast`` preset, MLP critics).
    Every few hundred steps :func:`~fourier_sac.deep.bridge.mlp_crosscheck` compares the
    learned critic on the grid with the fixed point of the agent's *own* target (the
    plain target, or the grid filter its sinc taps implement, with the current actor)
    under the replay buffer's moments, and with the exact soft Q of the current actor.

    Parameters
    ----------
    small : bool
    rng : int, numpy.random.Generator or None
        Draws the MDP and the training seed.

    Returns
    -------
    pandas.DataFrame
        :data:`~fourier_sac.deep.bridge.MLP_CROSSCHECK_COLUMNS` for both variants, plus
        ``filter_taps`` and ``steps``.
    """
    import tempfile

    from .deep import preset
    from .deep.bridge import mlp_crosscheck

    sz = _size("deep_crosscheck", small)
    seed = _seeds(rng, 1)[0]
    mdp = _garnet(sz, seed, discount=0.8)
    frames = []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "mdp.npz"
        mdp.save(path)
        for n_taps in (0, sz["taps"]):
            cfg = preset("fast", env=f"tabular:{path}", filter_taps=n_taps, steps=sz["steps"],
                         seed=seed % 10_000, discount=mdp.discount,
                         max_episode_steps=sz["episode"],
                         learning_starts=sz["learning_starts"], checkpoint_every=0)
            df = mlp_crosscheck(cfg, every=sz["every"], cutoff=sz["cutoff"])
            frames.append(df.assign(filter_taps=n_taps, steps=sz["steps"]))
    return pd.concat(frames, ignore_index=True)


def _shape_name(shape: Sequence[int]) -> str:
    return "x".join(str(int(a)) for a in shape)


def _garnet_nd(sz: dict, shape: tuple, seed: int) -> TabularMDP:
    S = sz["n_states"]
    actions = shape[0] if len(shape) == 1 else tuple(shape)
    return garnet(S, actions, min(5, S), bandwidth=sz["bandwidth"], rng=seed)


def make_coupling_dimension(small: bool = False, rng=None) -> pd.DataFrame:
    """``|Gamma^LH|_2`` against the policy's entropy on 1-, 2- and 3-axis action grids.

    The sweep of :func:`make_coupling_entropy` (Boltzmann policies of the soft optimum
    over :data:`T_RANGE`, on-policy and replay densities, classic and band-limited
    targets, quantiles over random Garnet MDPs) on each action grid of the preset's
    ``shapes`` (64, 8 x 8 and 4 x 4 x 4 actions: the same number of actions, so the
    same normalised entropy scale). Every grid has the same basis per axis, a box band
    (:class:`~fourier_sac.basis.FourierBasis` with ``band="max"``) with the preset's
    ``cutoff`` and ``max_frequency`` (1 and 2: the 1-D basis has 5 columns, 3 low; the
    8 x 8 one 25, 9 low; the 4 x 4 x 4 one is complete, 64 columns, 27 low), and
    Garnet transitions of ``bandwidth`` 1 on every axis (inside the low band). The same
    MDP seeds are used for every grid.

    ``uniform_coupling`` is the largest coupling norm over the MDPs at the uniform
    policy (the end of the entropy axis, where the stationary density is also the
    replay one): every non-constant mode has zero mean there, so ``M_LH = 0`` for both
    targets and any number of axes (paper_appendix.md, section 5).

    Parameters
    ----------
    small : bool
    rng : int, numpy.random.Generator or None
        Draws the MDP seeds.

    Returns
    -------
    pandas.DataFrame
        One row per (grid, temperature, density, target): ``dimension`` (``d``),
        ``action_shape`` (``"64"``, ``"8x8"``, ``"4x4x4"``), ``n_actions``,
        ``n_columns``, ``n_low``, ``temperature``, ``density``, ``target``, quantiles
        ``entropy_q10/q50/q90`` and ``coupling_norm_q10/q50/q90`` over the regular MDPs,
        ``n_mdps``, ``n_valid``, ``n_singular`` and ``uniform_coupling``.
    """
    sz = _size("coupling_dimension", small)
    seeds = _seeds(rng, sz["n_seeds"])
    temps = _temperatures(sz["n_temperatures"])
    densities = ["on-policy", "replay"]
    by = ["value", "density", "target"]
    frames = []
    for shape in sz["shapes"]:
        shape = tuple(int(a) for a in shape)
        actions = shape[0] if len(shape) == 1 else shape
        basis = FourierBasis(actions, sz["cutoff"], sz["max_frequency"])
        make = functools.partial(_garnet_nd, sz, shape)
        df = coupling_sweep(make, basis, temperatures=temps, seeds=seeds, density=densities,
                            progress=False, workers=1)
        out = _quantile_table(df, by, ["entropy", "coupling_norm"])
        sing = df.groupby(by).singular.sum().rename("n_singular").reset_index()
        out = out.merge(sing, on=by)
        quantiles = [f"{c}_q{q}" for c in ("entropy", "coupling_norm") for q in ("10", "50", "90")]
        out = out[by + quantiles + ["n_mdps", "n_valid", "n_singular"]]
        uniform = {}
        for seed in seeds:
            mdp = make(seed)
            uni = uniform_policy(mdp.n_states, mdp.n_actions)
            n = stationary_density(mdp, uni)
            for target in ("classic", "bandlimited"):
                g = solve_fixed_point(mdp, uni, basis, T_RANGE[1], target, n).coupling_norm
                uniform[target] = max(uniform.get(target, 0.0), float(g))
        out["uniform_coupling"] = out.target.map(uniform)
        out.insert(0, "n_low", basis.n_low)
        out.insert(0, "n_columns", basis.n_columns)
        out.insert(0, "n_actions", basis.n_actions)
        out.insert(0, "action_shape", _shape_name(shape))
        out.insert(0, "dimension", len(shape))
        frames.append(out)
    return pd.concat(frames, ignore_index=True).rename(columns={"value": "temperature"})


# ------------------------------------------------------------- 13. 2-D filter
def make_filter_2d(small: bool = False, rng=None) -> pd.DataFrame:
    """The separable and tensor-product sinc filters on a 2-D grid against the ideal box.

    On an ``n x n`` periodic action grid (``n_actions`` per axis) with the same std on
    both axes, the gains on every tensor DFT mode of
    :func:`~fourier_sac.filters.separable_sinc_filter` (the paper's filter as the deep
    runner applies it: the mean over the axes of a 1-D sinc filter along each),
    :func:`~fourier_sac.filters.tensor_sinc_filter` (the 1-D filter along both axes at
    once) and :func:`~fourier_sac.filters.ideal_lowpass` of the complete box-band basis
    split at the paper's cutoff :func:`~fourier_sac.basis.cutoff_from_std` (all
    normalised to unit DC gain), with their closed forms
    (:func:`~fourier_sac.filters.separable_sinc_response`,
    :func:`~fourier_sac.filters.tensor_sinc_response`, the box indicator). The preset's
    ``std = taps / n_actions`` puts every tap on a grid point, so grid and closed form
    agree to rounding. ``rng`` is unused (nothing is random).

    The separable response is ``(h(w_1) + h(w_2)) / 2`` for the 1-D response ``h``: it
    stays near ``1/2`` along both axes however high the other frequency, so it passes
    the cross-shaped region where *either* axis frequency is low; the box passes only
    the square where both are. The summary columns measure it.

    Parameters
    ----------
    small : bool
    rng : ignored

    Returns
    -------
    pandas.DataFrame
        One row per frequency vector ``(f1, f2)`` with ``0 <= f1, f2 <= n / 2`` (the
        gains are even in each frequency): ``f1``, ``f2`` (integer DFT frequencies,
        angular ``pi f``), ``n_modes`` (basis columns at that vector: cos/sin products),
        ``region`` (``"box"``: both ``<= cutoff``; ``"cross"``: exactly one;
        ``"outside"``: neither), the grid gains ``separable``, ``tensor``, ``ideal`` and
        the closed forms ``separable_closed``, ``tensor_closed``, ``ideal_closed``; and
        constants: ``n_actions``, ``std``, ``taps``, ``cutoff``, ``column_spread``
        (largest difference between the gains of the columns of one vector),
        ``leakage_<filter>`` (the share of the filter's output energy outside the box,
        ``sum_out h^2 / sum h^2`` over all columns: white input),
        ``cross_share_<filter>`` (the share of that outside energy in the cross),
        ``axis_nyquist_<filter>`` (the gain at ``(n/2, 0)``, where the box has 0) and
        ``axis_min_separable`` (the smallest separable gain on the axis ``(f, 0)``
        past the cutoff).
    """
    sz = _size("filter_2d", small)
    n, std, taps = sz["n_actions"], sz["std"], sz["taps"]
    shape = (n, n)
    cut = cutoff_from_std(std, "dft")
    basis = FourierBasis.complete(shape, cut)
    omega = mode_angular_frequency(basis)
    gains = {
        "separable": frequency_response(separable_sinc_filter(shape, std, taps), basis),
        "tensor": frequency_response(tensor_sinc_filter(shape, std, taps), basis),
        "ideal": frequency_response(ideal_lowpass(basis), basis),
    }
    closed = {
        "separable_closed": separable_sinc_response(omega, taps, [std, std]),
        "tensor_closed": tensor_sinc_response(omega, taps, [std, std]),
        "ideal_closed": (basis.frequencies.max(axis=1) <= cut).astype(float),
    }
    f = basis.frequencies
    cols = pd.DataFrame(dict(f1=f[:, 0], f2=f[:, 1], **gains, **closed))
    grouped = cols.groupby(["f1", "f2"])
    out = grouped.mean().reset_index()
    spread = float((grouped[list(gains)].max() - grouped[list(gains)].min()).to_numpy().max())
    out.insert(2, "n_modes", grouped.size().to_numpy())
    n_low = (out.f1 <= cut).astype(int) + (out.f2 <= cut).astype(int)
    out.insert(3, "region", np.array(["outside", "cross", "box"])[n_low.to_numpy()])
    box = f.max(axis=1) <= cut
    cross = (f.min(axis=1) <= cut) & ~box
    summary = dict(n_actions=n, std=std, taps=taps, cutoff=cut, column_spread=spread)
    for name, h in gains.items():
        total, outside = float((h**2).sum()), float((h[~box] ** 2).sum())
        summary[f"leakage_{name}"] = outside / total
        summary[f"cross_share_{name}"] = (float((h[cross] ** 2).sum()) / outside
                                          if outside > 1e-24 else 0.0)
        nyq = (f[:, 0] == n // 2) & (f[:, 1] == 0)
        summary[f"axis_nyquist_{name}"] = float(h[nyq].mean())
    past = (f[:, 1] == 0) & (f[:, 0] > cut)
    summary["axis_min_separable"] = float(gains["separable"][past].min())
    return out.assign(**summary)


# ---------------------------------------------------------------------- registry
@dataclass(frozen=True)
class FigureSpec:
    """One figure: its data and plot functions and what it shows.

    Attributes
    ----------
    name : str
        Short snake_case name; the files are ``<name>.png`` and ``<name>.csv``.
    title : str
    description : str
        One sentence on what the figure shows.
    data : callable ``(small: bool, rng) -> pandas.DataFrame``
    plot : callable ``(pandas.DataFrame) -> matplotlib.figure.Figure``
    """

    name: str
    title: str
    description: str
    data: Callable[..., pd.DataFrame]
    plot: Callable[[pd.DataFrame], object]


_SPECS = [
    FigureSpec(
        "coupling_entropy", "Coupling norm against policy entropy",
        "The spectral norm of the low/high coupling Gamma^LH against the mean normalised "
        "policy entropy, classic and band-limited targets, on-policy and under a replay "
        "density, median and 10-90 % band over random Garnet MDPs.",
        make_coupling_entropy, plotting.plot_coupling_entropy),
    FigureSpec(
        "attenuation", "Attenuation inequality |V_LH| < |Delta_LH|",
        "The Frobenius norms of V_LH and Delta_LH and their ratio against the policy "
        "entropy, on-policy and under a replay density, over random Garnet MDPs.",
        make_attenuation, plotting.plot_attenuation),
    FigureSpec(
        "heatmaps", "V, Delta and Gamma^LH at three temperatures",
        "Absolute entries of V, Delta (band-major) and the classic and band-limited "
        "Gamma^LH of a small Garnet MDP on-policy at three temperatures.",
        make_heatmaps, plotting.plot_heatmaps),
    FigureSpec(
        "orthogonality", "Uniform-policy orthogonality",
        "The largest difference between the classic and band-limited fixed points "
        "against the policy's high-band content, for mixtures of the uniform policy "
        "with a sharp one, on- and off-policy.",
        make_orthogonality, plotting.plot_orthogonality),
    FigureSpec(
        "filter_response", "Sinc filter response",
        "The gain of the paper's sinc filter (K = 2, 3, 4) on the DFT modes, raw and "
        "normalised, against the ideal low-pass and the Gaussian policy kernel.",
        make_filter_response, plotting.plot_filter_response),
    FigureSpec(
        "appendix_b", "Appendix B: Gaussian-policy smoothing vs low-pass",
        "A multipeak critic along the action axis, its expectation under a Gaussian "
        "policy as a function of the mean, and its ideal low-pass at pi/(2 sigma), "
        "with their spectra.",
        make_appendix_b, plotting.plot_appendix_b),
    FigureSpec(
        "error_entropy", "Fixed-point error against entropy",
        "The relative N-norm error of every target's fixed point against the exact soft "
        "Q, with the N-projection as reference, against the policy entropy.",
        make_error_entropy, plotting.plot_error_entropy),
    FigureSpec(
        "learning_dynamics", "Mean-path TD per band",
        "Low- and high-band coefficient errors of expected TD(0) over iterations at a "
        "common step size, for every target.",
        make_learning_dynamics, plotting.plot_learning_dynamics),
    FigureSpec(
        "noise_gain", "Noise gain against correlation length",
        "The gain from correlated reward noise to the fixed point, per band, against "
        "the noise's correlation length along the action axis, for every target.",
        make_noise_gain, plotting.plot_noise_gain),
    FigureSpec(
        "policy_iteration", "Soft policy iteration returns",
        "The relative gap between the soft optimum and the true soft return of the "
        "policy soft policy iteration ends with, for each evaluator, against the "
        "temperature, without and with an exploration floor (failed runs marked).",
        make_policy_iteration, plotting.plot_policy_iteration),
    FigureSpec(
        "deep_crosscheck", "Deep SAC cross-check",
        "Deep SAC critics along training against the fixed point of their own target "
        "under the replay buffer (the linear theory's prediction) and the exact soft Q.",
        make_deep_crosscheck, plotting.plot_deep_crosscheck),
    FigureSpec(
        "coupling_dimension", "Coupling norm against entropy for d = 1, 2, 3 action axes",
        "The spectral norm of Gamma^LH against the mean normalised policy entropy on "
        "action grids of 64, 8 x 8 and 4 x 4 x 4 actions with the same box basis per "
        "axis, classic and band-limited targets, on-policy and under a replay density, "
        "median and 10-90 % band over random Garnet MDPs.",
        make_coupling_dimension, plotting.plot_coupling_dimension),
    FigureSpec(
        "filter_2d", "2-D sinc filters against the ideal box low-pass",
        "The gains of the separable sinc filter (the deep runner's, a mean over axes), "
        "the tensor-product sinc filter and the ideal box low-pass over the 2-D DFT "
        "frequency plane and along its axis and diagonal.",
        make_filter_2d, plotting.plot_filter_2d),
]

#: Every figure by name, in the order they are rendered.
FIGURES: dict[str, FigureSpec] = {spec.name: spec for spec in _SPECS}


# ------------------------------------------------------------------------ driver
@contextlib.contextmanager
def blas_threads(n: int = 1) -> Iterator[None]:
    """Limit the BLAS thread pools to ``n`` threads inside the block (then restore).

    The figures solve thousands of small dense problems (``100 x 100`` SVDs and
    solves), which multi-threaded OpenBLAS runs far slower than a single thread, by
    two orders of magnitude when the cores are shared with other work.
    """
    with threadpool_limits(limits=int(n), user_api="blas"):
        yield


def _figure_rng(seed: int, name: str) -> np.random.Generator:
    # Each figure's randomness depends on the seed and its name only, so rendering a
    # subset (--only) gives the same files as rendering everything.
    return np.random.default_rng([int(seed), zlib.crc32(name.encode())])


def _select(only: str | Iterable[str] | None) -> list[str]:
    if only is None:
        return list(FIGURES)
    names = [s.strip() for s in only.split(",")] if isinstance(only, str) else list(only)
    names = [n for n in names if n]
    unknown = [n for n in names if n not in FIGURES]
    if unknown:
        raise ValidationError(f"unknown figure(s) {', '.join(map(repr, unknown))}; choose from "
                         f"{', '.join(FIGURES)}")
    if not names:
        raise ValidationError("only must name at least one figure")
    return list(dict.fromkeys(names))


def render_figures(out_dir, only: str | Iterable[str] | None = None, small: bool = False,
                   seed: int = 0, progress: bool = True) -> list[Path]:
    """Compute, plot and write figures: ``<name>.png`` (dpi 120) and ``<name>.csv`` each.

    The CSV holds the figure's DataFrame with 10 significant digits.

    Every figure is regenerated from scratch (existing files are overwritten).

    Parameters
    ----------
    out_dir : path
        Created if missing.
    only : str or iterable of str, optional
        Figure names (a comma-separated string or a sequence); default all of
        :data:`FIGURES`, in registry order.
    small : bool
        The ``"small"`` sizes of :data:`SIZES` (all figures in a couple of minutes).
    seed : int
        Seeds every figure's randomness (per figure, independent of ``only``).
    progress : bool
        Print one line per figure with its time to stderr.

    Returns
    -------
    list of pathlib.Path
        The files written, ``[png, csv]`` per figure in order.

    Raises
    ------
    ValueError
        If ``only`` names an unknown figure.
    """
    names = _select(only)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    start = time.perf_counter()
    with blas_threads(1):
        for i, name in enumerate(names, 1):
            spec = FIGURES[name]
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", IllConditionedWarning)
                warnings.simplefilter("ignore", RuntimeWarning)
                df = spec.data(small, _figure_rng(seed, name))
            fig = spec.plot(df)
            png, csv = out / f"{name}.png", out / f"{name}.csv"
            settings = dict(figure=name, small=bool(small), seed=int(seed),
                            **_size(name, small))
            record = json.dumps(provenance(settings), sort_keys=True)
            fig.savefig(png, dpi=120, metadata={"Software": f"fourier_sac {__version__}",
                                                "Description": record})
            write_csv(df, csv, settings, float_format="%.10g")
            paths += [png, csv]
            if progress:
                print(f"[{i}/{len(names)}] {name}: {time.perf_counter() - t0:.1f} s -> {png}",
                      file=sys.stderr, flush=True)
    if progress:
        print(f"{len(names)} figure(s) in {time.perf_counter() - start:.1f} s",
              file=sys.stderr, flush=True)
    return paths


#: Axes shown for a claim that holds (or fails) everywhere, in order of preference.
_ATLAS_DEFAULT_AXES = ("mdp", "density", "temperature", "discount", "transitions", "basis",
                       "action_dims", "reward", "cutoff")


def _atlas_axes(atlas: pd.DataFrame, claim: str, verdicts: pd.DataFrame) -> list[str]:
    """The figure's axes: the one that matters most, then the one that fills the most of a
    plane with it (a crossed plane of the grid rather than two slices)."""
    from .atlas import _axis_values

    rows = atlas[(atlas.claim == claim) & (atlas.n_decided > 0)]
    row = verdicts[verdicts.claim == claim]
    ranked = [a for a in (row["axes"].iloc[0].split(", ") if len(row) and row["axes"].iloc[0]
                          else []) if a]
    candidates = [a for a in _ATLAS_DEFAULT_AXES if rows[a].notna().all()
                  and len(_axis_values(rows, a)) > 1]
    if not candidates:
        return []
    first = ranked[0] if ranked else candidates[0]
    others = [a for a in ranked[1:] + candidates if a != first]
    if not others:
        return [first]
    filled = {a: len(rows[[first, a]].drop_duplicates()) for a in dict.fromkeys(others)}
    second = max(filled, key=lambda a: (filled[a], -others.index(a)))
    return [first, second]


def atlas_family_data(atlas: pd.DataFrame, family: str,
                      verdicts: pd.DataFrame | None = None) -> pd.DataFrame:
    """The data of figure ``atlas_<family>``: per claim of the family, the mean fraction of
    holding seeds over the two axes that matter most (:func:`~fourier_sac.atlas.atlas_plane`).

    Parameters
    ----------
    atlas : pandas.DataFrame
        A :func:`~fourier_sac.atlas.claims_atlas` table.
    family : str
        A claim family (``AtlasClaim.family``).
    verdicts : pandas.DataFrame, optional
        :func:`~fourier_sac.atlas.atlas_verdicts` of ``atlas`` (computed if omitted).

    Returns
    -------
    pandas.DataFrame
        ``claim``, ``x_axis``, ``x``, ``y_axis``, ``y``, ``holds``, ``n_cells``.
    """
    from .atlas import atlas_plane, atlas_verdicts

    verdicts = atlas_verdicts(atlas) if verdicts is None else verdicts
    parts = []
    for claim in pd.unique(atlas.claim[atlas.family == family]):
        axes = _atlas_axes(atlas, claim, verdicts)
        if not axes:
            continue
        parts.append(atlas_plane(atlas, claim, *axes))
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(
        columns=["claim", "x_axis", "x", "y_axis", "y", "holds", "n_cells"])


def render_atlas(out_dir, atlas: pd.DataFrame, settings: dict) -> list[Path]:
    """Write an atlas and its figures: ``atlas.csv``, ``atlas_verdicts.csv`` and
    ``atlas_<family>.png`` / ``.csv`` for every claim family in it, each with the record of
    ``settings`` and the version.

    Returns
    -------
    list of pathlib.Path
        The files written.
    """
    from .atlas import atlas_verdicts

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    verdicts = atlas_verdicts(atlas)
    paths = [out / "atlas.csv", out / "atlas_verdicts.csv"]
    write_csv(atlas, paths[0], settings, float_format="%.10g")
    write_csv(verdicts, paths[1], settings, float_format="%.10g")
    for family in pd.unique(atlas.family):
        data = atlas_family_data(atlas, family, verdicts)
        if data.empty:
            continue
        fig = plotting.plot_atlas(data, verdicts)
        fig.suptitle(f"claims atlas: {family}", fontsize=9)
        png, csv = out / f"atlas_{family}.png", out / f"atlas_{family}.csv"
        fig_settings = dict(settings, figure=f"atlas_{family}")
        record = json.dumps(provenance(fig_settings), sort_keys=True)
        fig.savefig(png, dpi=120, metadata={"Software": f"fourier_sac {__version__}",
                                            "Description": record})
        write_csv(data, csv, fig_settings, float_format="%.10g")
        paths += [png, csv]
    return paths


def render_continuous_control(table: pd.DataFrame, png) -> Path:
    """Draw the continuous-control per-run table into ``png``, with the record of the
    table it was drawn from (its provenance, when read from a file) and the version."""
    record = dict(figure="continuous_control",
                  table=table.attrs.get("provenance", {}).get("settings", {}))
    fig = plotting.plot_continuous_control(table)
    png = Path(png)
    fig.savefig(png, dpi=120, metadata={"Software": f"fourier_sac {__version__}",
                                        "Description": json.dumps(provenance(record),
                                                                  sort_keys=True)})
    return png
