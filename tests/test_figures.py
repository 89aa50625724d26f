"""The figure registry: data functions, plot functions and the render driver (tiny sizes)."""

import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure

import fourier_sac as fs
from fourier_sac import figures as F
from fourier_sac import plotting
from fourier_sac.provenance import read_csv, read_provenance

# Sharp policies make Gram blocks ill-conditioned; the figures report it, the tests don't care.
pytestmark = pytest.mark.filterwarnings("ignore::fourier_sac.IllConditionedWarning")

#: Columns that must be finite (on the rows that are defined) for each figure.
KEY_COLUMNS = {
    "coupling_entropy": ["entropy_q50", "coupling_norm_q50"],
    "attenuation": ["entropy_q50", "v_lh_norm_q50", "delta_lh_norm_q50", "ratio_q50"],
    "heatmaps": ["value", "row", "col"],
    "orthogonality": ["high_content", "max_diff"],
    "filter_response": ["omega", "gain"],
    "appendix_b": ["x", "value"],
    "error_entropy": ["entropy_q50", "error_q50"],
    "learning_dynamics": ["iteration", "error_low", "error_q"],
    "noise_gain": ["length", "gain_low", "gain_high", "gain_q"],
    "policy_iteration": ["soft_return", "optimal_return", "rel_gap"],
    "deep_crosscheck": ["rel_error_predicted", "rel_error_exact", "high_fraction_learned"],
    "coupling_dimension": ["entropy_q50", "coupling_norm_q50", "uniform_coupling"],
    "filter_2d": ["separable", "tensor", "ideal", "separable_closed", "tensor_closed",
                  "ideal_closed"],
}


def _needs(name):
    if name == "deep_crosscheck":
        pytest.importorskip("torch")
        pytest.importorskip("gymnasium")


@pytest.fixture(scope="module")
def tiny():
    """``small=True`` means the ``"tiny"`` sizes for the whole module."""
    with pytest.MonkeyPatch.context() as mp:
        for sizes in F.SIZES.values():
            mp.setitem(sizes, "small", sizes["tiny"])
        yield


@pytest.fixture(scope="module")
def frames(tiny):
    """Each registered figure's data at the tiny size, computed once (lazily)."""
    cache = {}

    def get(name):
        if name not in cache:
            _needs(name)
            with F.blas_threads(1):
                cache[name] = F.FIGURES[name].data(True, np.random.default_rng(0))
        return cache[name]

    return get


def test_registry():
    assert list(F.FIGURES) == list(KEY_COLUMNS)
    for name, spec in F.FIGURES.items():
        assert spec.name == name and name.isidentifier() and name == name.lower()
        assert spec.title and spec.description.endswith(".")
        assert callable(spec.data) and callable(spec.plot)
        assert spec.plot is getattr(plotting, f"plot_{name}")
        assert spec.data is getattr(F, f"make_{name}")


@pytest.mark.parametrize("name", list(KEY_COLUMNS))
def test_data_is_tidy_and_finite(frames, name):
    df = frames(name)
    assert isinstance(df, pd.DataFrame) and len(df) > 0
    rows = df
    if "n_valid" in df:  # quantiles of groups where every MDP was singular are NaN
        rows = df[df.n_valid > 0]
        assert len(rows) > 0
    for col in KEY_COLUMNS[name]:
        vals = rows[col].to_numpy(float)
        if name == "learning_dynamics" and col == "error_high":
            vals = vals[rows.target != "lowres"]
        assert np.isfinite(vals).all(), (name, col)


@pytest.mark.parametrize("name", list(KEY_COLUMNS))
def test_plot_is_labelled(frames, name):
    import matplotlib.pyplot as plt

    before = plt.get_fignums()
    fig = F.FIGURES[name].plot(frames(name))
    assert isinstance(fig, Figure)
    assert plt.get_fignums() == before  # no pyplot state
    axes = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]
    assert axes
    assert any(ax.get_xlabel() for ax in axes) or fig.get_supxlabel()
    assert any(ax.get_ylabel() for ax in axes)
    for ax in axes:
        ss = ax.get_subplotspec()
        edge = ss.is_first_row() or ss.is_last_row() or ss.is_first_col()
        if edge:  # panels inside a grid share the labels of the outer ones
            assert ax.get_title() or ax.get_xlabel() or ax.get_ylabel(), (name, ax)
        assert ax.has_data()
    if name != "heatmaps":  # every other figure draws several series
        assert fig.legends or any(ax.get_legend() is not None for ax in axes), name
    w, h = fig.get_size_inches()
    assert w == pytest.approx(6.4) and 3.5 <= h <= 6.5


