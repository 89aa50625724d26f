"""The paper's claims, each decided over the problem families of the claims atlas.

:data:`CLAIMS` lists the claims of Appendix C (and of the filter design of the main text);
:mod:`fourier_sac.atlas` evaluates each one over a grid of problem families.
:func:`claims_table` gives one row per claim: the claim, its measure, the measure's value in
the atlas's base cell, the region where the claim holds (read from an atlas by
:func:`~fourier_sac.atlas.atlas_verdicts`), the figure that shows it and the command that
reproduces it. ``paper_appendix.md`` holds this table, made from ``figures/atlas.csv``;
a test recomputes cells of that atlas and fails if a number drifts.

Run ``fourier-sac claims`` to evaluate the claims in the base cell,
``fourier-sac claims --atlas --out DIR`` for the whole atlas, and
``fourier-sac claims --from DIR/atlas.csv`` to print the table of an atlas.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._lazy import pandas as pd
from .atlas import _BY_ID, ATLAS_CLAIMS, AXIS_NAMES, BASE, _claim_cell, atlas_verdicts, claims_atlas
from .errors import ValidationError
from .provenance import read_table, require_columns

__all__ = ["Claim", "CLAIMS", "claims_table", "claims_markdown", "update_appendix",
           "read_appendix_table", "read_atlas", "routes_markdown"]


@dataclass(frozen=True)
class Claim:
    """One claim of the paper: its id and statement. An ``atlas`` claim is measured by its
    :class:`~fourier_sac.atlas.AtlasClaim` over the problem families; a ``control`` claim
    by the deep continuous-control experiment's per-run table
    (:mod:`fourier_sac.continuous_control`)."""

    id: str
    claim: str
    #: The section of ``paper_appendix.md`` that derives what the claim is checked against.
    section: int
    #: ``"atlas"`` or ``"control"``.
    source: str = "atlas"
    #: For a control claim: the reward noise setting it is about (``"off"`` / ``"on"``).
    noise: str = ""

    @property
    def atlas(self):
        return _BY_ID[self.id]

    @property
    def figure(self) -> str:
        return "continuous_control" if self.source == "control" else f"atlas_{self.atlas.family}"

    @property
    def measure(self) -> str:
        if self.source == "control":
            return ("share of the Welch tests (task x {mean, max return} per run) with "
                    "band-limited significantly higher, p < 0.05")
        return self.atlas.measure

    @property
    def command(self) -> str:
        if self.source == "control":
            return "fourier-sac control --out DIR"
        return f"fourier-sac claims --atlas --only {self.id} --out DIR"


CLAIMS: tuple[Claim, ...] = (
    Claim("C1", "Block closed forms (eqs. WL_1, WH_2 and classic versions) solve the projected "
          "equation", 3),
    Claim("C2", "At the uniform policy V_LH = 0 but Delta_LH is not null", 5),
    Claim("C3", "The band-limited solution equals the classic one only for uniform policies", 5),
    Claim("C4", "Gamma^LH becomes null at high entropy for band-limited SAC but not classic", 5),
    Claim("C5", "Attenuation |V_LH| < |Delta_LH| (on-policy)", 12),
    Claim("C6", "Attenuation |V_LH| < |Delta_LH| (replay density)", 12),
    Claim("C7", "Delta is positive definite (on-policy)", 7),
    Claim("C8", "Delta is positive definite (for any visitation density)", 7),
    Claim("C9", "Band-limiting lets the critic learn the low-frequency coefficients faster", 12),
    Claim("C10", "Band-limiting reduces the effect of self-correlated reward noise on omega^L", 11),
    Claim("C11", "sinc(k/K) weights (eq. finitefilter) form a low-pass filter", 8),
    Claim("C12", "The sinc filter's response is a perfect low pass at w_cutoff", 8),
    Claim("C13", "The Gaussian policy kernel's transform has std pi/sigma (Appendix B)", 10),
    Claim("C14", "On-policy, the band-limited target is never more accurate in N-norm", 6),
    Claim("C15", "Band-limited coupling is smaller than classic mainly off-policy", 12),
    Claim("C16", "Band-limited projected value iteration can diverge on-policy", 7),
    Claim("C17", "The paper's raw sinc weights as a target filter (K = 2) make projected "
          "value iteration diverge", 8),
    Claim("C18", "Classic Gamma^LH is densely populated (each high coefficient moves many low "
          "ones); band-limiting localises it", 6),
    Claim("C19", "Band-limited SAC returns more than SAC on continuous control (Tables 1-2)", 15,
          source="control", noise="off"),
    Claim("C20", "With self-correlated reward noise, band-limited SAC returns more than SAC "
          "(Table 3)", 15, source="control", noise="on"),
)


def read_atlas(path) -> pd.DataFrame:
    """Read an atlas CSV written by ``fourier-sac claims --atlas`` (record in ``attrs``)."""
    df = read_table(path, arg="--from", what="an atlas",
                    written_by="fourier-sac claims --atlas")
    if "unit_key" in df.columns:
        raise ValidationError(f"--from: {path} is the record of an unfinished atlas; rerun "
                              "the fourier-sac claims --atlas command that wrote it to finish it")
    return require_columns(df, ("claim", "holds", "value", "n_decided") + AXIS_NAMES,
                           arg="--from", path=path, what="an atlas")


def base_row(atlas: pd.DataFrame, claim_id: str) -> pd.Series | None:
    """The atlas row of a claim at the base cell (None if the atlas lacks it)."""
    claim = _BY_ID[claim_id]
    cell = _claim_cell(claim, BASE)
    rows = atlas[atlas.claim == claim_id]
    for axis in AXIS_NAMES:
        if axis in claim.varies or axis in claim.fixed:
            want = cell[axis]
            col = rows[axis]
            if isinstance(want, str):
                rows = rows[col.astype(str) == want]
            else:
                rows = rows[np.isclose(pd.to_numeric(col, errors="coerce"), float(want))]
    return None if rows.empty else rows.iloc[0]


def _check_only(only) -> list[str] | None:
    if isinstance(only, str):
        only = [t.strip() for t in only.split(",") if t.strip()]
    if only is None:
        return None
    unknown = [c for c in only if c not in {c.id for c in CLAIMS}]
    if unknown:
        raise ValidationError(f"only: unknown claim id(s) {', '.join(unknown)} "
                              f"(known: {', '.join(c.id for c in CLAIMS)})")
    return list(only)


def claims_table(only=None, atlas=None, control=None) -> pd.DataFrame:
    """One row per claim (or those in ``only``): its measure and where it holds.

    Parameters
    ----------
    only : sequence of str or comma-separated str, optional
        Claim ids.
    atlas : pandas.DataFrame or path, optional
        A :func:`~fourier_sac.atlas.claims_atlas` table (or its CSV). The verdicts are the
        regions :func:`~fourier_sac.atlas.atlas_verdicts` reads from it. Without one, the
        atlas claims are evaluated in the base cell alone (10 seeds, a few seconds) and
        each verdict says so.
    control : pandas.DataFrame or path, optional
        The continuous-control experiment's per-run table (``continuous_control.csv`` of
        ``fourier-sac control``), which decides the ``control`` claims (C19, C20). Without
        one those rows are left out, unless ``only`` names them (an error).

    Returns
    -------
    pandas.DataFrame
        ``id``, ``claim``, ``measure``, ``value`` (the median measure in the base cell; for
        a control claim the share of significant tests), ``verdict``, ``section`` (of
        ``paper_appendix.md``, the derivation), ``figure``, ``command``.
    """
    from .continuous_control import claim_verdict, control_verdicts, read_control_table

    only = _check_only(only)
    wanted = [c for c in CLAIMS if only is None or c.id in only]
    if control is None:
        named = [c.id for c in wanted if c.source == "control" and only is not None]
        if named:
            raise ValidationError(f"only: {', '.join(named)} are decided by the "
                                  "continuous-control table; pass control= (--control CSV)")
        wanted = [c for c in wanted if c.source == "atlas"]
    ids = [c.id for c in wanted if c.source == "atlas"]
    verdicts, table = None, None
    if ids:
        if atlas is None:
            cells = {k: [v] for k, v in BASE.items()}
            table = claims_atlas(claims=ids, axes=cells, planes=[], progress=False, workers=1)
            scope = "in the base cell"
        else:
            table = read_atlas(atlas) if not isinstance(atlas, pd.DataFrame) else atlas
            scope = None
        absent = [c for c in ids if c not in set(table.claim)]
        if absent:
            raise ValidationError(f"atlas: no rows for claim(s) {', '.join(absent)} (it holds "
                                  f"{', '.join(pd.unique(table.claim)) or 'none'})")
        verdicts = atlas_verdicts(table[table.claim.isin(ids)]).set_index("claim")
    runs = None
    if control is not None and any(c.source == "control" for c in wanted):
        runs = control if isinstance(control, pd.DataFrame) else read_control_table(control)
        runs = control_verdicts(runs)
    rows = []
    for c in wanted:
        if c.source == "control":
            value, verdict = claim_verdict(runs, c.noise)
        else:
            if c.id not in verdicts.index:
                raise ValidationError(f"atlas: it has no rows for claim {c.id}")
            base = base_row(table, c.id)
            value = np.nan if base is None else float(base["value"])
            if scope is None:
                verdict = verdicts.loc[c.id, "verdict"]
            else:
                h = np.nan if base is None else float(base["holds"])
                word = ("holds" if h >= 0.9 - 1e-9 else "fails" if h <= 0.1 + 1e-9
                        else "mixed")
                verdict = (f"{word} {scope} (holds in {h:.0%} of {int(base['n_decided'])} "
                           "seeds)" if np.isfinite(h) else f"undecided {scope}")
        rows.append(dict(id=c.id, claim=c.claim, measure=c.measure, value=value,
                         verdict=verdict, section=c.section, figure=c.figure,
                         command=c.command))
    return pd.DataFrame(rows, columns=["id", "claim", "measure", "value", "verdict", "section",
                                       "figure", "command"])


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
    header = claims_markdown(df.iloc[:0]).splitlines()
    if not lines:
        lines = header
    elif lines[0].lstrip().startswith("| id |") and len(lines) > 1:
        lines = header + lines[2:]  # the current column names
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
        rows.append(dict(id=cells[0], value=float(cells[3]) if cells[3] != "nan" else np.nan,
                         verdict=cells[4]))
    return pd.DataFrame(rows)


def claims_markdown(df: pd.DataFrame) -> str:
    """The claims table as Markdown (numbers to 4 significant digits)."""
    lines = ["| id | claim | measure | value (base cell) | where it holds (atlas) | derived in | "
             "figure | reproduce |",
             "|---|---|---|---|---|---|---|---|"]
    def cell(text: str) -> str:
        return str(text).replace("|", "\\|")  # norms |x| must not end a table cell

    for r in df.itertuples():
        lines.append(f"| {r.id} | {cell(r.claim)} | {cell(r.measure)} | {r.value:.4g} | "
                     f"{cell(r.verdict)} | section {r.section} | {r.figure} | `{r.command}` |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(claims_markdown(claims_table()))


def routes_markdown() -> str:
    """How the atlas decides each claim, as Markdown: measure, rule and independent route."""
    lines = ["| id | measure (per problem) | the claim holds when | computed by |",
             "|---|---|---|---|"]
    for c in ATLAS_CLAIMS:
        lines.append(f"| {c.id} | {c.measure.replace('|', chr(92) + '|')} | "
                     f"{c.holds.replace('|', chr(92) + '|')} | {c.route} |")
    return "\n".join(lines)
