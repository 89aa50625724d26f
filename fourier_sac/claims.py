"""The paper's claims, each decided by a number the code computes.

:func:`claims_table` evaluates every claim or hypothesis of Appendix C (and the filter
design of the main text) on fixed, seeded problems and returns one row per claim: the
claim, the verdict, the deciding number, the figure that shows it and the command that
reproduces the number. ``paper_appendix.md`` holds this table; a test regenerates it
and fails if a number drifts.

Run ``fourier-sac claims`` (or ``python -m fourier_sac.claims``) to print the table.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import scipy.linalg as sla

from .analysis.dynamics import mean_path_td
from .analysis.noise import noise_gain
from .analysis.sweeps import coupling_sweep
from .basis import FourierBasis
from .bellman import soft_value_iteration
from .densities import stationary_density
from .errors import ValidationError
from .filters import gaussian_response, sinc_filter, sinc_response, sinc_weights
from .fixed_point import block_closed_form, dense_fixed_point, projected_blocks, solve_fixed_point
from .generators import garnet
from .policies import boltzmann_policy, uniform_policy

__all__ = ["Claim", "CLAIMS", "claims_table", "claims_markdown", "update_appendix",
           "read_appendix_table"]

CMD = "fourier-sac claims"


@dataclass(frozen=True)
class Claim:
    """One claim: its id, statement, how it is decided and where it is shown."""

    id: str
    claim: str
    measure: str
    figure: str
    decide: object  # callable () -> (number, verdict)


def _garnet10(seed: int):
    """The random MDPs of the multi-seed claims (module level, so process pools can use it)."""
    return garnet(10, 32, 5, rng=seed)


def _setup(S=12, A=32, seed=0, cutoff=2, kmax=6):
    mdp = garnet(S, A, 5, discount=0.9, rng=seed)
    return mdp, FourierBasis(A, cutoff, kmax)


def _closed_forms():
    worst = 0.0
    mdp, basis = _setup(S=8, A=16, kmax=5)
    pi = soft_value_iteration(mdp, 0.3).policy
    behaviour = stationary_density(mdp, boltzmann_policy(np.log(pi), 4.0))
    for target in ("classic", "bandlimited"):
        for dens in (None, behaviour):
            blk = projected_blocks(mdp, pi, basis, 0.3, target, dens)
            ref = dense_fixed_point(blk)
            wl, wh = block_closed_form(blk)
            fp = solve_fixed_point(mdp, pi, basis, 0.3, target, dens)
            scale = np.abs(ref).max()
            worst = max(worst, np.abs(np.hstack([wl, wh]) - ref).max() / scale,
                        np.abs(fp.omega - ref).max() / scale)
    return worst, "confirmed" if worst < 1e-9 else "refuted"


def _uniform_delta_lh():
    mdp, basis = _setup()
    blk = projected_blocks(mdp, uniform_policy(12, 32), basis, 0.5, "classic")
    value = float(np.abs(blk.block("Delta", "LH")).max())
    return value, "refuted: Delta_LH = 0" if value < 1e-12 else "confirmed"


def _low_band_policy_orthogonality():
    mdp, basis = _setup()
    rng = np.random.default_rng(1)
    pert = rng.standard_normal((12, basis.n_low - 1)) @ basis.low[:, 1:].T
    pi = 1 / 32 + 0.5 / 32 * pert / np.abs(pert).max()  # non-uniform, no high-band content
    c = solve_fixed_point(mdp, pi, basis, 0.5, "classic")
    b = solve_fixed_point(mdp, pi, basis, 0.5, "bandlimited")
    value = float(np.abs(c.q - b.q).max() / np.abs(c.q).max())
    verdict = ("refuted: any policy without high-band content" if value < 1e-10
               else "confirmed")
    return value, verdict


def _hot_coupling():
    mdp, basis = _setup()
    df = coupling_sweep(mdp, basis, temperatures=[1e4], progress=False)
    value = float(df.set_index("target").coupling_norm["classic"])
    return value, "refuted: classic coupling vanishes too" if value < 1e-3 else "confirmed"


def _attenuation(density):
    def decide():
        temps = list(np.geomspace(0.05, 5.0, 6))
        df = coupling_sweep(_garnet10, FourierBasis(32, 2, 6),
                            temperatures=temps, seeds=range(4), density=density,
                            progress=False)
        df = df[(df.target == "classic") & ~df.singular]
        frac = float((df.v_lh_norm < df.delta_lh_norm).mean())
        return frac, ("confirmed" if frac > 0.9 else "refuted" if frac < 0.1 else "mixed")
    return decide


def _delta_pd(on_policy: bool):
    def decide():
        worst = np.inf
        for seed in range(5):
            mdp, basis = _setup(S=8, A=16, seed=seed, kmax=5)
            pi = soft_value_iteration(mdp, 0.3).policy
            dens = None
            if not on_policy:
                # a behaviour density concentrated away from the policy's actions
                dens = stationary_density(mdp, boltzmann_policy(-np.log(pi), 1.0))
            blk = projected_blocks(mdp, pi, basis, 0.3, "classic", dens)
            sym = 0.5 * (blk.Delta + blk.Delta.T)
            worst = min(worst, float(sla.eigh(sym, blk.V, eigvals_only=True).min()))
        if on_policy:
            return worst, "confirmed (>= 1 - discount = 0.1)" if worst >= 0.1 - 1e-9 else "refuted"
        return worst, "refuted off-policy: indefinite" if worst < 0 else "not refuted here"
    return decide


def _faster_learning():
    mdp, basis = _setup()
    pi = soft_value_iteration(mdp, 0.3).policy
    df = mean_path_td(mdp, pi, basis, 0.3, n_iter=3000, record_every=1)

    def first_below(target, tol=1e-6):
        g = df[df.target == target]
        scale = g.error_low.iloc[0]
        hit = g.iteration[g.error_low <= tol * scale]
        return int(hit.iloc[0]) if len(hit) else np.inf

    ratio = first_below("bandlimited") / first_below("classic")
    verdict = "confirmed" if ratio < 0.9 else "refuted" if ratio > 1.1 else "no difference"
    return float(ratio), verdict


def _noise_robustness():
    mdp, basis = _setup()
    pi = soft_value_iteration(mdp, 0.3).policy
    gains = {t: noise_gain(mdp, pi, basis, t, length=0.2).omega_low
             for t in ("classic", "bandlimited")}
    ratio = gains["bandlimited"] / gains["classic"]
    verdict = "confirmed" if ratio < 0.9 else "refuted" if ratio > 1.1 else "no difference"
    return float(ratio), verdict


def _sinc_dc_gain():
    value = float(sinc_weights(2, normalize=False).sum())
    return value, "refuted: raw weights inflate the discount" if abs(value - 1) > 1e-6 else "ok"


def _sinc_cutoff_gain():
    # normalised sinc filter, K = 4, at w_cutoff = pi / (2 sigma): an ideal low-pass has 1 or 0
    sigma = 0.2
    value = float(sinc_response(np.array([np.pi / (2 * sigma)]), 4, sigma)[0])
    ideal = value > 0.95 or value < 0.05  # a sharp edge: passband (1) or stopband (0)
    return value, "consistent with a sharp cutoff" if ideal else (
        "refuted: a smooth taper, not an ideal low-pass")


def _gaussian_bandwidth():
    # Appendix B: the Gaussian's transform has std pi/sigma; at omega = 1/sigma it is e^{-1/2}
    sigma = 0.2
    value = float(gaussian_response(np.array([1 / sigma]), sigma)[0])
    verdict = ("refuted: the transform's std is 1/sigma" if abs(value - np.exp(-0.5)) < 1e-12
               else "confirmed")
    return value, verdict


def _onpolicy_bl_not_better():
    mdp, basis = _setup()
    df = coupling_sweep(mdp, basis, temperatures=list(np.geomspace(0.05, 5, 6)),
                        progress=False)
    df = df[~df.singular].pivot_table(index="value", columns="target", values="error")
    value = float((df["bandlimited"] - df["classic"]).min())
    return value, "confirmed" if value >= -1e-12 else "refuted"


def _offpolicy_coupling():
    temps = list(np.geomspace(0.05, 5.0, 6))
    df = coupling_sweep(_garnet10, FourierBasis(32, 2, 6), temperatures=temps, seeds=range(4),
                        density=["on-policy", "behaviour"], progress=False)
    df = df[~df.singular]
    piv = df.pivot_table(index=["seed", "value", "density"], columns="target",
                         values="coupling_norm")
    frac = (piv["bandlimited"] < piv["classic"]).groupby(level="density").mean()
    gap = float(frac["behaviour"] - frac["on-policy"])
    return gap, "confirmed" if gap > 0.3 else "not confirmed here"


def _bl_divergence():
    worst = 0.0
    for seed in range(6):
        mdp, basis = _setup(S=10, A=16, seed=seed, kmax=5)
        pi = soft_value_iteration(mdp, 0.1).policy
        fp = solve_fixed_point(mdp, pi, basis, 0.1, "bandlimited")
        worst = max(worst, fp.radius)
    verdict = "confirmed: band-limited PVI can diverge" if worst > 1 else "not reproduced here"
    return float(worst), verdict


def _raw_sinc_divergence():
    mdp, basis = _setup()
    pi = soft_value_iteration(mdp, 0.3).policy
    H = sinc_filter(32, 0.1, 2, normalize=False)
    fp = solve_fixed_point(mdp, pi, basis, 0.3, H)
    verdict = "diverges (radius > 1)" if fp.radius > 1 else "converges"
    return float(fp.radius), verdict


def _classic_coupling_local():
    """Share of |Gamma^LH|_F^2 outside the state-diagonal blocks, band-limited minus classic."""
    mdp, basis = _setup(S=8, A=16, kmax=5)
    pi = soft_value_iteration(mdp, 0.3).policy
    L, H = basis.n_low, basis.n_high
    shares = {}
    for target in ("classic", "bandlimited"):
        G = solve_fixed_point(mdp, pi, basis, 0.3, target).coupling.reshape(8, L, 8, H)
        diag = sum(float((G[s, :, s, :] ** 2).sum()) for s in range(8))
        shares[target] = 1.0 - diag / float((G**2).sum())
    verdict = ("refuted: on-policy the classic coupling is local (block diagonal)"
               if shares["classic"] < 1e-12 else "confirmed")
    return shares["classic"], verdict


CLAIMS = [
    Claim("C1", "Block closed forms (eqs. WL_1, WH_2 and classic versions) solve the projected "
          "equation", "max relative deviation from the direct solve", "-", _closed_forms),
    Claim("C2", "At the uniform policy V_LH = 0 but Delta_LH is not null",
          "max |Delta_LH| at the uniform policy, on-policy", "orthogonality",
          _uniform_delta_lh),
    Claim("C3", "The band-limited solution equals the classic one only for uniform policies",
          "max rel. |q_classic - q_bandlimited| for a non-uniform policy with no high band",
          "orthogonality", _low_band_policy_orthogonality),
    Claim("C4", "Gamma^LH becomes null at high entropy for band-limited SAC but not classic",
          "classic |Gamma^LH|_2 at temperature 1e4", "coupling_entropy", _hot_coupling),
    Claim("C5", "Attenuation |V_LH| < |Delta_LH| (on-policy)",
          "fraction of (seed, temperature) points where it holds", "attenuation",
          _attenuation("on-policy")),
    Claim("C6", "Attenuation |V_LH| < |Delta_LH| (replay density)",
          "fraction of (seed, temperature) points where it holds", "attenuation",
          _attenuation("replay")),
    Claim("C7", "Delta is positive definite (on-policy)",
          "min generalized eigenvalue of sym(Delta) vs V over 5 MDPs", "-", _delta_pd(True)),
    Claim("C8", "Delta is positive definite (for any visitation density)",
          "same, for a behaviour density away from the policy", "-", _delta_pd(False)),
    Claim("C9", "Band-limiting lets the critic learn the low-frequency coefficients faster",
          "mean-path TD iterations to 1e-6 low-band error, band-limited / classic",
          "learning_dynamics", _faster_learning),
    Claim("C10", "Band-limiting reduces the effect of self-correlated reward noise on omega^L",
          "noise gain of omega^L, band-limited / classic (OU length 0.2)", "noise_gain",
          _noise_robustness),
    Claim("C11", "sinc(k/K) weights (eq. finitefilter) form a low-pass filter",
          "sum of the raw weights at K = 2 (DC gain)", "filter_response", _sinc_dc_gain),
    Claim("C12", "The sinc filter's response is a perfect low pass at w_cutoff",
          "normalised K = 4 gain at w_cutoff = pi/(2 sigma)", "filter_response",
          _sinc_cutoff_gain),
    Claim("C13", "The Gaussian policy kernel's transform has std pi/sigma (Appendix B)",
          "Gaussian response at omega = 1/sigma (e^-1/2 = 0.6065 if the std is 1/sigma)",
          "filter_response", _gaussian_bandwidth),
    Claim("C14", "On-policy, the band-limited target is never more accurate in N-norm",
          "min over temperatures of error_bandlimited - error_classic", "error_entropy",
          _onpolicy_bl_not_better),
    Claim("C15", "Band-limited coupling is smaller than classic mainly off-policy",
          "fraction of points with a smaller band-limited coupling norm, "
          "broader behaviour density minus on-policy", "coupling_entropy", _offpolicy_coupling),
    Claim("C16", "Band-limited projected value iteration can diverge on-policy",
          "max spectral radius of band-limited PVI over 6 MDPs (temperature "
          "0.1, discount 0.9)", "coupling_entropy", _bl_divergence),
    Claim("C17", "The paper's raw sinc weights as a target filter (discount 0.9, K = 2)",
          "spectral radius of projected value iteration", "filter_response",
          _raw_sinc_divergence),
    Claim("C18", "Classic Gamma^LH is densely populated (each high coefficient moves many low "
          "ones); band-limiting localises it", "share of the classic coupling's energy "
          "outside the per-state blocks (on-policy)", "heatmaps", _classic_coupling_local),
]


def claims_table(only=None) -> pd.DataFrame:
    """Evaluate every claim (or those in ``only``); one row each.

    Columns: id, claim, measure, value, verdict, figure, command. Takes a few seconds
    (small seeded problems).
    """
    if isinstance(only, str):
        only = [s.strip() for s in only.split(",")]
    if only is not None:
        unknown = sorted(set(only) - {c.id for c in CLAIMS})
        if unknown:
            raise ValidationError(f"only: unknown claim id(s) {', '.join(unknown)} "
                                  f"(known: {', '.join(c.id for c in CLAIMS)})")
    rows = []
    for c in CLAIMS:
        if only is not None and c.id not in only:
            continue
        value, verdict = c.decide()
        rows.append(dict(id=c.id, claim=c.claim, measure=c.measure, value=float(value),
                         verdict=verdict, figure=c.figure, command=f"{CMD} --only {c.id}"))
    return pd.DataFrame(rows)


START, END = "<!-- claims:start -->", "<!-- claims:end -->"


def _table_lines(text: str, path) -> tuple[str, list[str], str]:
    """Split ``text`` into (before the table, the table's lines, after it)."""
    if START not in text or END not in text:
        raise ValidationError(f"{path}: no claims table (the markers {START} and {END} "
                              "are missing)")
    head, rest = text.split(START, 1)
    body, tail = rest.split(END, 1)
    return head, body.strip("\n").splitlines(), tail


def _row_id(line: str) -> str | None:
    cells = line.strip().strip("|").split("|")
    ident = cells[0].strip() if cells else ""
    return ident if re.fullmatch(r"C\d+", ident) else None


def update_appendix(path, df: pd.DataFrame | None = None) -> pd.DataFrame:
    """Write the evaluated rows into the claims table between the markers of ``path``.

    Rows of ``df`` replace the rows with the same id; every other row of the existing
    table is kept byte for byte, and ids not yet in the table are added in the order of
    :data:`CLAIMS`. The file is replaced atomically. ``df`` defaults to the whole
    :func:`claims_table`.

    Raises
    ------
    ValidationError
        If the file has no claims table markers.
    """
    df = claims_table() if df is None else df
    text = Path(path).read_text()
    head, lines, tail = _table_lines(text, path)
    fresh = dict(zip(df.id, claims_markdown(df).splitlines()[2:], strict=True))
    if not lines:
        lines = claims_markdown(df.iloc[:0]).splitlines()
    kept = [fresh.pop(_row_id(line)) if _row_id(line) in fresh else line for line in lines]
    order = {c.id: i for i, c in enumerate(CLAIMS)}
    kept += [fresh[k] for k in sorted(fresh, key=lambda k: order.get(k, len(order)))]
    tmp = Path(path).with_name(Path(path).name + ".tmp")
    tmp.write_text(head + START + "\n" + "\n".join(kept) + "\n" + END + tail)
    os.replace(tmp, path)
    return df


def check_appendix(path) -> None:
    """Raise before any claim is evaluated if ``path`` cannot take the claims table."""
    p = Path(path)
    if not p.is_file():
        raise ValidationError(f"--write: {path} does not exist (it must be a markdown file "
                              f"holding the markers {START} and {END})")
    _table_lines(p.read_text(), path)
    if not os.access(p, os.W_OK) or not os.access(p.parent, os.W_OK):
        raise ValidationError(f"--write: {path} is not writable")


def read_appendix_table(path) -> pd.DataFrame:
    """Parse the claims table of ``paper_appendix.md`` back into id, value, verdict."""
    text = open(path).read()
    body = text.split(START, 1)[1].split(END, 1)[0].strip().splitlines()[2:]
    rows = []
    for line in body:
        cells = [c.strip().replace("\\|", "|")
                 for c in re.split(r"(?<!\\)\|", line.strip()[1:-1])]
        rows.append(dict(id=cells[0], value=float(cells[3]), verdict=cells[4]))
    return pd.DataFrame(rows)


def claims_markdown(df: pd.DataFrame) -> str:
    """The claims table as Markdown (numbers to 4 significant digits)."""
    lines = ["| id | claim | measure | value | verdict | figure | reproduce |",
             "|---|---|---|---|---|---|---|"]
    def cell(text: str) -> str:
        return str(text).replace("|", "\\|")  # norms |x| must not end a table cell

    for r in df.itertuples():
        lines.append(f"| {r.id} | {cell(r.claim)} | {cell(r.measure)} | {r.value:.4g} | "
                     f"{cell(r.verdict)} | {r.figure} | `{r.command}` |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(claims_markdown(claims_table()))
