"""The sweep plots take a raw ``coupling_sweep`` table and aggregate it over the seeds."""

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import fourier_sac as fs  # noqa: E402
from fourier_sac import plotting  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::fourier_sac.IllConditionedWarning")

SEEDS = [0, 1, 2]


def _garnet(seed):
    return fs.garnet(8, 16, 3, rng=seed)


@pytest.fixture(scope="module")
def raw_sweep():
    df = fs.coupling_sweep(_garnet, fs.FourierBasis(16, 2, 5), temperatures=[0.1, 0.5, 2.0],
                           seeds=SEEDS, density=["on-policy", "replay"], progress=False,
                           workers=1)
    assert df.seed.nunique() == len(SEEDS)
    assert (df.groupby(["value", "density", "target"]).size() == len(SEEDS)).all()
    return df


def _line(ax, label):
    (line,) = [ln for ln in ax.get_lines() if ln.get_label() == label]
    return line


def _medians(df, column):
    """Median over seeds per grid value, ordered by the median entropy (the x axis)."""
    med = df.groupby("value")[["entropy", column]].median().sort_values("entropy")
    return med.entropy.to_numpy(), med[column].to_numpy()


def test_coupling_entropy_plots_the_median_over_seeds(raw_sweep, tmp_path):
    fig = plotting.plot_coupling_entropy(raw_sweep)
    fig.savefig(tmp_path / "coupling.png")
    assert (tmp_path / "coupling.png").stat().st_size > 0
    panels = dict(zip(["on-policy", "replay"], fig.axes[:2], strict=True))
    for dens, ax in panels.items():
        for target, label in (("classic", "classic"), ("bandlimited", "band-limited")):
            sub = raw_sweep[(raw_sweep.density == dens) & (raw_sweep.target == target)]
            x, y = _medians(sub, "coupling_norm")
            line = _line(ax, label)
            np.testing.assert_allclose(line.get_xdata(), x, rtol=1e-12)
            np.testing.assert_allclose(line.get_ydata(), y, rtol=1e-12)
    assert f"over {len(SEEDS)} Garnet MDPs" in fig.texts[0].get_text()


def test_error_entropy_and_attenuation_from_a_raw_sweep(raw_sweep, tmp_path):
    fig = plotting.plot_error_entropy(raw_sweep)
    fig.savefig(tmp_path / "error.png")
    on = raw_sweep[raw_sweep.density == "on-policy"]
    x, y = _medians(on[on.target == "classic"], "error")
    np.testing.assert_allclose(_line(fig.axes[0], "classic").get_ydata(), y, rtol=1e-12)
    best = on.groupby("value")[["entropy", "best_error"]].median().sort_values("entropy")
    best_line = _line(fig.axes[0], plotting._label("best"))
    np.testing.assert_allclose(best_line.get_ydata(), best.best_error, rtol=1e-12)

    fig = plotting.plot_attenuation(raw_sweep)
    fig.savefig(tmp_path / "attenuation.png")
    classic = on[on.target == "classic"].assign(ratio=lambda d: d.v_lh_norm / d.delta_lh_norm)
    x, y = _medians(classic, "ratio")
    np.testing.assert_allclose(_line(fig.axes[1], "on-policy").get_ydata(), y, rtol=1e-12)


def test_aggregated_tables_are_plotted_as_given(raw_sweep):
    """An already aggregated table (the figures' form) is not aggregated again."""
    table = plotting.sweep_quantiles(raw_sweep, ["value", "density", "target"],
                                     ["entropy", "coupling_norm"])
    assert set(table.n_mdps) == {len(SEEDS)}
    a = plotting.plot_coupling_entropy(table)
    b = plotting.plot_coupling_entropy(raw_sweep)
    for ax_a, ax_b in zip(a.axes, b.axes, strict=True):
        for la, lb in zip(ax_a.get_lines(), ax_b.get_lines(), strict=True):
            np.testing.assert_array_equal(la.get_ydata(), lb.get_ydata())
