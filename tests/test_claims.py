"""The claims table of paper_appendix.md is read from figures/atlas.csv and must not drift."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fourier_sac import atlas as at
from fourier_sac.claims import (
    CLAIMS,
    base_row,
    claims_markdown,
    claims_table,
    read_appendix_table,
    read_atlas,
)

ROOT = Path(__file__).resolve().parents[1]
APPENDIX = ROOT / "paper_appendix.md"
ATLAS = ROOT / "figures" / "atlas.csv"
CONTROL = ROOT / "figures" / "continuous_control.csv"


@pytest.fixture(scope="module")
def atlas():
    return read_atlas(ATLAS)


def test_one_registry_of_claim_ids():
    atlas_ids = [c.id for c in CLAIMS if c.source == "atlas"]
    assert atlas_ids == [c.id for c in at.ATLAS_CLAIMS]
    assert [c.id for c in CLAIMS if c.source == "control"] == ["C19", "C20"]
    assert [c.id for c in CLAIMS] == atlas_ids + ["C19", "C20"]


def test_appendix_table_is_the_committed_atlas(atlas):
    """The table between the markers is exactly what the atlas gives (verdict regions and
    base-cell values): regenerate it with
    ``fourier-sac claims --from figures/atlas.csv --write paper_appendix.md``."""
    stored = read_appendix_table(APPENDIX)
    fresh = claims_table(atlas=atlas, control=CONTROL)
    assert list(stored.id) == [c.id for c in CLAIMS] == list(fresh.id)
    text = APPENDIX.read_text()
    for line in claims_markdown(fresh).splitlines():
        assert line in text, line


def test_atlas_is_complete(atlas):
    assert set(atlas.claim) == {c.id for c in CLAIMS if c.source == "atlas"}
    assert (atlas.n_seeds == at.N_SEEDS).all()
    record = atlas.attrs["provenance"]["settings"]
    assert record["kind"] == "claims_atlas" and not record["small"]


def test_base_cell_numbers_do_not_drift(atlas):
    """Recompute every claim in the base cell and compare with the committed atlas."""
    fresh = claims_table()
    for row in fresh.itertuples():
        old = base_row(atlas, row.id)
        assert old is not None, row.id
        if abs(old.value) < 1e-9 and abs(row.value) < 1e-9:
            continue  # rounding-level quantities (identities)
        assert row.value == pytest.approx(old.value, rel=1e-6, abs=1e-12), row.id
        assert f"in the base cell (holds in {old.holds:.0%}" in row.verdict, row.id


@pytest.mark.parametrize("claim, cell", [
    ("C5", dict(mdp="pendulum")),
    ("C8", dict(density="broader", temperature=0.1)),
    ("C15", dict(density="replay", discount=0.5)),
    ("C16", dict(mdp="ring", temperature=0.1)),
    ("C10", dict(transitions="per-action", reward="rough")),
])
def test_atlas_cells_do_not_drift(atlas, claim, cell):
    """Recompute atlas cells off the base cell (all seeds) and compare."""
    spec = at._BY_ID[claim]
    cc = at._claim_cell(spec, {**at.BASE, **cell})
    row = at._evaluate_unit(cc, [claim], list(range(at.N_SEEDS)))[0]
    mask = atlas.claim == claim
    for axis in at.AXIS_NAMES:
        want = row[axis]
        if want is None:
            continue
        col = atlas[axis]
        mask &= (col.astype(str) == want) if isinstance(want, str) else np.isclose(
            pd.to_numeric(col, errors="coerce"), float(want))
    old = atlas[mask]
    assert len(old) == 1, (claim, cell)
    old = old.iloc[0]
    assert row["n_decided"] == old.n_decided
    assert row["holds"] == pytest.approx(old.holds, nan_ok=True)
    if np.isfinite(old.value):
        assert row["value"] == pytest.approx(old.value, rel=1e-6, abs=1e-12)


def test_only_selects_exact_ids():
    assert list(claims_table(only="C12").id) == ["C12"]
    with pytest.raises(ValueError, match="unknown claim id"):
        claims_table(only=["C99"])


def test_markdown_round_trip(atlas):
    df = claims_table(atlas=atlas)
    md = claims_markdown(df)
    assert md.count("\n") == len(df) + 1


def test_appendix_routes_table_is_the_registry():
    """The appendix's table of decision routes is exactly the atlas registry's."""
    from fourier_sac.claims import routes_markdown

    text = APPENDIX.read_text()
    body = text.split("<!-- routes:start -->", 1)[1].split("<!-- routes:end -->", 1)[0]
    assert body.strip() == routes_markdown()