def test_render_figures_writes_png_and_csv(tiny, tmp_path, capsys):
    paths = F.render_figures(tmp_path / "out", only="filter_response, orthogonality",
                             small=True)
    names = ["filter_response", "orthogonality"]
    assert paths == [tmp_path / "out" / f"{n}.{ext}" for n in names for ext in ("png", "csv")]
    for p in paths:
        assert p.stat().st_size > 0
    assert paths[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    df = read_csv(paths[1])
    expected = F.make_filter_response(True, np.random.default_rng(0))
    np.testing.assert_allclose(df.gain, expected.gain)
    # the CSV and the PNG record what produced them
    record = read_provenance(paths[1])
    assert record["fourier_sac"] == fs.__version__
    assert record["settings"]["figure"] == "filter_response" and record["settings"]["small"]
    from PIL import Image

    assert '"figure": "filter_response"' in Image.open(paths[0]).info["Description"]
    err = capsys.readouterr().err
    assert "[1/2] filter_response:" in err and "[2/2] orthogonality:" in err
    # always regenerated, and quiet on request
    again = F.render_figures(tmp_path / "out", only=["orthogonality"], small=True,
                             progress=False)
    assert again == paths[2:] and capsys.readouterr().err == ""


def test_render_figures_rejects_unknown_names(tmp_path):
    with pytest.raises(ValueError, match="unknown figure.*'nope'"):
        F.render_figures(tmp_path, only="nope,heatmaps")
    with pytest.raises(ValueError, match="at least one figure"):
        F.render_figures(tmp_path, only=" , ")


def test_same_seed_same_data(tiny):
    a = F.make_orthogonality(True, F._figure_rng(3, "orthogonality"))
    b = F.make_orthogonality(True, F._figure_rng(3, "orthogonality"))
    pd.testing.assert_frame_equal(a, b)


# ---------------------------------------------------------------- mathematics
def test_orthogonality_at_zero_high_band_content(frames):
    df = frames("orthogonality")
    zero = df[df.mix == 0]
    assert set(zero.density) == {"on-policy", "off-policy"}
    assert (zero.high_content < 1e-12).all()
    # the uniform policy: classic and band-limited fixed points coincide for any density
    assert (zero.max_diff < 1e-10).all()
    # and they differ once the policy has high-band content, about linearly in it
    sharp = df[df.mix == 1]
    assert (sharp.max_diff > 1e-6).all()
    small = df[(df.mix > 0) & (df.mix < 1e-3)]
    ratio = small.max_diff / small.high_content
    assert ratio.max() / ratio.min() < 10


def test_filter_dc_gains(frames):
    df = frames("filter_response")
    dc = df[df.omega == 0].set_index(["filter", "normalized", "source"]).gain
    for K in (2, 3, 4):
        for source in ("closed form", "grid"):
            assert dc[(f"sinc K={K}", True, source)] == pytest.approx(1.0, abs=1e-12)
    for source in ("closed form", "grid"):
        assert dc[("sinc K=2", False, source)] == pytest.approx(1 + 4 / np.pi, abs=1e-12)
        assert dc[("gaussian kernel", True, source)] == pytest.approx(1.0, abs=1e-9)
        assert dc[("ideal low-pass", True, source)] == pytest.approx(1.0, abs=1e-12)
    # the ideal low-pass keeps exactly the modes up to w_cutoff
    grid = df[(df["filter"] == "ideal low-pass") & (df.source == "grid") & df.normalized]
    w_cut = df.w_cutoff.iloc[0]
    np.testing.assert_allclose(grid.gain, (grid.omega <= w_cut + 1e-9).astype(float),
                               atol=1e-12)


def test_classic_coupling_is_local_on_policy(frames):
    """On-policy the classic Gamma^LH is block diagonal: Gamma_s = V_LL,s^-1 V_LH,s."""
    df = frames("heatmaps")
    sz = F.SIZES["heatmaps"]["tiny"]
    basis = F._basis(sz)
    L, H, S = basis.n_low, basis.n_high, sz["n_states"]
    mask = np.kron(np.eye(S), np.ones((L, H))).astype(bool)
    for T, g in df[df.matrix == "Gamma_LH classic"].groupby("temperature"):
        gamma = np.zeros((S * L, S * H))
        gamma[g.row, g.col] = g.value
        assert np.abs(gamma[~mask]).max() < 1e-10 * np.abs(gamma).max(), T
        v = df[(df.matrix == "V") & (df.temperature == T)]
        V = np.zeros((S * (L + H),) * 2)
        V[v.row, v.col] = v.value
        for s in range(S):
            lo = slice(s * L, (s + 1) * L)
            hi = slice(S * L + s * H, S * L + (s + 1) * H)
            np.testing.assert_allclose(gamma[lo, s * H:(s + 1) * H],
                                       np.linalg.solve(V[lo, lo], V[lo, hi]), atol=1e-9)


def test_error_entropy_on_policy_classic_is_the_projection(frames):
    df = frames("error_entropy")
    on = df[(df.density == "on-policy") & (df.n_valid == df.n_mdps)]
    best = on[on.target == "best"].set_index("temperature").error_q50
    classic = on[on.target == "classic"].set_index("temperature").error_q50
    np.testing.assert_allclose(classic, best.loc[classic.index], rtol=1e-6, atol=1e-12)


def test_coupling_dimension_columns_and_vanishing_coupling(frames):
    df = frames("coupling_dimension")
    quantiles = [f"{c}_q{q}" for c in ("entropy", "coupling_norm") for q in ("10", "50", "90")]
    assert list(df.columns) == ["dimension", "action_shape", "n_actions", "n_columns", "n_low",
                                "temperature", "density", "target", *quantiles, "n_mdps",
                                "n_valid", "n_singular", "uniform_coupling"]
    assert set(df.dimension) == {1, 2, 3} and set(df.action_shape) == {"64", "8x8", "4x4x4"}
    assert (df.n_actions == 64).all()  # one entropy scale for every d
    assert set(df.density) == {"on-policy", "replay"}
    assert set(df.target) == {"classic", "bandlimited"}
    # the box basis, cutoff 1 and max frequency 2 on every axis: 3^d low columns
    grids = df.groupby("dimension")[["n_low", "n_columns"]].first()
    assert grids.n_low.to_dict() == {1: 3, 2: 9, 3: 27}
    assert grids.n_columns.to_dict() == {1: 5, 2: 25, 3: 64}
    # at the uniform policy M_LH = 0 for both targets, whatever d and the density
    assert (df.uniform_coupling < 1e-12).all()
    # and the coupling fades as the policy approaches it, for every d, target and density
    for _, g in df[df.n_valid > 0].groupby(["dimension", "density", "target"]):
        g = g.sort_values("temperature")
        assert g.coupling_norm_q50.iloc[-1] < 0.1 * g.coupling_norm_q50.iloc[0]
        assert g.entropy_q50.iloc[-1] > 0.999


def test_filter_2d_responses(frames):
    df = frames("filter_2d")
    assert list(df.columns[:10]) == ["f1", "f2", "n_modes", "region", "separable", "tensor",
                                     "ideal", "separable_closed", "tensor_closed",
                                     "ideal_closed"]
    n, cut = int(df.n_actions.iloc[0]), int(df.cutoff.iloc[0])
    assert cut == fs.cutoff_from_std(float(df["std"].iloc[0]), "dft")
    assert len(df) == (n // 2 + 1) ** 2 and df.n_modes.sum() == n * n  # the complete basis
    assert df.column_spread.iloc[0] < 1e-12  # cos/sin columns of one vector: one gain
    # every tap on a grid point: the grid gains are the closed forms
    for name in ("separable", "tensor", "ideal"):
        np.testing.assert_allclose(df[name], df[f"{name}_closed"], rtol=0, atol=1e-12)
    # the box passes exactly the square max(f1, f2) <= cutoff
    np.testing.assert_array_equal(df.ideal_closed, (np.maximum(df.f1, df.f2) <= cut) * 1.0)
    # separable = mean of the axis responses, tensor = their product
    h = df[df.f2 == 0].set_index("f1").tensor
    np.testing.assert_allclose(df.separable, (h[df.f1].to_numpy() + h[df.f2].to_numpy()) / 2,
                               atol=1e-12)
    np.testing.assert_allclose(df.tensor, h[df.f1].to_numpy() * h[df.f2].to_numpy(),
                               atol=1e-12)
    # so the separable filter is no box: about 1/2 on the axis past the cutoff, where the
    # box has 0, and most of its output energy outside the box, nearly all in the cross
    first = df.iloc[0]
    assert first.leakage_ideal < 1e-24 and abs(first.axis_nyquist_ideal) < 1e-12
    assert first.axis_min_separable > 0.45 and first.axis_nyquist_separable > 0.45
    assert abs(first.axis_nyquist_tensor) < 0.05
    assert first.leakage_separable > 0.5 > 0.05 > first.leakage_tensor
    assert first.cross_share_separable > 0.95
    assert set(df.region) == {"box", "cross", "outside"}


def test_blas_threads_limits_inside_the_block():
    from threadpoolctl import threadpool_info, threadpool_limits

    def blas():
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    with threadpool_limits(limits=2, user_api="blas"):
        before = blas()
        with F.blas_threads(1):
            assert all(n == 1 for n in blas())
        assert blas() == before
