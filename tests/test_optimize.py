"""The optimizer of fit and tune: its search, its costs and penalties, and both commands (tiny budgets)."""


import numpy as np
import pytest

from ism_robot import InputError, Scenario, config, fit, optimize, paper
from ism_robot.cli import main
from ism_robot.errors import ComponentError, SimulationError

from .test_component_failures import plugin  # noqa: F401 (the fixture)
from .test_fit import as_joints


def test_a_log_parameter_is_searched_in_decades_and_bad_ranges_are_refused():
    p = optimize.Parameter("noise.q_std", 1e-8, 1e-4, log=True)
    assert p.bounds == pytest.approx((-8.0, -4.0)) and p.value(-6.0) == pytest.approx(1e-6)
    with pytest.raises(InputError, match="noise.q_std"):
        optimize.Parameter("noise.q_std", 0.0, 1.0, log=True)
    with pytest.raises(InputError, match="empty or infinite"):
        optimize.Parameter("switching.dwell_s", 0.2, 0.1)
    with pytest.raises(InputError, match="population"):
        optimize.Search((p,), population=1)


def test_cross_validation_holds_out_ten_of_the_thirty_entries():
    table = fit.entries(as_joints(paper.TABLE_II))
    fitted, scored = optimize.held_out(table)
    assert (len(fitted), len(scored)) == (20, 10)
    key = lambda e: (e["label"], e["joint"], e["column"])  # noqa: E731
    assert not {key(e) for e in fitted} & {key(e) for e in scored}


def test_the_search_runs_its_budget_and_returns_a_candidate_whose_cost_reproduces():
    base = Scenario(horizon_s=0.4)
    search = optimize.Search((optimize.Parameter("mode2.K_scale", 0.5, 4.0, log=True),), ("cen",), generations=1,
                             population=3, threads=1)
    seen = []

    def cost(metrics, scenario):
        value = float(np.mean([j.e_rms for j in metrics["Cen"].joints]))
        seen.append(value)
        return value, {"e": value}

    out = optimize.minimize(base, search, cost)
    assert out.evaluations == len(seen) == search.evaluations == 10  # scipy's population: at least 5
    assert out.cost == min(seen)
    assert list(out.values) == ["mode2.K_scale"] and 0.5 <= out.values["mode2.K_scale"] <= 4.0
    np.testing.assert_allclose(out.scenario.mode2.K, np.asarray(base.mode2.K) * out.values["mode2.K_scale"])
    again = optimize.run_candidates([out.scenario], ("cen",), threads=1)[0]
    assert cost(again, out.scenario)[0] == pytest.approx(out.cost, rel=1e-12)
    # The base scenario is among the candidates: the result is never worse than it.
    assert out.cost <= cost(optimize.run_candidates([base], ("cen",), threads=1)[0], base)[0]


def test_a_candidate_that_fails_a_check_pays_more_than_any_admissible_one():
    limit = [1424.0, 413.0, 39.0]
    kept = Scenario(horizon_s=0.5)
    lost = config.from_dict({"horizon_s": 0.5, "mode1": {"K": [1000.0, 500.0, 50.0]}})  # joint 3 loses sliding
    good, bad = (optimize.run_candidates([s], ("dec",), threads=1)[0] for s in (kept, lost))
    cost_good, detail_good = optimize.tuning_cost(good, kept, torque_limit=limit, strategy_label="Dec")
    cost_bad, detail_bad = optimize.tuning_cost(bad, lost, torque_limit=limit, strategy_label="Dec")
    assert detail_good["failed_checks"] == [] and cost_good < optimize.FAILED_CHECK_PENALTY
    assert any("sliding lost" in f for f in detail_bad["failed_checks"]) and detail_bad["penalty"] >= 1
    assert cost_bad >= optimize.FAILED_CHECK_PENALTY > cost_good
    # The cost is the stated sum of its terms, squashed.
    t = detail_good["terms"]
    J = t["tracking"] + t["torque"] + t["chattering"]
    assert detail_good["J"] == pytest.approx(J) and cost_good == pytest.approx(J / (1 + J))


def test_one_joints_k_scale_multiplies_that_joint_only():
    base = Scenario()
    s = optimize.candidate_scenario(base, {"mode1.K_scale[2]": 2.0, "mode2.K_scale": 3.0})
    assert list(s.mode1.K) == [1000.0, 500.0, 1000.0] and list(s.mode2.K) == [6.0, 6.0, 6.0]
    with pytest.raises(InputError, match="3 joints"):
        optimize.candidate_scenario(base, {"mode1.K_scale[3]": 2.0})


def test_a_horizon_within_the_reaching_phase_is_never_an_admissible_fit():
    base = Scenario(horizon_s=0.2)
    metrics = optimize.run_candidates([base], ("sw", "dec", "cen"), threads=1)[0]
    cost, detail = optimize.table_ii_cost(metrics, base)
    assert len(detail["failed_checks"]) == 3 and cost >= 3 * optimize.FAILED_CHECK_PENALTY
    assert all("no sample after the reaching phase" in f for f in detail["failed_checks"])
    assert detail["counts_fitted"]["entries"] == 20 and detail["counts_held_out"]["entries"] == 10


