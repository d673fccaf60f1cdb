"""compare under switching.estimators = "both" (examples/both_loops.toml): Table II's h columns
are each loop's estimate over the whole run, said in the report and the text, with every
reason checked against its numbers; without the option they are the filtered true h over the
mode's samples."""

from pathlib import Path

import numpy as np
import pytest

from ism_robot import config
from ism_robot.comparison import format_comparison, run_comparison
from ism_robot.metrics import WHOLE_RUN_ESTIMATES, whole_run_estimates
from tests.test_explain import check_reasons

BOTH_LOOPS = Path(__file__).resolve().parents[1] / "examples" / "both_loops.toml"


def test_compare_with_both_loops_reads_the_h_columns_from_the_estimates_over_the_whole_run():
    scenario = config.load(BOTH_LOOPS).replace(horizon_s=0.5)
    assert scenario.switching.estimators == "both"
    report = run_comparison(scenario, engine="fast", keep_results=True)
    results = report["results"]
    assert report["h_columns"] == WHOLE_RUN_ESTIMATES
    sw = results["Sw"]
    assert np.count_nonzero(np.diff(sw["mode_flag"])) >= 1  # a switched run: the two columns come from two loops
    for j, row in enumerate(report["strategies"]["Sw"]["joints"]):
        for column, series in (("h_dec_rms", "h_hat_dec"), ("h_cen_rms", "h_hat_cen")):
            assert row[column] == pytest.approx(float(np.sqrt(np.mean(sw[series][:, j] ** 2))), rel=1e-12)
    for label, column in (("Dec", "h_dec_rms"), ("Cen", "h_cen_rms")):  # one loop throughout: its h_hat
        h = results[label]["h_hat"]
        ours = [row[column] for row in report["strategies"][label]["joints"]]
        assert ours == whole_run_estimates(results[label])[column]
        assert ours == pytest.approx(np.sqrt(np.mean(h * h, axis=0)).tolist(), rel=1e-12)
    entries = report["table_ii_entries"]
    assert len(entries) == 30
    check_reasons(entries)
    assert "h columns: the ISM estimates over the whole run" in format_comparison(report)
    plain = run_comparison(scenario.replace(**{"switching.estimators": "active"}), ("sw",), engine="fast")
    assert "h_columns" not in plain and "h columns:" not in format_comparison(plain)
    assert plain["strategies"]["Sw"]["joints"][0]["h_dec_rms"] != report["strategies"]["Sw"]["joints"][0]["h_dec_rms"]


def test_a_switched_run_of_the_active_loop_only_has_no_whole_run_estimate():
    report = run_comparison(config.from_dict({"horizon_s": 0.1}), ("sw",), engine="fast", keep_results=True)
    assert np.count_nonzero(np.diff(report["results"]["Sw"]["mode_flag"])) >= 1  # in each mode a part of the run
    assert whole_run_estimates(report["results"]["Sw"]) == {"h_dec_rms": None, "h_cen_rms": None}
