"""The claims atlas: its grid, its measures against second routes, resume and verdicts."""

import numpy as np
import pandas as pd
import pytest

import fourier_sac as fs
from fourier_sac import atlas as at
from fourier_sac.filters import frequency_response, sinc_filter, sinc_weights


@pytest.fixture(scope="module")
def small():
    return at.claims_atlas(small=True, progress=False, workers=2)


def test_small_atlas_has_every_claim_and_tidy_columns(small):
    assert list(small.columns) == list(at.ATLAS_COLUMNS)
    assert list(pd.unique(small.claim)) == [c.id for c in at.ATLAS_CLAIMS]
    decided = small[small.n_decided > 0]
    assert ((decided.holds >= 0) & (decided.holds <= 1)).all()
    assert (small.n_seeds == at.SMALL_SEEDS).all()
    # every claim is decided somewhere; most cells are decided
    assert decided.claim.nunique() == len(at.ATLAS_CLAIMS)
    assert len(decided) >= 0.8 * len(small)
    # the filter claims do not depend on the MDP: their MDP columns are empty
    filt = small[small.family == "filter"]
    assert filt.mdp.isna().all() and filt.density.isna().all()
    # a claim that fixes an axis reports it
    assert (small[small.claim == "C6"].density == "replay").all()
    assert (small[small.claim == "C4"].temperature == at._HOT).all()


def test_theorems_hold_and_identities_refute_everywhere(small):
    """C1 (closed forms), C7 (on-policy definiteness), C14 (on-policy optimality of the
    classic target) are theorems; C2 and C3 contradict identities. The atlas must agree in
    every decided cell and seed."""
    decided = small[small.n_decided > 0].set_index("claim")
    for cid in ("C1", "C7", "C14"):
        assert (decided.loc[[cid], "holds"] == 1).all(), cid
    for cid in ("C2", "C3", "C11", "C13"):
        assert (decided.loc[[cid], "holds"] == 0).all(), cid


def test_pvi_growth_is_the_spectral_radius_of_the_iteration():
    for cell in (dict(), dict(discount=0.5, basis="dct"), dict(mdp="ring")):
        p = at._Problem(cell, 1)
        for target in ("bandlimited", "raw-sinc"):
            blk = p.blocks(target)
            B = np.eye(blk.M.shape[0]) - np.linalg.solve(blk.V, blk.M)
            radius = np.abs(np.linalg.eigvals(B)).max()
            assert at._pvi_growth(blk) == pytest.approx(radius, rel=2e-3)


def test_td_iterations_match_an_explicit_loop():
    p = at._Problem(dict(discount=0.5), 2)
    for target in ("classic", "bandlimited"):
        blk = p.blocks(target)
        lam = np.linalg.eigvals(p.blocks("classic").M)
        step = float((1.0 / lam).real.min())
        n = at._td_iterations(blk, step, tol=1e-3)
        star = np.linalg.solve(blk.M, blk.r_soft)
        low = slice(0, blk.n_states * blk.n_low)
        omega = np.zeros_like(star)
        errors = [np.linalg.norm(star[low])]
        for _ in range(int(n)):
            omega = omega + step * (blk.r_soft - blk.M @ omega)
            errors.append(np.linalg.norm((omega - star)[low]))
        errors = np.array(errors) / errors[0]
        assert errors[int(n)] <= 1e-3 < errors[int(n) - 1]


def test_filter_measures_agree_with_second_routes():
    # C11: the DC gain measured by filtering a constant is the sum of the raw weights
    p = at._Problem(dict(basis="dft", action_dims=1), 0)
    taps, std = at._filter_draw(p)
    assert at._c11(p)[0] == pytest.approx(sinc_weights(taps, normalize=False).sum(), rel=1e-12)
    p2 = at._Problem(dict(basis="dft", action_dims=2), 0)
    taps2, _ = at._filter_draw(p2)
    assert at._c11(p2)[0] == pytest.approx(2 * sinc_weights(taps2, normalize=False).sum(),
                                           rel=1e-12)
    # C12: the gain on a grid mode is the diagonal of the response on the DFT basis
    H = sinc_filter(64, 0.1, 3)
    basis = fs.FourierBasis(64, 2, 32)
    resp = frequency_response(H, basis)
    freqs = basis.frequencies.ravel()
    for f in (0, 3, 7):
        col = int(np.flatnonzero(freqs == f)[0])
        assert at._gain(H, (64,), "periodic", np.pi * f) == pytest.approx(resp[col], abs=1e-12)
    # C13: the measured transform std is 1 / sigma on both routes, i.e. value 1 / pi
    for basis_kind in ("dft", "dct"):
        value, holds = at._c13(at._Problem(dict(basis=basis_kind), 3))
        assert value == pytest.approx(1 / np.pi, rel=0.08) and not holds


def test_atlas_problem_same_seed_same_draw_across_cells():
    a, _ = at.atlas_problem(dict(temperature=0.1), 4)
    b, _ = at.atlas_problem(dict(temperature=2.0, density="replay"), 4)
    assert np.array_equal(a.to_dense().transitions, b.to_dense().transitions)
    assert np.array_equal(a.rewards, b.rewards)
    assert np.abs(a.rewards).max() == pytest.approx(1.0)
    pm, basis = at.atlas_problem(dict(mdp="point-mass"), 0)
    assert pm.action_shape == (6, 6) and basis.action_shape == (6, 6)


