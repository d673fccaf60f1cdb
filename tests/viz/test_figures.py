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


# --- Figures to reuse: into your figure, a window, a joint subset, a style ---------------------

def test_a_figure_draws_into_a_subfigure_of_yours_with_a_window_and_joints(runs):
    from matplotlib.figure import Figure

    mine = Figure(figsize=(16, 8), layout="constrained")
    left, right = mine.subfigures(1, 2)
    assert figures.fig3_sliding(runs["Sw"], fig=left, window=(0.05, 0.2), joints=[1, 3]) is left
    assert figures.estimator(runs["Sw"], fig=right, joints=[2]) is right
    sliding = [ax for ax in left.axes if ax.get_ylabel()]
    assert [ax.get_ylabel() for ax in sliding] == [r"$|\Sigma_1|$ / band [-]", r"$|\Sigma_3|$ / band [-]"]
    assert sliding[0].get_xlim() == pytest.approx((0.05, 0.2), abs=runs["Sw"].sample_time)
    assert all(ax.get_ylabel().endswith(",2}$ [rad/s$^2$]") for ax in right.axes)
    assert not mine.legends and left.legends  # the legend goes with the subfigure it belongs to


def test_the_tool_path_draws_on_an_axis_of_yours(runs):
    from matplotlib.figure import Figure

    fig = Figure()
    ax = fig.add_subplot(2, 2, 3)
    assert figures.tool_path(runs["Sw"], ax=ax) is fig
    assert ax.get_xlabel() == "x [m]" and len(ax.get_lines()) == 5 and len(fig.axes) == 1


def test_a_window_cuts_the_run_and_the_estimator_keeps_the_filter_s_past(runs):
    r = runs["Sw"]
    part = figures.windowed(r, (0.1, 0.2))
    assert part["t"][0] >= 0.1 and part["t"][-1] <= 0.2 and part.n_samples == pytest.approx(0.1 / r.sample_time, abs=2)
    assert all(0.1 <= s <= 0.2 for s in part.facts["switch_times_s"])
    fig = figures.estimator(r, window=(0.1, 0.2))
    whole = figures.filtered_true_h(r)
    start = int(np.searchsorted(r["t"], part["t"][0]))
    drawn = [line for line in fig.axes[0].get_lines() if line.get_label().startswith("true h through")][0]
    inside = r["mode_flag"][start:start + part.n_samples] == int(r["mode_flag"][start])
    assert np.nanmax(np.abs(drawn.get_ydata())) <= np.nanmax(np.abs(whole[start:start + part.n_samples, 0])) + 1e-12
    assert inside.any()
    for bad, needle in (((0.2, 0.1), "holds no stretch"), ((5.0, 6.0), "holds no stretch"), ("soon", "two times")):
        with pytest.raises(InputError, match=needle):
            figures.fig2_overview(r, window=bad)
    with pytest.raises(InputError, match=r"among 1\.\.3"):
        figures.fig4_joints(r, joints=[0, 4])


def test_the_paper_style_is_a_paper_s_text_width_with_print_sized_fonts(runs):
    fig = figures.fig4_joints(runs["Sw"], style="paper", joints=[1, 2, 3])
    width, _ = fig.get_size_inches()
    assert 6.5 <= width <= 7.5  # a two-column paper's text width
    sizes = {t.get_fontsize() for ax in fig.axes for t in ax.get_yticklabels() + [ax.yaxis.label]}
    assert min(sizes) >= 6.5 and max(sizes) <= 9  # 7-8 pt: readable printed at that width
    screen = figures.fig4_joints(runs["Sw"])
    assert min(t.get_fontsize() for ax in screen.axes for t in ax.get_yticklabels()) >= 9
    with pytest.raises(InputError, match="style"):
        figures.fig3_sliding(runs["Sw"], style="poster")
    own = figures.fig3_sliding(runs["Sw"], style={"font.size": 13, "axes.labelsize": 13})
    assert own.axes[0].yaxis.label.get_fontsize() == 13


def test_every_strategy_gets_its_own_colour_however_many():
    colours = figures.strategy_colours(["Sw", "Dec", "Cen", "sw_pr", "Sw-BL"] + [f"plugin{i}" for i in range(20)])
    assert colours["Sw"] == "black" and colours["Dec"] == "tab:orange" and colours["Cen"] == "tab:blue"
    assert len(set(colours.values())) == len(colours) == 25  # a plug-in never takes Cen's (or anyone's) colour
    assert figures.strategy_colours(["sw_pr"])["sw_pr"] not in figures.PAPER_COLOURS.values()


