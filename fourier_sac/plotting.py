"""Plot functions of the figures: each draws one tidy DataFrame of :mod:`fourier_sac.figures`.

Every ``plot_<name>(df)`` takes only the DataFrame returned by the matching
``make_<name>`` and returns a :class:`matplotlib.figure.Figure` built without
``pyplot``, so nothing leaks into matplotlib's global state and no GUI backend is
needed (``fig.savefig`` renders with Agg). Figures are sized for a README
(6.4 x 4.0 in at 120 dpi, the heatmaps a little taller).

The plots of sweeps over entropy (:func:`plot_coupling_entropy`,
:func:`plot_attenuation`, :func:`plot_error_entropy`) also take the raw output of
:func:`~fourier_sac.analysis.sweeps.coupling_sweep` (one row per point, seed and target)
and aggregate it themselves with :func:`sweep_quantiles` (median and 10-90 % band over
the seeds), so a sweep of one's own is plotted in one call::

    df = fs.coupling_sweep(make_mdp, basis, temperatures=temps, seeds=range(20),
                           density=["on-policy", "replay"])
    plotting.plot_coupling_entropy(df).savefig("coupling.png")
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import FixedLocator, FuncFormatter, MaxNLocator, NullLocator

from ._lazy import pandas as pd
from .analysis.sweeps import METRIC_COLUMNS, aggregate_quantiles

__all__ = [
    "FIGSIZE",
    "plot_atlas",
    "plot_continuous_control",
    "TARGET_STYLE",
    "plot_coupling_entropy",
    "plot_attenuation",
    "plot_heatmaps",
    "plot_orthogonality",
    "plot_filter_response",
    "plot_appendix_b",
    "plot_error_entropy",
    "plot_learning_dynamics",
    "plot_noise_gain",
    "plot_policy_iteration",
    "plot_deep_crosscheck",
    "plot_coupling_dimension",
    "plot_filter_2d",
    "sweep_quantiles",
    "SWEEP_QUANTILES",
]

#: Default figure size in inches (README size).
FIGSIZE = (6.4, 4.0)

#: Colour and line style per target / evaluator, shared by every figure.
TARGET_STYLE = {
    "exact": dict(color="black", ls="-"),
    "classic": dict(color="C0", ls="-"),
    "bandlimited": dict(color="C1", ls="-"),
    "lowres": dict(color="C3", ls="-."),
    "best": dict(color="black", ls="--"),
}

_LABELS = {
    "classic": "classic",
    "bandlimited": "band-limited",
    "lowres": "low-resolution",
    "best": r"$N$-projection of $Q^\pi$ (best)",
    "exact": "exact",
    "on-policy": "on-policy",
    "replay": "replay",
    "off-policy": "off-policy",
}

_DENSITY_TITLE = {"on-policy": r"on-policy $N$", "replay": r"replay-buffer $N$"}

_ENTROPY_LABEL = r"mean normalised entropy $H(\pi)/\log A$"


def _style(target: str) -> dict:
    if target in TARGET_STYLE:
        return dict(TARGET_STYLE[target])
    return dict(color="C2", ls="--")  # filters (e.g. "sinc K=3")


def _label(name: str) -> str:
    return _LABELS.get(name, name)


def _figure(nrows: int = 1, ncols: int = 1, figsize=FIGSIZE, **kw):
    fig = Figure(figsize=figsize, layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def _band(ax, x, lo, mid, hi, style: dict, label: str, alpha: float = 0.18):
    x, lo, mid, hi = (np.asarray(v, float) for v in (x, lo, mid, hi))
    order = np.argsort(x)
    x, lo, mid, hi = x[order], lo[order], mid[order], hi[order]
    ok = np.isfinite(x) & np.isfinite(mid)
    ax.plot(x[ok], mid[ok], color=style["color"], ls=style.get("ls", "-"), lw=1.6,
            marker=style.get("marker", "o"), ms=3, label=label)
    okb = ok & np.isfinite(lo) & np.isfinite(hi)
    ax.fill_between(x[okb], lo[okb], hi[okb], color=style["color"], alpha=alpha, lw=0)


def _quantile_note(df: pd.DataFrame) -> str:
    n = int(df["n_mdps"].max()) if "n_mdps" in df else 0
    return f"median and 10-90 % band over {n} Garnet MDPs"


def _valid(g: pd.DataFrame) -> pd.DataFrame:
    """Rows whose quantiles rest on at least half of the MDPs (the others were singular)."""
    if "n_valid" in g and "n_mdps" in g:
        return g[g.n_valid >= 0.5 * g.n_mdps]
    return g


_ORDER = ["exact", "classic", "bandlimited"]


def _ordered(names) -> list:
    """Targets in a fixed order: exact, classic, band-limited, filters, low-res, best."""
    names = list(dict.fromkeys(names))
    tail = [n for n in ("lowres", "best") if n in names]
    head = [n for n in _ORDER if n in names]
    return head + [n for n in names if n not in head and n not in tail] + tail


#: Quantiles drawn from a raw sweep: the band and the median line (as the figures' tables).
SWEEP_QUANTILES = (0.1, 0.5, 0.9)


def sweep_quantiles(df: pd.DataFrame, by, columns,
                    quantiles=SWEEP_QUANTILES) -> pd.DataFrame:
    """Quantiles over the rows of each group, wide: ``<column>_q10``, ``_q50``, ``_q90``.

    Also ``n_mdps`` (rows in the group, e.g. seeds) and ``n_valid`` (rows where the last of
    ``columns`` is defined, i.e. not singular; the quantiles skip NaN). The tables the
    figures plot have this form; :func:`plot_coupling_entropy` and the other sweep plots
    build it from a raw :func:`~fourier_sac.analysis.sweeps.coupling_sweep` table.

    Examples
    --------
    >>> df = pd.DataFrame(dict(value=[1, 1, 1], error=[1.0, 2.0, 4.0]))
    >>> sweep_quantiles(df, ["value"], ["error"], quantiles=[0.5])
       value  error_q50  n_mdps  n_valid
    0      1        2.0       3        3
    """
    by, columns = list(by), list(columns)
    q = aggregate_quantiles(df, by=by, columns=columns, quantiles=list(quantiles))
    wide = q.pivot_table(index=by, columns="quantile", values=columns, dropna=False)
    wide.columns = [f"{c}_q{round(100 * p):02d}" for c, p in wide.columns]
    grouped = df.groupby(by)
    counts = grouped.size().rename("n_mdps")
    valid = grouped[columns[-1]].count().rename("n_valid")
    return wide.join(counts).join(valid).reset_index()


def _is_raw_sweep(df: pd.DataFrame) -> bool:
    """A :func:`coupling_sweep` table (one row per point and target), not yet aggregated."""
    return "parameter" in df and not any(str(c).endswith("_q50") for c in df.columns)


def _point_keys(df: pd.DataFrame) -> list:
    """The columns naming a sweep point (everything but the target and the metrics)."""
    return [c for c in df.columns if c not in METRIC_COLUMNS and c != "target"]


def _densities(df: pd.DataFrame) -> list:
    """On-policy and replay first (the figures' panels), then any other density."""
    present = list(dict.fromkeys(df.density))
    return [d for d in ("on-policy", "replay") if d in present] + [
        d for d in present if d not in ("on-policy", "replay")]


def _entropy_axis(ax) -> None:
    """Logit scale: spreads the near-uniform policies (entropy close to 1) apart."""
    ax.set_xscale("logit")
    ax.set_xlabel(_ENTROPY_LABEL)
    ax.xaxis.set_major_locator(FixedLocator([0.01, 0.1, 0.5, 0.9, 0.99, 0.999, 0.9999,
                                             0.99999]))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.xaxis.set_minor_locator(NullLocator())
    ax.tick_params(axis="x", labelsize=8)


# ------------------------------------------------------------------ 1. coupling
def plot_coupling_entropy(df: pd.DataFrame) -> Figure:
    """``|Gamma^LH|_2`` against entropy: one panel per density, one band per target.

    Parameters
    ----------
    df : pandas.DataFrame
        :func:`fourier_sac.figures.make_coupling_entropy`'s table, or a raw
        :func:`~fourier_sac.analysis.sweeps.coupling_sweep` table (aggregated here over
        the seeds of each grid value, density and target).

    Returns
    -------
    matplotlib.figure.Figure
    """
    if _is_raw_sweep(df):
        df = sweep_quantiles(df, ["value", "density", "target"], ["entropy", "coupling_norm"])
    densities = _densities(df)
    fig, axes = _figure(1, len(densities), sharey=True)
    for ax, dens in zip(axes[0], densities, strict=True):
        sub = _valid(df[df.density == dens])
        for target in _ordered(sub.target):
            g = sub[sub.target == target]
            _band(ax, g.entropy_q50, g.coupling_norm_q10, g.coupling_norm_q50,
                  g.coupling_norm_q90, _style(target), _label(target))
        ax.set_yscale("log")
        ax.set_title(_DENSITY_TITLE.get(dens, dens))
        _entropy_axis(ax)
        ax.grid(True, which="major", alpha=0.3)
    axes[0, 0].set_ylabel(r"coupling $\|\Gamma^{LH}\|_2$")
    axes[0, 0].legend(title="target", loc="upper right")
    fig.suptitle(r"Low/high coupling $\Gamma^{LH}$ vs policy entropy (" + _quantile_note(df)
                 + ")", fontsize=9.5)
    return fig


# ---------------------------------------------------------------- 2. attenuation
def plot_attenuation(df: pd.DataFrame) -> Figure:
    """``|V_LH|_F`` and ``|Delta_LH|_F`` (left) and their ratio (right) against entropy.

    Parameters
    ----------
    df : pandas.DataFrame
        :func:`fourier_sac.figures.make_attenuation`'s table, or a raw
        :func:`~fourier_sac.analysis.sweeps.coupling_sweep` table (the norms do not depend
        on the target: the classic rows, or the first target's, are aggregated over the
        seeds of each grid value and density).

    Returns
    -------
    matplotlib.figure.Figure
    """
    if _is_raw_sweep(df):
        first = "classic" if "classic" in set(df.target) else df.target.iloc[0]
        raw = df[df.target == first].assign(ratio=lambda d: d.v_lh_norm / d.delta_lh_norm)
        by = ["value", "density"]
        df = sweep_quantiles(raw, by, ["entropy", "v_lh_norm", "delta_lh_norm", "u_lh_norm",
                                       "ratio"])
        ok = raw[np.isfinite(raw.ratio)]
        holds = ok.assign(h=ok.v_lh_norm < ok.delta_lh_norm).groupby(by).h.mean()
        df = df.merge(holds.rename("frac_holds").reset_index(), on=by, how="left")
    fig, axes = _figure(1, 2)
    ax, axr = axes[0]
    ls = {"on-policy": "-", "replay": "--"}
    mk = {"on-policy": "o", "replay": "s"}
    df = _valid(df)
    on = df[df.density == "on-policy"] if "on-policy" in set(df.density) else df
    for col, color, sym in (("v_lh_norm", "C0", r"$\|V_{LH}\|_F$"),
                            ("delta_lh_norm", "C1", r"$\|\Delta_{LH}\|_F$"),
                            ("u_lh_norm", "C7", r"$\|U_{LH}\|_F$")):
        _band(ax, on.entropy_q50, on[f"{col}_q10"], on[f"{col}_q50"], on[f"{col}_q90"],
              dict(color=color, ls="-" if col != "delta_lh_norm" else "--"), sym, alpha=0.15)
    for dens, g in df.groupby("density", sort=False):
        _band(axr, g.entropy_q50, g.ratio_q10, g.ratio_q50, g.ratio_q90,
              dict(color="C2" if dens == "on-policy" else "C4", ls=ls.get(dens, ":"),
                   marker=mk.get(dens, "^")), _label(dens))
    ax.set_yscale("log")
    ax.set_ylabel("Frobenius norm")
    ax.set_title(f"block norms ({_label(str(on.density.iloc[0]))})" if len(on) else
                 "block norms", fontsize=10)
    ax.legend(fontsize=8, loc="lower left")
    axr.axhline(1.0, color="black", lw=0.8, ls=":")
    axr.set_ylabel(r"$\|V_{LH}\|_F \,/\, \|\Delta_{LH}\|_F$ (< 1: inequality holds)")
    holds = df.frac_holds.min() if len(df) else np.nan
    axr.set_title("ratio", fontsize=10)
    axr.text(0.97, 0.97, f"holds for {holds:.0%} or more\nof the MDPs at every T",
             transform=axr.transAxes, ha="right", va="top", fontsize=8)
    axr.legend(title="density", fontsize=8, loc="lower left")
    for a in (ax, axr):
        _entropy_axis(a)
        a.grid(True, alpha=0.3)
    fig.suptitle(r"Attenuation inequality $\|V_{LH}\| < \|\Delta_{LH}\|$ ("
                 + _quantile_note(df) + ")", fontsize=9.5)
    return fig


# ------------------------------------------------------------------- 3. heatmaps
def plot_heatmaps(df: pd.DataFrame) -> Figure:
    """``|V|``, ``|Delta|`` and ``|Gamma^LH|`` (columns) at each temperature (rows), log colour.

    Parameters
    ----------
    df : pandas.DataFrame
        :func:`fourier_sac.figures.make_heatmaps`'s long table.

    Returns
    -------
    matplotlib.figure.Figure
    """
    temps = sorted(df.temperature.unique())
    mats = list(dict.fromkeys(df.matrix))
    titles = {"V": r"$|V|$", "Delta": r"$|\Delta|$",
              "Gamma_LH classic": r"$|\Gamma^{LH}|$ classic",
              "Gamma_LH bandlimited": r"$|\Gamma^{LH}|$ band-lim."}
    fig, axes = _figure(len(temps), len(mats), figsize=(6.4, 1.6 * len(temps) + 1.0))
    # one colour scale for V and Delta, one for the couplings
    groups = {m: ("gamma" if m.startswith("Gamma") else "blocks") for m in mats}
    vmax = {k: float(np.abs(df[df.matrix.map(groups) == k].value).max()) or 1.0
            for k in set(groups.values())}
    ims = {}
    for j, name in enumerate(mats):
        sub = df[df.matrix == name]
        top = vmax[groups[name]]
        norm = LogNorm(vmin=top * 1e-6, vmax=top)
        for i, T in enumerate(temps):
            ax = axes[i, j]
            g = sub[sub.temperature == T]
            shape = (int(g.row.max()) + 1, int(g.col.max()) + 1)
            mat = np.zeros(shape)
            mat[g.row.to_numpy(), g.col.to_numpy()] = np.abs(g.value.to_numpy())
            ims[groups[name]] = ax.imshow(np.maximum(mat, top * 1e-6), norm=norm, cmap="magma",
                                          interpolation="nearest", aspect="auto")
            if not name.startswith("Gamma"):
                cut = int(g.n_low_rows.iloc[0]) - 0.5
                ax.axhline(cut, color="cyan", lw=0.7)
                ax.axvline(cut, color="cyan", lw=0.7)
            ax.tick_params(labelsize=6.5)
            ax.xaxis.set_major_locator(MaxNLocator(3, integer=True))
            ax.yaxis.set_major_locator(MaxNLocator(3, integer=True))
            if i == 0:
                ax.set_title(titles.get(name, name), fontsize=9)
            if i == len(temps) - 1:
                ax.set_xlabel("column", fontsize=8)
            if j == 0:
                ent = float(g.entropy.iloc[0])
                ax.set_ylabel(f"T = {T:g}, " + r"$\bar H$" + f" = {ent:.2f}\nrow", fontsize=8)
    for key, label in (("blocks", r"$|V|$, $|\Delta|$"), ("gamma", r"$|\Gamma^{LH}|$")):
        cols = [j for j, m in enumerate(mats) if groups[m] == key]
        cb = fig.colorbar(ims[key], ax=axes[:, cols], location="bottom", shrink=0.9,
                          aspect=22)
        cb.ax.tick_params(labelsize=7)
        cb.set_label(label + " (log scale)", fontsize=8)
    fig.suptitle("On-policy blocks of one Garnet MDP (band-major; cyan: low | high split)",
                 fontsize=9.5)
    return fig


# -------------------------------------------------------------- 4. orthogonality
def plot_orthogonality(df: pd.DataFrame) -> Figure:
    """``max |q_c - q_b|`` against high-band content, log-log, zeros drawn at a floor.

    Parameters
    ----------
    df : pandas.DataFrame
        :func:`fourier_sac.figures.make_orthogonality`'s table.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = _figure()
    ax = axes[0, 0]
    yfloor = float(df.floor.iloc[0])
    pos = df.high_content[df.mix > 0]
    xfloor = 10.0 ** (np.floor(np.log10(pos.min())) - 1) if len(pos) else 1e-8
    colors = {"on-policy": "C0", "off-policy": "C1"}
    styles = {"on-policy": dict(ls="-", marker="o", ms=3.5),
              "off-policy": dict(ls="--", marker="s", ms=4.5, mfc="none")}
    for (dens, seed), g in df.groupby(["density", "seed"], sort=False):
        g = g[np.isfinite(g.max_diff)].sort_values("mix")
        x = np.where(g.mix > 0, g.high_content, xfloor)
        y = np.maximum(g.max_diff, yfloor)
        first = seed == df[df.density == dens].seed.iloc[0]
        pos = (g.mix > 0).to_numpy()
        ax.plot(x[pos], y[pos], color=colors.get(dens, "C2"), lw=1.1, alpha=0.85,
                label=f"{_label(dens)} density" if first else None,
                **styles.get(dens, dict(marker="^")))
        ax.plot(x[~pos], y[~pos], ls="none", marker="*", ms=11, mec="black", mew=0.6,
                color=colors.get(dens, "C2"))
    ax.set_xscale("log")
    ax.set_yscale("log")
    eps = np.finfo(float).eps * float(np.nanmax(df.q_scale))
    ax.axhline(eps, color="grey", lw=0.8, ls=":")
    ax.text(0.98, eps * 2.0, r"rounding level $\epsilon\,\max|q|$", fontsize=7.5,
            color="grey", ha="right", transform=ax.get_yaxis_transform())
    ax.axvline(xfloor, color="grey", lw=0.6, ls="--")
    handles, labels = ax.get_legend_handles_labels()
    handles.append(Line2D([], [], ls="none", marker="*", ms=10, color="white", mec="black"))
    labels.append(f"uniform policy (content 0, drawn at {xfloor:.0e})")
    ax.legend(handles, labels, loc="upper left", fontsize=8)
    ax.set_xlabel(r"high-band content of the policy $\|\pi\,\phi^H\|_F$")
    ax.set_ylabel(r"$\max_{s,a} |q_{classic} - q_{band\text{-}limited}|$")
    ax.set_title("Classic vs band-limited fixed point, policies mixing uniform and sharp\n"
                 f"({df.seed.nunique()} Garnet MDPs, T = {float(df.temperature.iloc[0]):g})",
                 fontsize=9.5)
    ax.grid(True, which="major", alpha=0.3)
    return fig


# ------------------------------------------------------------ 5. filter response
def plot_filter_response(df: pd.DataFrame) -> Figure:
    """Sinc-filter gains (raw left, normalised right) with the ideal and Gaussian references.

    Parameters
    ----------
    df : pandas.DataFrame
        :func:`fourier_sac.figures.make_filter_response`'s table.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = _figure(1, 2, sharex=True)
    w_cut = float(df.w_cutoff.iloc[0])
    std = float(df["std"].iloc[0])
    names = list(dict.fromkeys(df["filter"]))
    sinc = [n for n in names if n.startswith("sinc")]
    colors = {n: f"C{i}" for i, n in enumerate(sinc)}
    colors.update({"gaussian kernel": "black", "ideal low-pass": "grey"})
    styles = {"gaussian kernel": "--", "ideal low-pass": "-"}
    for ax, normalized in zip(axes[0], (False, True), strict=True):
        sub = df[df.normalized == normalized]
        for name in names:
            g = sub[sub["filter"] == name]
            cf, gr = g[g.source == "closed form"], g[g.source == "grid"]
            kw = dict(color=colors[name], ls=styles.get(name, "-"))
            if name == "ideal low-pass":
                ax.plot(cf.omega / np.pi, cf.gain, lw=3.0, alpha=0.45, color=colors[name],
                        zorder=1)
            else:
                ax.plot(cf.omega / np.pi, cf.gain, lw=1.4, **kw)
            ax.plot(gr.omega / np.pi, gr.gain, ls="none", marker="o", ms=3.5,
                    mfc="none" if name.startswith("sinc") else colors[name],
                    mec=colors[name])
        ax.axvline(w_cut / np.pi, color="C3", lw=0.9)
        ax.axhline(0.0, color="black", lw=0.5)
        ax.set_xlabel(r"angular frequency $\omega/\pi$ (= DFT mode $k$)")
        ax.set_title("raw weights $w_k = $ sinc$(k/K)$" if not normalized else
                     r"normalised, unit DC gain ($\Sigma\, w_k = 1$)", fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.text(w_cut / np.pi * 1.05, 0.93, r"$\omega_c = \pi/(2\sigma)$",
                transform=ax.get_xaxis_transform(), color="C3", fontsize=8)
    axes[0, 0].set_ylabel(r"gain $h(\omega)$")
    handles = [Line2D([], [], color=colors[n], ls=styles.get(n, "-"), label=n,
                      **(dict(lw=3.0, alpha=0.45) if n == "ideal low-pass" else {}))
               for n in names]
    handles.append(Line2D([], [], ls="none", marker="o", mfc="none", mec="black",
                          label="grid filter on basis mode"))
    fig.legend(handles=handles, loc="outside lower center", ncols=3, fontsize=8)
    fig.suptitle(rf"Sinc filter vs ideal low-pass and Gaussian policy kernel ($\sigma$ = {std:g},"
                 f" A = {int(df.n_actions.iloc[0])}; lines: closed form)", fontsize=9.5)
    return fig


# ----------------------------------------------------------------- 6. appendix B
def plot_appendix_b(df: pd.DataFrame) -> Figure:
    """A critic, its Gaussian-policy smoothing and its ideal low-pass (left); spectra (right).

    Parameters
    ----------
    df : pandas.DataFrame
        :func:`fourier_sac.figures.make_appendix_b`'s table.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = _figure(1, 2, width_ratios=[1.5, 1])
    ax, axs = axes[0]
    std, cut = float(df["std"].iloc[0]), int(df.cutoff.iloc[0])
    styles = {"Q": dict(color="black", lw=1.0),
              "Gaussian policy": dict(color="C0", lw=1.8),
              "ideal low-pass": dict(color="C1", lw=1.8, ls="--")}
    labels = {"Q": r"$Q(a)$",
              "Gaussian policy": r"$E_{a\sim N(\mu,\sigma)}\,Q(a)$ vs $\mu$",
              "ideal low-pass": r"low-pass at $\omega_c = \pi/(2\sigma)$"}
    for name, g in df[df.panel == "action"].groupby("curve", sort=False):
        ax.plot(g.x, g.value, label=labels.get(name, name), **styles.get(name, {}))
    ax.set_xlabel(r"action $a$ / policy mean $\mu$")
    ax.set_ylabel("critic value")
    ax.grid(True, alpha=0.3)
    ax.set_title(rf"critic along the action axis ($\sigma$ = {std:g})", fontsize=10)
    for name, g in df[df.panel == "spectrum"].groupby("curve", sort=False):
        st = styles.get(name, {})
        axs.plot(g.x, np.maximum(g.value, 1e-12), marker="o", ms=2.5, color=st.get("color"),
                 ls=st.get("ls", "-"), lw=1.2, label=labels.get(name, name))
    axs.axvline(cut + 0.5, color="C3", lw=0.9)
    axs.text(cut + 1, 0.95, f"cutoff k = {cut}", transform=axs.get_xaxis_transform(),
             color="C3", fontsize=8)
    axs.set_yscale("log")
    axs.set_ylim(bottom=1e-8)
    spec = df[(df.panel == "spectrum") & (df.curve == "Q")]
    live = spec.x[spec.value > 1e-8]
    if len(live):
        axs.set_xlim(-1, float(live.max()) + 3)
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncols=3,
               fontsize=8)
    axs.set_xlabel(r"DFT frequency $k$ ($\omega = \pi k$)")
    axs.set_ylabel("amplitude at frequency $k$")
    axs.set_title("spectrum", fontsize=10)
    axs.grid(True, alpha=0.3)
    fig.suptitle("Appendix B: a Gaussian policy smooths the critic, it does not band-limit it",
                 fontsize=9.5)
    return fig


# ----------------------------------------------------------- 7. error vs entropy
def plot_error_entropy(df: pd.DataFrame) -> Figure:
    """Fixed-point error of every target against entropy, one panel per density.

    Parameters
    ----------
    df : pandas.DataFrame
        :func:`fourier_sac.figures.make_error_entropy`'s table, or a raw
        :func:`~fourier_sac.analysis.sweeps.coupling_sweep` table (aggregated here over
        the seeds of each grid value, density and target; its ``best_error`` becomes the
        ``best`` line).

    Returns
    -------
    matplotlib.figure.Figure
    """
    if _is_raw_sweep(df):
        keys = _point_keys(df)
        best = (df.groupby(keys, dropna=False, sort=False)[["best_error", "entropy"]].first()
                .reset_index().rename(columns={"best_error": "error"}).assign(target="best"))
        df = sweep_quantiles(pd.concat([df, best], ignore_index=True),
                             ["value", "density", "target"], ["entropy", "error"])
    densities = _densities(df)
    fig, axes = _figure(1, len(densities), sharey=True)
    for ax, dens in zip(axes[0], densities, strict=True):
        sub = _valid(df[df.density == dens])
        for target in _ordered(sub.target):
            g = sub[sub.target == target]
            st = _style(target)
            if target == "best":
                g = g.sort_values("entropy_q50")
                ax.plot(g.entropy_q50, g.error_q50, color="black", ls="--", lw=1.4,
                        label=_label(target), zorder=5)
                continue
            _band(ax, g.entropy_q50, g.error_q10, g.error_q50, g.error_q90, st, _label(target),
                  alpha=0.12)
        ax.set_yscale("log")
        _entropy_axis(ax)
        ax.set_title(_DENSITY_TITLE.get(dens, dens))
        ax.grid(True, alpha=0.3)
    axes[0, 0].set_ylabel(r"relative error $\|q - Q^\pi\|_N / \|Q^\pi\|_N$")
    axes[0, 0].legend(fontsize=7.5, loc="lower left")
    fig.suptitle("Fixed-point error vs policy entropy (" + _quantile_note(df) + ")",
                 fontsize=9.5)
    return fig


# ---------------------------------------------------------- 8. learning dynamics
def plot_learning_dynamics(df: pd.DataFrame) -> Figure:
    """Relative low- and high-band errors of mean-path TD over iterations, per target.

    Parameters
    ----------
    df : pandas.DataFrame
        :func:`fourier_sac.figures.make_learning_dynamics`'s table.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = _figure(1, 2, sharey=True)
    for ax, band, sym in ((axes[0, 0], "low", "L"), (axes[0, 1], "high", "H")):
        for target, g in df.groupby("target", sort=False):
            rel = g[f"error_{band}"] / g[f"error_{band}0"].replace(0.0, np.nan)
            if not np.isfinite(rel).any():
                continue
            st = _style(target)
            div = bool(g.diverged.any())
            ax.plot(g.iteration, np.maximum(rel, 1e-16), color=st["color"], ls=st["ls"],
                    lw=1.5, label=_label(target) + (" (diverged)" if div else ""))
            if div:
                ax.plot(g.iteration.iloc[-1], max(rel.iloc[-1], 1e-16), "x",
                        color=st["color"], ms=8)
        ax.set_yscale("log")
        ax.set_xlabel("iteration $t$")
        ax.set_title(f"{band} band", fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.set_ylabel(rf"$\|\omega^{sym}_t - \omega^{sym}_*\|_F \,/\, \|\omega^{sym}_*\|_F$")
    axes[0, 0].legend(fontsize=8, loc="lower left")
    T, ent = float(df.temperature.iloc[0]), float(df.entropy.iloc[0])
    eta = float(df.step_size.iloc[0])
    fig.suptitle(f"Mean-path TD(0) at a common step size (T = {T:g}, "
                 + r"$\bar H$" + f" = {ent:.2f}, " + r"$\eta$" + f" = {eta:.3g}, on-policy)",
                 fontsize=9.5)
    return fig


# ------------------------------------------------------------------ 9. noise gain
def plot_noise_gain(df: pd.DataFrame) -> Figure:
    """Noise gains per band (left) and relative to the classic target (right) vs length.

    Parameters
    ----------
    df : pandas.DataFrame
        :func:`fourier_sac.figures.make_noise_gain`'s table.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = _figure(1, 2)
    ax, axr = axes[0]
    targets = _ordered(df.target)
    band_ls = {"gain_low": "-", "gain_high": ":"}
    for target in targets:
        g = df[df.target == target].sort_values("length")
        st = _style(target)
        for col, ls in band_ls.items():
            ax.plot(g.length, g[col], color=st["color"], ls=ls, marker="o", ms=2.5, lw=1.4)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_ylabel(r"noise gain $E\,\|\Delta\omega\|^2$ (unit noise variance)")
    ax.set_title("per band", fontsize=10)
    handles = [Line2D([], [], color=_style(t)["color"], label=_label(t)) for t in targets]
    handles += [Line2D([], [], color="black", ls="-", label=r"low band $\omega^L$"),
                Line2D([], [], color="black", ls=":", label=r"high band $\omega^H$")]
    ax.legend(handles=handles, fontsize=7.5, loc="lower left")
    base = df[df.target == "classic"].set_index("length") if "classic" in targets else None
    readouts = {"gain_low": (r"low band $\omega^L$", "-"),
                "gain_value": (r"actor's value $E_\pi q$", "--")}
    if base is not None:
        for target in targets:
            if target == "classic":
                continue
            g = df[df.target == target].set_index("length").sort_index()
            st = _style(target)
            for col, (_, ls) in readouts.items():
                if col in g:
                    axr.plot(g.index, g[col] / base.loc[g.index, col], color=st["color"], ls=ls,
                             marker="o", ms=2.5, lw=1.4)
        axr.axhline(1.0, color=_style("classic")["color"], lw=1.0)
    axr.set_xscale("log")
    axr.set_ylabel("gain relative to the classic target")
    axr.set_title("relative to classic (< 1: less noise)", fontsize=10)
    handles = [Line2D([], [], color=_style(t)["color"], label=_label(t)) for t in targets
               if t != "classic"]
    handles += [Line2D([], [], color="black", ls=ls, label=lab)
                for lab, ls in readouts.values()]
    axr.legend(handles=handles, fontsize=7.5, loc="lower right")
    for a in (ax, axr):
        a.grid(True, which="major", alpha=0.3)
    fig.supxlabel(r"correlation length $\ell$ of the reward noise along the action axis "
                  "(action units; the axis has length 2)", fontsize=9)
    T, ent = float(df.temperature.iloc[0]), float(df.entropy.iloc[0])
    fig.suptitle(f"Reward-noise gain of the fixed point (T = {T:g}, " + r"$\bar H$"
                 + f" = {ent:.2f}, on-policy)", fontsize=9.5)
    return fig


# ----------------------------------------------------------- 10. policy iteration
_STATUS_MARKER = {"cycle": "x", "singular": "s", "diverged": "D", "max_iter": "v"}


def plot_policy_iteration(df: pd.DataFrame) -> Figure:
    """Relative soft-return gap of the final policy vs temperature, one panel per floor.

    Lines are medians over the MDPs; runs that did not converge are marked by their
    status at their own gap.

    Parameters
    ----------
    df : pandas.DataFrame
        :func:`fourier_sac.figures.make_policy_iteration`'s table.

    Returns
    -------
    matplotlib.figure.Figure
    """
    floors = sorted(df["floor"].unique())
    fig, axes = _figure(1, len(floors), sharey=True)
    lowest = 1e-12
    statuses = set()
    for ax, floor in zip(axes[0], floors, strict=True):
        sub = df[df["floor"] == floor]
        for ev in _ordered(sub.evaluator):
            if ev == "exact":
                continue
            g = sub[sub.evaluator == ev]
            st = _style(ev)
            med = g.groupby("temperature").rel_gap.median()
            ax.plot(med.index, np.maximum(med.to_numpy(), lowest), color=st["color"],
                    ls=st["ls"], marker="o", ms=3, lw=1.4, label=_label(ev))
            for status, m in _STATUS_MARKER.items():
                bad = g[g.status == status]
                if len(bad):
                    statuses.add(status)
                    ax.plot(bad.temperature, np.maximum(bad.rel_gap, lowest), ls="none",
                            marker=m, ms=8, color=st["color"], mew=1.4, mfc="none")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("temperature $T$")
        ax.grid(True, alpha=0.3)
        n_bad = int((sub.status != "converged").sum())
        ax.set_title(("no exploration floor" if floor == 0 else f"exploration floor {floor:g}")
                     + f" ({n_bad} of {len(sub)} runs failed)", fontsize=9)
    axes[0, 0].set_ylabel(r"relative gap $(J^* - J^{\pi_{final}})\,/\,|J^*|$")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    for status in sorted(statuses):
        handles.append(Line2D([], [], ls="none", marker=_STATUS_MARKER[status], color="black",
                              mfc="none", ms=7))
        labels.append(f"run ended: {status}")
    fig.legend(handles, labels, loc="outside lower center", ncols=4, fontsize=7.5)
    fig.suptitle("Soft policy iteration with projected evaluation: true soft return vs "
                 f"optimum\n(median over {df.seed.nunique()} Garnet MDPs; the exact evaluator "
                 "reaches the optimum)", fontsize=9)
    return fig


# ---------------------------------------------------------- 11. deep cross-check
def plot_deep_crosscheck(df: pd.DataFrame) -> Figure:
    """Deep critics along training: distance to the predicted fixed point of their own
    target and to the exact soft Q (left), high-band energy shares (right).

    Parameters
    ----------
    df : pandas.DataFrame
        :func:`fourier_sac.figures.make_deep_crosscheck`'s table.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = _figure(1, 2)
    ax, axb = axes[0]
    variants = list(dict.fromkeys(df.variant))
    for i, variant in enumerate(variants):
        g = df[df.variant == variant].sort_values("step")
        color = f"C{i}"
        ax.plot(g.step, g.rel_error_predicted, color=color, marker="o", ms=3, lw=1.5,
                label=f"{variant}: to the predicted fixed point")
        ax.plot(g.step, g.rel_error_exact, color=color, ls="--", lw=1.1,
                label=f"{variant}: to the exact soft Q")
        ax.plot(g.step, g.predicted_vs_exact, color=color, ls=":", lw=1.0,
                label=f"{variant}: prediction to exact")
        for col, ls, name in (("high_fraction_learned", "-", "learned"),
                              ("high_fraction_predicted", ":", "predicted"),
                              ("high_fraction_exact", "--", "exact soft Q")):
            axb.plot(g.step, np.maximum(g[col], 1e-12), color=color, ls=ls,
                     marker="o" if name == "learned" else None, ms=3,
                     label=f"{variant}: {name}")
    ax.set_yscale("log")
    ax.set_xlabel("training step")
    ax.set_ylabel(r"relative $N$-norm distance on the grid")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=6.5)
    ax.set_title("learned critic vs theory", fontsize=10)
    axb.set_yscale("log")
    axb.set_xlabel("training step")
    axb.set_ylabel(f"high-band energy share (cutoff {int(df.cutoff.iloc[0])})")
    axb.grid(True, alpha=0.3)
    axb.legend(fontsize=6.5)
    axb.set_title("energy above the cutoff (1e-12: none)", fontsize=10)
    fig.suptitle(f"Deep SAC (MLP critics) on a lifted Garnet MDP, {int(df.steps.iloc[0])} "
                 "steps\nprediction: the fixed point of each agent's own target under its "
                 "replay buffer", fontsize=9)
    return fig


# ------------------------------------------------------- 12. coupling vs dimension
_TARGET_LS = {"classic": "-", "bandlimited": "--"}


def plot_coupling_dimension(df: pd.DataFrame) -> Figure:
    """``|Gamma^LH|_2`` against entropy per number of action axes, one panel per density.

    Colour: the action grid (``d`` = 1, 2, 3); line style: the target (classic solid,
    band-limited dashed); median and 10-90 % band over the MDPs.

    Parameters
    ----------
    df : pandas.DataFrame
        :func:`fourier_sac.figures.make_coupling_dimension`'s table.

    Returns
    -------
    matplotlib.figure.Figure
    """
    densities = _densities(df)
    fig, axes = _figure(1, len(densities), sharey=True)
    grids = (df[["dimension", "action_shape", "n_columns", "n_low"]].drop_duplicates()
             .sort_values("dimension"))
    colors = {g: f"C{i}" for i, g in enumerate(grids.action_shape)}
    for ax, dens in zip(axes[0], densities, strict=True):
        sub = _valid(df[df.density == dens])
        for shape in grids.action_shape:
            for target in _ordered(sub.target):
                g = sub[(sub.action_shape == shape) & (sub.target == target)]
                if not len(g):
                    continue
                style = dict(color=colors[shape], ls=_TARGET_LS.get(target, ":"),
                             marker="o" if target == "classic" else "s")
                _band(ax, g.entropy_q50, g.coupling_norm_q10, g.coupling_norm_q50,
                      g.coupling_norm_q90, style, f"{shape}, {_label(target)}", alpha=0.1)
        ax.set_yscale("log")
        ax.set_title(_DENSITY_TITLE.get(dens, dens))
        _entropy_axis(ax)
        ax.grid(True, which="major", alpha=0.3)
    axes[0, 0].set_ylabel(r"coupling $\|\Gamma^{LH}\|_2$")
    handles = [Line2D([], [], color=colors[r.action_shape], lw=2,
                      label=f"d = {r.dimension}: {r.action_shape} ({r.n_low} of "
                            f"{r.n_columns} columns low)")
               for r in grids.itertuples()]
    handles += [Line2D([], [], color="black", ls=_TARGET_LS.get(t, ":"), label=_label(t))
                for t in _ordered(df.target)]
    fig.legend(handles=handles, loc="outside lower center", ncols=3, fontsize=7.5)
    top = float(df.uniform_coupling.max())
    axes[0, -1].text(0.03, 0.03, rf"uniform policy: $\|\Gamma^{{LH}}\|_2 \leq$ {top:.0e}",
                     transform=axes[0, -1].transAxes, fontsize=7.5, va="bottom")
    fig.suptitle(r"Coupling $\Gamma^{LH}$ vs entropy on 1-, 2- and 3-axis grids of "
                 f"{int(df.n_actions.iloc[0])} actions\n(" + _quantile_note(df) + ")",
                 fontsize=9.5)
    return fig


# ---------------------------------------------------------------- 13. 2-D filter
_FILTER_2D = {"separable": ("separable sinc (mean over axes)", "C0"),
              "tensor": ("tensor-product sinc", "C1"),
              "ideal": ("ideal box low-pass", "grey")}


def plot_filter_2d(df: pd.DataFrame) -> Figure:
    """Gains of the 2-D sinc filters over the frequency plane (top) and along lines (bottom).

    Top: heat maps of the separable, tensor-product and ideal box gains on the quadrant
    ``0 <= f1, f2 <= n/2``, the box ``max(f1, f2) <= cutoff`` outlined. Bottom: the gains
    along the axis ``(f, 0)`` and the diagonal ``(f, f)``, grid filters as markers and
    closed forms as lines.

    Parameters
    ----------
    df : pandas.DataFrame
        :func:`fourier_sac.figures.make_filter_2d`'s table.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.patches import Rectangle

    fig = Figure(figsize=(6.4, 5.6), layout="constrained")
    axd = fig.subplot_mosaic([["separable", "separable", "tensor", "tensor", "ideal", "ideal"],
                              ["axis", "axis", "axis", "diag", "diag", "diag"]],
                             height_ratios=[1.0, 1.0])
    cut, n = int(df.cutoff.iloc[0]), int(df.n_actions.iloc[0])
    top = int(df.f1.max())
    im = None
    for name, (label, _) in _FILTER_2D.items():
        ax = axd[name]
        mat = np.full((top + 1, top + 1), np.nan)
        mat[df.f2.to_numpy(), df.f1.to_numpy()] = df[name].to_numpy()
        im = ax.imshow(mat, origin="lower", cmap="RdBu_r", vmin=-1, vmax=1,
                       interpolation="nearest", extent=(-0.5, top + 0.5, -0.5, top + 0.5))
        ax.add_patch(Rectangle((-0.5, -0.5), cut + 1, cut + 1, fill=False, ec="black", lw=0.9))
        leak = float(df[f"leakage_{name}"].iloc[0])
        ax.set_title(f"{label}\nleakage {leak:.1%}", fontsize=8)
        ax.set_xlabel("$f_1$", fontsize=8)
        ax.tick_params(labelsize=7)
    axd["separable"].set_ylabel("$f_2$", fontsize=8)
    cb = fig.colorbar(im, ax=[axd[k] for k in _FILTER_2D], location="right", shrink=0.9)
    cb.ax.tick_params(labelsize=7)
    cb.set_label("gain", fontsize=8)
    lines = {"axis": (df[df.f2 == 0].sort_values("f1"), r"along the axis $(f, 0)$"),
             "diag": (df[df.f1 == df.f2].sort_values("f1"), r"along the diagonal $(f, f)$")}
    for key, (g, title) in lines.items():
        ax = axd[key]
        for name, (label, color) in _FILTER_2D.items():
            ax.plot(g.f1, g[f"{name}_closed"], color=color, lw=1.3,
                    ls="-" if name != "ideal" else "--", label=label)
            ax.plot(g.f1, g[name], ls="none", marker="o", ms=3, mfc="none", mec=color)
        ax.axvline(cut + 0.5, color="C3", lw=0.9)
        ax.axhline(0.0, color="black", lw=0.5)
        ax.set_xlabel(r"DFT frequency $f$ ($\omega = \pi f$)", fontsize=8)
        ax.set_title(title, fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=7)
    axd["axis"].set_ylabel("gain", fontsize=8)
    nyq = float(df.axis_nyquist_separable.iloc[0])
    axd["axis"].annotate(f"{nyq:.2f} at ({n // 2}, 0)\n(box: 0)", xy=(n // 2, nyq),
                         xytext=(0.55, 0.72), textcoords="axes fraction", fontsize=7,
                         arrowprops=dict(arrowstyle="->", lw=0.7))
    axd["diag"].legend(fontsize=7, loc="center right")
    std, taps = float(df["std"].iloc[0]), int(df.taps.iloc[0])
    fig.suptitle(rf"2-D sinc filters on a {n} x {n} periodic grid ($\sigma$ = {std:g}, "
                 f"K = {taps}, box cutoff {cut})\nmarkers: grid filters, lines: closed forms; "
                 "leakage: output energy outside the box (white input)", fontsize=9)
    return fig


def plot_atlas(df: pd.DataFrame, verdicts: pd.DataFrame | None = None) -> Figure:
    """One heat map per claim of a family: the fraction of seeds where it holds over the two
    axes that matter most (the mean over the atlas cells with those values).

    Parameters
    ----------
    df : pandas.DataFrame
        :func:`fourier_sac.figures.atlas_family_data`'s table (``claim``, ``x_axis``, ``x``,
        ``y_axis``, ``y``, ``holds``, ``n_cells``).
    verdicts : pandas.DataFrame, optional
        :func:`fourier_sac.atlas.atlas_verdicts`; each panel's title carries its verdict.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import textwrap

    claims = list(pd.unique(df.claim))
    ncols = min(3, len(claims))
    nrows = math.ceil(len(claims) / ncols)
    fig = Figure(figsize=(3.4 * ncols, 3.3 * nrows), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    verdict = {} if verdicts is None else dict(zip(verdicts.claim, verdicts.verdict, strict=True))
    im = None
    for ax, claim in zip(axes.flat, claims, strict=False):  # spare panels hidden below
        g = df[df.claim == claim]
        xs = list(dict.fromkeys(g.x))
        ys = list(dict.fromkeys(g.y)) if g.y_axis.iloc[0] else [""]
        mat = np.full((len(ys), len(xs)), np.nan)
        for r in g.itertuples():
            mat[ys.index(r.y if r.y_axis else ""), xs.index(r.x)] = r.holds
        im = ax.imshow(mat, origin="lower", cmap="RdYlGn", vmin=0, vmax=1, aspect="auto",
                       interpolation="nearest")
        for (i, j), v in np.ndenumerate(mat):
            if np.isfinite(v):
                ax.text(j, i, f"{v:.0%}", ha="center", va="center", fontsize=6)
        ax.set_xticks(range(len(xs)), xs, rotation=35, ha="right", fontsize=7)
        ax.set_yticks(range(len(ys)), ys, fontsize=7)
        ax.set_xlabel(g.x_axis.iloc[0], fontsize=8)
        ax.set_ylabel(g.y_axis.iloc[0], fontsize=8)
        title = claim + (": " + verdict[claim] if claim in verdict else "")
        ax.set_title("\n".join(textwrap.wrap(title, 42)[:4]), fontsize=7)
    for ax in list(axes.flat)[len(claims):]:
        ax.set_visible(False)
    if im is not None:
        cb = fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.8)
        cb.set_label("fraction of seeds where the claim holds", fontsize=8)
    return fig


def plot_continuous_control(table: pd.DataFrame) -> Figure:
    """The continuous-control comparison: every run's mean and max return, plain against
    band-limited, reward noise off and on, one column per task.

    Parameters
    ----------
    table : pandas.DataFrame
        The per-run table (``continuous_control.csv``: ``env``, ``variant``, ``noise``,
        ``seed``, ``mean_return``, ``max_return``).

    Returns
    -------
    matplotlib.figure.Figure
        Dots are runs, bars the mean +- std over seeds; each panel's title gives the
        Welch t (p) of band-limited against plain at each noise setting.
    """
    from .continuous_control import control_verdicts

    verdicts = control_verdicts(table)
    envs = list(pd.unique(table.env))
    stats = ("mean_return", "max_return")
    fig = Figure(figsize=(3.3 * len(envs), 5.6), layout="constrained")
    axes = fig.subplots(2, len(envs), squeeze=False)
    style = {"plain": TARGET_STYLE["classic"]["color"],
             "bandlimited": TARGET_STYLE["bandlimited"]["color"]}
    rng = np.random.default_rng(0)          # horizontal jitter of the dots only
    for j, env in enumerate(envs):
        for i, stat in enumerate(stats):
            ax = axes[i, j]
            titles = []
            for k, noise in enumerate(("off", "on")):
                for m, variant in enumerate(("plain", "bandlimited")):
                    v = table.loc[(table.env == env) & (table.noise == noise)
                                  & (table.variant == variant), stat].to_numpy(dtype=float)
                    if not v.size:
                        continue
                    x = 3 * k + m
                    ax.scatter(x + rng.uniform(-0.15, 0.15, v.size), v, s=12,
                               color=style[variant], alpha=0.7, lw=0)
                    sd = v.std(ddof=1) if v.size > 1 else 0.0
                    ax.errorbar(x + 0.3, v.mean(), yerr=sd, fmt="_", color=style[variant],
                                ms=12, capsize=3)
                row = verdicts[(verdicts.env == env) & (verdicts.noise == noise)
                               & (verdicts.statistic == stat)]
                if len(row) and np.isfinite(row.t_stat.iloc[0]):
                    titles.append(f"noise {noise}: t {row.t_stat.iloc[0]:+.2f} "
                                  f"(p {row.p_value.iloc[0]:.2f})")
            ax.set_xticks([0.5, 3.5], ["noise off", "noise on"])
            ax.set_xlim(-0.6, 4.9)
            ax.set_ylabel(stat.replace("_", " ") + " per run")
            steps = int(table.loc[table.env == env, "steps"].min())
            head = f"{env}, {steps} steps" if i == 0 else ""
            ax.set_title("\n".join([head] * bool(head) + titles), fontsize=7)
            ax.grid(alpha=0.3, axis="y")
    handles = [Line2D([], [], color=c, marker="o", ls="", label=v) for v, c in style.items()]
    fig.legend(handles=handles, loc="outside lower center", ncols=2, fontsize=8)
    return fig