def test_resume_returns_the_uninterrupted_table(tmp_path):
    path = tmp_path / "atlas.csv"
    kw = dict(claims=["C3", "C11"], small=True, progress=False, workers=1)
    full = at.claims_atlas(**kw)
    at.claims_atlas(results=path, **kw)
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[: len(lines) // 2]))  # an interrupted run
    resumed = at.claims_atlas(results=path, **kw)
    cols = ["claim", "mdp", "density", "temperature", "holds", "n_decided"]
    pd.testing.assert_frame_equal(resumed[cols], full[cols], check_dtype=False)
    assert np.allclose(resumed.value, full.value, equal_nan=True)
    with pytest.raises(fs.ValidationError, match="holds another atlas"):
        at.claims_atlas(results=path, n_seeds=2, **kw)
    again = at.claims_atlas(results=path, n_seeds=2, overwrite=True, **kw)
    assert (again.n_seeds == 2).all()


def test_verdict_regions():
    def frame(holds, **axes):
        return pd.DataFrame(dict(claim="C8", family="x", holds=holds, n_decided=10, **axes))

    assert at.atlas_verdicts(frame([1.0, 1.0], density=["a", "b"])).verdict[0] == \
        "holds in all 2 cells"
    assert at.atlas_verdicts(frame([0.0, 0.05], density=["a", "b"])).verdict[0].startswith(
        "fails in all 2 cells")
    v = at.atlas_verdicts(frame([0.0, 1.0, 1.0], discount=[0.5, 0.9, 0.99]))
    assert v.verdict[0] == "holds iff discount >= 0.9" and v["axes"][0] == "discount"
    v = at.atlas_verdicts(frame([0.0, 1.0, 0.0], density=["on-policy", "broader", "replay"]))
    assert v.verdict[0] == "holds iff density = broader"
    v = at.atlas_verdicts(frame([0.5, 0.5], density=["a", "b"]))
    assert v.verdict[0].startswith("mixed")
    und = frame([1.0, np.nan], density=["a", "b"]).assign(n_decided=[10, 0])
    assert "1 cells undecided" in at.atlas_verdicts(und).verdict[0]


def test_grid_is_a_union_of_planes_through_the_base():
    cells = at.atlas_grid()
    base = at._canonical(at.BASE)
    assert cells[0] == base
    keys = {at._unit_key(c) for c in cells}
    assert len(keys) == len(cells)
    for a, b in at.PLANES:
        for va in at.AXES[a]:
            for vb in at.AXES[b]:
                assert at._unit_key(at._canonical({**base, a: va, b: vb})) in keys
    # families with their own dynamics
    for c in cells:
        if c["mdp"] != "garnet":
            assert c["transitions"] == "dynamics"


@pytest.mark.parametrize("kwargs, message", [
    (dict(claims=["C99"]), "unknown claim id.*known: C1"),
    (dict(axes={"densty": ["on-policy"]}), "unknown axis 'densty'.*known: mdp"),
    (dict(axes={"density": ["onpolicy"]}), "unknown density 'onpolicy'.*known: on-policy"),
    (dict(axes={"discount": [1.0]}), r"discount must be in \[0, 1\)"),
    (dict(axes={"cutoff": [7]}), "cutoff must be one of 1, 2"),
    (dict(planes=[("density", "hue")]), "planes: each is a pair"),
    (dict(n_seeds=0), "n_seeds"),
])
def test_bad_input_names_the_rule(kwargs, message):
    with pytest.raises(fs.ValidationError, match=message):
        at.claims_atlas(progress=False, **kwargs)


def test_render_atlas_writes_self_describing_figures(small, tmp_path):
    from fourier_sac.figures import atlas_family_data, render_atlas

    paths = render_atlas(tmp_path, small, dict(kind="claims_atlas", small=True))
    names = {p.name for p in paths}
    families = {c.family for c in at.ATLAS_CLAIMS}
    assert {"atlas.csv", "atlas_verdicts.csv"} <= names
    assert {f"atlas_{f}.png" for f in families} <= names
    assert fs.read_provenance(tmp_path / "atlas_coupling.csv")["settings"]["figure"] == \
        "atlas_coupling"
    # each heat-map value is the mean fraction over the atlas cells with those axis values
    data = atlas_family_data(small, "definiteness")
    for r in data.itertuples():
        rows = small[(small.claim == r.claim) & (small.n_decided > 0)
                     & (small[r.x_axis].astype(str) == r.x)
                     & (small[r.y_axis].astype(str) == r.y)]
        assert len(rows) == r.n_cells and rows.holds.mean() == pytest.approx(r.holds)


def test_dask_executor_gives_the_serial_table(tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    kw = dict(claims=["C8", "C12"], small=True, progress=False,
              axes={"mdp": ["garnet", "chain"]})
    serial = at.claims_atlas(workers=1, **kw)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        remote = at.claims_atlas(executor=client.get_executor(),
                                 results=tmp_path / "atlas.csv", **kw)
    cols = ["claim", "mdp", "density", "temperature", "n_decided", "holds"]
    pd.testing.assert_frame_equal(remote[cols], serial[cols], check_dtype=False)
    np.testing.assert_allclose(remote.value, serial.value, rtol=1e-12, equal_nan=True)