def test_a_plug_in_strategy_is_drawn_in_a_colour_of_its_own(runs):
    fig = figures.comparison({"Sw": runs["Sw"], "Cen": runs["Cen"], "sw_pr": runs["Dec"]})
    colour = {line.get_label(): line.get_color() for line in fig.axes[0].get_lines()}
    assert len(set(colour.values())) == 3 and colour["Cen"] == "tab:blue"


def test_many_joints_wrap_into_rows_of_three(tmp_path):
    from ism_robot import build
    from ism_robot.scenarios import for_robot

    r = simulate(build(for_robot("ur5").replace(horizon_s=0.05)), "sw", engine="fast")
    fig = figures.fig4_joints(r)
    titled = [ax for ax in fig.axes if ax.get_title().startswith("joint ")]
    columns = {round(ax.get_position().x0, 3) for ax in titled}
    rows = {round(ax.get_position().y0, 3) for ax in titled}
    assert len(titled) == 6 and len(columns) == 3 and len(rows) == 2  # a grid, not a row of six
    width, height = fig.get_size_inches()
    assert width < 15 and height > width  # the UR5's Fig. 4 was 3036 px wide in one row


def test_fig4_draws_the_chattering_accelerations_as_lines_not_fills(runs):
    fig = figures.fig4_joints(runs["Sw"])
    accel = [ax for ax in fig.axes if "ddot q" in ax.get_ylabel()]
    assert len(accel) == 6
    for ax in accel:
        assert not ax.collections  # no min-max fill over the axis
        widths = sorted(line.get_linewidth() for line in ax.get_lines())
        assert widths[0] < 0.5 and widths[-1] >= 1.0  # a thin envelope under the running mean


def test_write_all_takes_the_same_options_and_refuses_bad_ones_before_drawing(runs, tmp_path):
    said = []
    written = figures.write_all(runs, tmp_path, formats=("png",), window=(0.0, 0.2), joints=[2], style="paper",
                                echo=said.append)
    assert said == [f"drawing {name} ({i} of 5)" for i, name in enumerate(figures.FIGURES, 1)]
    assert len(written) == 5
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError, match=r"among 1\.\.3"):
        figures.write_all(runs, empty, joints=[7])
    assert list(empty.iterdir()) == []


def test_the_estimator_figure_draws_both_estimates_over_the_whole_run_when_both_loops_run(short_setup):
    both = simulate(short_setup.scenario.replace(**{"switching.estimators": "both"}), "sw")
    window = (0.0, 0.07)  # the first switch (0.06 s) inside, and fewer samples than pixel buckets: drawn as they are
    part = figures.windowed(both, window)
    flag = part["mode_flag"]
    assert (flag == 1).any() and (flag == -1).any() and part.n_samples <= 1500
    fig = figures.estimator(both, window=window, joints=[1])
    axes = fig.axes
    assert [ax.get_title() for ax in axes[:2]] == [figures.MODE_NAMES[1], figures.MODE_NAMES[-1]]
    for ax, mode, series in ((axes[0], 1, "h_hat_dec"), (axes[1], -1, "h_hat_cen")):
        idle = [line for line in ax.get_lines() if line.get_label().startswith("ĥ while its loop runs inactive")]
        assert idle, ax.get_title()
        drawn = np.asarray(idle[0].get_ydata(), dtype=float)
        # Where the mode is not active, the line is that loop's estimate; where it is, nothing.
        np.testing.assert_array_equal(drawn[flag != mode], part[series][flag != mode, 0])
        assert np.all(np.isnan(drawn[flag == mode]))
    plain = figures.estimator(simulate(short_setup, "dec"), joints=[1])
    assert len(plain.axes) == 1  # one loop, one column, as before


def test_a_run_without_the_facts_a_figure_needs_is_named(runs):
    from ism_robot.results import Result

    sw = runs["Sw"]
    bare = Result(sw.strategy, sw.series, sw.scenario, sw.seed, sw.versions, facts={})  # built by hand
    for draw in (figures.fig2_overview, figures.fig3_sliding):
        with pytest.raises(InputError, match="the run of strategy 'sw' has no fact '(switch_times_s|sliding_band)'"):
            draw(bare)
    with pytest.raises(InputError, match="has no fact 'gear_ratio'"):
        figures.comparison({"Sw": Result(sw.strategy, sw.series, sw.scenario, sw.seed, sw.versions,
                                               facts={k: v for k, v in sw.facts.items() if k != "gear_ratio"})})


def test_limits_of_huge_equal_values_are_set_without_a_warning():
    # A diverged run's partial result holds torques of 1e209: a span of 1e-12 is nothing there.
    import warnings

    from matplotlib.figure import Figure

    ax = Figure().subplots()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        figures._robust_limits(ax, [np.full(10, 1e209)], "N m")
    low, high = ax.get_ylim()
    assert low < 1e209 < high