def test_fit_prints_the_fitted_and_the_held_out_distances(tmp_path, capsys):
    out = tmp_path / "fitted.toml"
    code = main(["fit", "--horizon", "0.4", "--generations", "0", "--population", "2", "--threads", "1",
                 "--no-progress", "--out", str(out)])
    text = capsys.readouterr().out
    assert "optimizer: cost" in text and "after 14 evaluations" in text  # 2 x 7 settings, no generation after
    assert "Table II fitted on: 20 entries" in text and "Table II scored on (held out): 10 entries" in text
    assert code in (0, 1) and ("every run admissible" in text) == (code == 0)
    fitted = config.load(out)
    assert fitted.horizon_s == 0.4 and "# fitted by ism-robot fit" in out.read_text()


def test_a_start_on_a_bound_of_its_range_is_searched():
    """The tuner's dwell starts at its lower bound; scipy checks the start after scaling it into
    [0, 1], where log10(0.02008) on the bound rounds to -1.1e-16 (it raised, a traceback for tune)."""
    base = Scenario(horizon_s=0.4).replace(**{"switching.dwell_s": 0.02008})
    search = optimize.Search((optimize.Parameter("switching.dwell_s", 0.02008, 6 * 0.02008, log=True),), ("cen",),
                             generations=0, population=2, threads=1)
    out = optimize.minimize(base, search, lambda metrics, scenario: (0.0, {}))
    assert out.evaluations == 5 and 0.02008 <= out.values["switching.dwell_s"] <= 6 * 0.02008


def test_tune_writes_a_scenario_compare_takes(tmp_path, capsys):
    base = tmp_path / "short.toml"
    base.write_text("horizon_s = 0.5\n")
    out = tmp_path / "tuned.toml"
    code = main(["tune", "--config", str(base), "--generations", "1", "--population", "2", "--threads", "1",
                 "--strategies", "sw", "--start", "scenario", "--no-progress", "--out", str(out)])
    text = capsys.readouterr().out
    assert "optimizer: cost" in text and "after 28 evaluations" in text  # 2 x 7 parameters, twice
    assert "cost = J / (1 + J) + penalty" in text and "1 x tracking" in text and code in (0, 1)
    tuned = config.load(out)
    assert tuned.horizon_s == 0.5
    assert main(["compare", "--config", str(out), "--strategies", "sw", "--no-progress"]) == 0
    assert "Sw:" in capsys.readouterr().out


@pytest.mark.parametrize("argv, culprit", [
    (["tune", "--generations", "-1", "--out", "x.toml"], "--generations"),
    (["tune", "--population", "1", "--out", "x.toml"], "--population"),
    (["tune", "--torque-weight", "nan", "--out", "x.toml"], "--torque-weight"),
    (["tune", "--strategies", "dec", "--out", "x.toml", "--horizon", "0.1", "--generations", "0",
      "--population", "2"], "'sw'"),
    (["fit", "--threads", "0"], "--threads"),
    (["fit", "--robot", "ur5", "--generations", "0", "--population", "2"], "'ur5_move'"),
])
def test_bad_search_arguments_exit_2_naming_the_culprit(argv, culprit, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert culprit in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.toml").exists()


def test_a_search_whose_every_candidate_diverges_says_so():
    """A diverged candidate is never the outcome (it was, and fit then failed on its missing cost detail)."""
    base = Scenario(horizon_s=0.02).replace(**{"initial.dq": [1e12, 0.0, 0.0], "mode1.mu_s": 0.05})
    search = optimize.Search((optimize.Parameter("mode1.K_scale", 0.5, 4.0, log=True),), ("sw",), generations=0,
                             population=2, threads=1)
    with pytest.raises(SimulationError, match="every candidate of the search diverged"):
        optimize.minimize(base, search, lambda metrics, scenario: (0.0, {}))


@pytest.mark.usefixtures("plugin")
def test_a_failing_component_stops_the_search_by_name():
    """Not scored as a diverged candidate (fit then went on with every candidate at the diverged cost)."""
    search = optimize.Search((optimize.Parameter("mode1.K_scale", 0.5, 4.0, log=True),), ("sw_failing",),
                             generations=0, population=2, threads=1)
    with pytest.raises(ComponentError, match="Mode 1's reaching law 'failing_law' failed at t = 0.005 s"):
        optimize.minimize(Scenario(horizon_s=0.02), search, lambda metrics, scenario: (0.0, {}))


@pytest.mark.usefixtures("plugin")
def test_a_component_refused_in_the_search_is_the_error_a_run_gives():
    """Not scipy's RuntimeError about its map-like callable, a traceback in fit and tune (review):
    scipy turns a ValueError, which an InputError is, into its own."""
    search = optimize.Search((optimize.Parameter("mode1.K_scale", 0.5, 4.0, log=True),), ("sw_pylaw",),
                             generations=0, population=2, threads=1)
    with pytest.raises(InputError, match="reaching law 'python_law' is not a compiled function"):
        optimize.minimize(Scenario(horizon_s=0.02), search, lambda metrics, scenario: (0.0, {}))
