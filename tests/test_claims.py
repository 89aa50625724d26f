"""The claims table of paper_appendix.md is regenerated and must not drift."""

from pathlib import Path

import numpy as np
import pytest

from fourier_sac.claims import CLAIMS, claims_markdown, claims_table, read_appendix_table

APPENDIX = Path(__file__).resolve().parents[1] / "paper_appendix.md"


@pytest.fixture(scope="module")
def fresh():
    return claims_table()


def test_every_claim_is_in_the_appendix(fresh):
    stored = read_appendix_table(APPENDIX)
    assert list(stored.id) == [c.id for c in CLAIMS] == list(fresh.id)


def test_numbers_and_verdicts_do_not_drift(fresh):
    stored = read_appendix_table(APPENDIX).set_index("id")
    for row in fresh.itertuples():
        old = stored.loc[row.id]
        assert row.verdict == old.verdict, (row.id, row.verdict, old.verdict)
        if abs(old.value) < 1e-9 and abs(row.value) < 1e-9:
            continue  # rounding-level quantities (identities): both are zero to working precision
        # the table keeps 4 significant digits
        assert row.value == pytest.approx(old.value, rel=1e-3), (row.id, row.value, old.value)


def test_markdown_round_trip(fresh):
    md = claims_markdown(fresh)
    assert md.count("\n") == len(fresh) + 1
    assert all(np.isfinite(fresh.value))


def test_only_selects_exact_ids():
    assert list(claims_table(only="C12").id) == ["C12"]
    with pytest.raises(ValueError, match="unknown claim id"):
        claims_table(only=["C99"])
