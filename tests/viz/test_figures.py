"""Every figure renders (Agg), is written as PNG and SVG, and is not blank."""

import matplotlib

matplotlib.use("Agg")

import re

import numpy as np
import pytest
from matplotlib.image import imread

from ism_robot import InputError, simulate
from ism_robot.viz import figures


@pytest.fixture(scope="module")
def runs(short_setup):
    return {label: simulate(short_setup, name) for label, name in (("Sw", "sw"), ("Dec", "dec"), ("Cen", "cen"))}


def test_every_figure_is_written_and_not_blank(runs, tmp_path):
    written = figures.write_all(runs, tmp_path)
    names = {p.name for p in written}
    for stem in ("fig2_overview", "fig3_sliding", "fig4_joints", "comparison", "estimator"):
        assert {f"{stem}.png", f"{stem}.svg"} <= names
    for path in written:
        assert path.stat().st_size > 10_000, path
        if path.suffix == ".png":
            pixels = imread(path)[..., :3]
            # Not blank: a good share of the canvas is ink, and it is not one flat colour.
            ink = np.mean(np.any(pixels < 0.9, axis=-1))
            assert ink > 0.03, (path, ink)
            assert pixels.std() > 0.05
        else:
            assert "<svg" in path.read_text()[:500]


def test_plot_functions_return_figures_without_showing(runs, monkeypatch):
    import matplotlib.pyplot as plt

    monkeypatch.setattr(plt, "show", lambda *a, **k: pytest.fail("plt.show() was called"))
    fig = figures.fig2_overview(runs["Sw"])
    assert len(fig.axes) >= 4
    assert plt.get_fignums() == []  # made outside pyplot: nothing left open


def test_envelope_keeps_the_extremes():
    t = np.arange(100_000) * 1e-4
    y = np.sin(t) + (np.arange(t.size) % 2) * 0.5  # chattering on a slow signal
    td, yd = figures.envelope(t, y, max_points=1000)
    assert td.size == 1000
    assert yd.max() == pytest.approx(y.max()) and yd.min() == pytest.approx(y.min())


def test_missing_folder_is_named(runs, tmp_path):
    with pytest.raises(InputError, match="nowhere"):
        figures.write_all(runs, tmp_path / "nowhere")


def test_figures_and_replay_of_another_robot(tmp_path):
    """Other robots: as many panels as joints, and the replay finds their meshes offline."""
    from ism_robot import build
    from ism_robot.scenarios import for_robot
    from ism_robot.viz.replay import write_replay_html

    setup = build(for_robot("double_pendulum").replace(horizon_s=0.1))
    runs = {name: simulate(setup, name, engine="fast") for name in ("sw", "dec", "cen")}
    written = figures.write_all(runs, tmp_path, formats=("png",))
    assert len(written) == 5
    assert len(figures.fig3_sliding(runs["sw"]).axes) == 2
    page = write_replay_html(runs["sw"], tmp_path / "dp.html")
    assert page.stat().st_size > 100_000


UNIT = re.compile(r"\[[^\[\]]+\]")  # a unit in brackets: [s], [rad], [N m], [rad/s$^2$], [-]


def _unlabelled_axes(fig) -> list[str]:
    """Every axis (insets included) without an x and y label carrying a unit in brackets."""
    problems = []
    for ax in fig.axes:
        for which, label in (("x", ax.get_xlabel()), ("y", ax.get_ylabel())):
            if not label.strip():
                problems.append(f"{ax.get_title() or ax}: no {which} label")
            elif not UNIT.search(label):
                problems.append(f"{ax.get_title() or ax}: {which} label '{label}' has no [unit]")
    return problems


def test_every_axis_has_labels_with_units(runs):
    single = figures.fig2_overview(runs["Dec"])  # no switching block: no index panels
    made = {
        "fig2 (Sw)": figures.fig2_overview(runs["Sw"]),
        "fig2 (Dec)": single,
        "fig3": figures.fig3_sliding(runs["Sw"]),
        "fig4": figures.fig4_joints(runs["Sw"]),
        "comparison": figures.comparison(runs),
        "estimator": figures.estimator(runs["Sw"]),
        "estimator (Cen)": figures.estimator(runs["Cen"]),
    }
    problems = {name: _unlabelled_axes(fig) for name, fig in made.items()}
    assert not any(problems.values()), {k: v for k, v in problems.items() if v}
    # One quantity per axis: no twin axes (a twin shares the x axis with another axis of the figure).
    for name, fig in made.items():
        for ax in fig.axes:
            twins = [other for other in ax.get_shared_x_axes().get_siblings(ax) if other is not ax
                     and other.get_position().bounds == ax.get_position().bounds]
            assert not twins, f"{name}: twin axes"
    # A strategy that never switches gets no (empty) index panel.
    assert not any("p_{sw}" in ax.get_ylabel() for ax in single.axes)
    assert any("no switching block" in ax.get_title(loc="left") for ax in single.axes)


def test_sigma_over_band_is_below_one_while_sliding(runs):
    r = runs["Sw"]
    ratio = figures.sigma_over_band(r)
    assert ratio.shape == r["Sigma"].shape
    late = r["t"] >= r.scenario["checks"]["reaching_s"]
    if late.any():
        assert np.nanmax(ratio[late]) < 1.0


def test_running_mean_removes_chattering_and_restarts_at_switches(runs):
    r = runs["Sw"]
    chatter = np.where(np.arange(r.n_samples) % 2, 1.0, -1.0) + 3.0
    mean = figures.running_mean(r, chatter, 0.01, passes=2)
    inner = slice(400, -400)
    assert np.allclose(mean[inner], 3.0, atol=0.02)
    step = np.where(r["mode_flag"] == 1, 0.0, 5.0)  # constant per mode: a mean that mixes modes would blur it
    assert np.array_equal(figures.running_mean(r, step, 0.01), step)
