"""The readings of the paper: declared once, each a scenario, and the table computed by running them."""

import json
from pathlib import Path

import pytest

from ism_robot import Scenario, config, readings
from ism_robot.comparison import run_comparison
from ism_robot.errors import InputError

from .test_cli import cli

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.parametrize("r", [r for r in readings.READINGS if r.example], ids=lambda r: r.name)
def test_the_shipped_example_files_are_their_readings(r):
    assert config.load(EXAMPLES.parent / r.example) == readings.scenario_of(r)


def test_every_reading_is_a_scenario_with_its_source_and_builds_on_a_declared_reading():
    for r in readings.READINGS:
        assert r.what and r.source, r.name
        assert not r.based_on or readings.BY_NAME[r.based_on].name == r.based_on
        s = readings.scenario_of(r, horizon_s=0.5, seed=3)
        assert s.horizon_s == 0.5 and s.seed == 3 and s.name == "paper"  # Table II is set beside it
    assert readings.all_changes(readings.reading("gravity_compensated"))["actuator.name"] == "saturation"
    with pytest.raises(InputError, match="unknown reading 'nope'; known: today"):
        readings.reading("nope")


def test_a_table_ii_reading_other_than_the_scenarios_is_refused_by_key():
    with pytest.raises(InputError, match="table_ii.tau_rms"):
        Scenario().replace(**{"table_ii.tau_rms": "after_1ms"})
    with pytest.raises(InputError, match="table_ii.h_columns"):
        Scenario().replace(**{"table_ii.h_columns": "raw"})


@pytest.fixture(scope="module")
def short_table():
    return readings.readings_table(["today", "tau_after_10ms", "h_from_estimate", "saturated"], horizon_s=0.5)


def test_reporting_readings_share_their_runs_and_read_the_column_they_say(short_table, monkeypatch):
    rows = {r["name"]: r for r in short_table["readings"]}
    assert list(rows) == ["today", "saturated", "tau_after_10ms", "h_from_estimate"]  # the declared order
    # The same entries as compare on the same scenario, read as the reading says.
    for name in rows:
        report = run_comparison(readings.scenario_of(readings.reading(name), horizon_s=0.5), engine="fast")
        assert rows[name]["counts"] == report["table_ii_counts"]
        assert rows[name]["distance"] == pytest.approx(report["table_ii_distance"], rel=1e-12)
    report = run_comparison(readings.scenario_of(readings.reading("tau_after_10ms"), horizon_s=0.5), engine="fast")
    tau = [e for e in report["table_ii_entries"] if e["column"] == "tau_rms"]
    for e in tau:
        metric = report["strategies"][e["label"]]["joints"][e["joint"] - 1]
        assert e["ours"] == metric["tau_rms_after_10ms"] != metric["tau_rms"]
        assert e.get("reason", {}).get("kind") != "first_sample_floor"  # a floor of the RMS from t0 only
    # Only the runs that differ are run: three readings on today's runs make one comparison.
    import ism_robot.comparison as comparison

    calls = []
    original = comparison.run_comparison

    def counting(scenario, *args, **kwargs):
        calls.append(scenario)
        return original(scenario, *args, **kwargs)

    monkeypatch.setattr(comparison, "run_comparison", counting)
    readings.readings_table(["today", "tau_after_10ms", "h_from_estimate"], horizon_s=0.2)
    assert len(calls) == 1


def test_admissible_is_every_runs_checks_and_the_best_is_chosen_among_admissible(short_table):
    for row in short_table["readings"]:
        assert row["admissible"] == (not row["inadmissible"])
        assert row["counts"]["entries"] == 30
    rows = [dict(r) for r in short_table["readings"]]
    best = readings.best_admissible(rows)
    assert best == max((r for r in rows if r["admissible"]),
                       key=lambda r: (r["counts"]["within_2x"], -r["distance"]))["name"]
    for r in rows:  # the best of admissible readings only: none admissible, no best
        r["admissible"] = False
    assert readings.best_admissible(rows) is None
    rows[0]["admissible"], rows[0]["counts"] = True, {**rows[0]["counts"], "within_2x": 0}
    assert readings.best_admissible(rows) == rows[0]["name"]


def test_a_toggling_reading_is_not_admissible():
    from .test_metrics_records import metrics_with

    scenario = config.to_dict(Scenario())
    dwell = scenario["switching"]["dwell_s"]
    sw = metrics_with(switch_times_s=[1.0 + k * dwell for k in range(4)],  # three at the first chance
                      estimator_rel_error={"mode1": 0.01, "mode2": 0.4},
                      sigma_band_ratio={"mode1": [0.5] * 3, "mode2": [0.5] * 3})
    report = {"config": scenario, "strategies": {"Sw": {**sw.to_json(), "checks": {}}}}
    why = readings.admissibility(report)
    assert why == ["Sw: the rule toggled 3 time(s); mode2 estimator 40 % off"]


def test_readings_command_prints_the_table_and_writes_json_and_judges_no_run_without_data(tmp_path):
    out = tmp_path / "readings.json"
    proc = cli("readings", "--only", "today,tau_after_10ms", "--horizon", "0.3", "--json", str(out), "--no-progress")
    assert proc.returncode == 0, proc.stderr
    assert "today: " in proc.stdout and "tau_after_10ms" in proc.stdout
    # 0.3 s is within the reaching phase: nothing is judged, so no reading passes as admissible.
    assert "admissible: no: Sw: not judged" in proc.stdout and "no reading is admissible" in proc.stdout
    table = json.loads(out.read_text())
    assert [r["name"] for r in table["readings"]] == ["today", "tau_after_10ms"] and table["horizon_s"] == 0.3
    assert table["readings"][1]["changes"] == {"table_ii.tau_rms": "after_10ms"}
    proc = cli("readings", "--only", "today,nope", "--json", str(tmp_path / "x.json"))
    assert proc.returncode == 2 and "unknown reading 'nope'" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "x.json").exists()
