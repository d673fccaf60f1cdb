"""The metrics as a typed record: its JSON (what ``compare --json`` stores), read back, and its
flat row (what a campaign's table stores)."""

import json
from dataclasses import replace

import numpy as np
import pytest

from ism_robot import Scenario, build
from ism_robot._io import strict_json
from ism_robot.metrics import JOINT_METRICS, JointMetrics, Metrics, ReachingPhase, summarize

from .test_metrics import make_result

KEYS = ["joints", "switch_times_s", "n_switches", "mode1_share", "peak_abs_tau", "max_abs_sigma_int",
        "estimator_rel_error", "estimator_rel_error_raw", "estimator_rel_error_per_joint",
        "estimator_rel_error_reaching", "tau_total_variation_per_s", "share_over_torque_limit", "sigma_band_ratio",
        "sup_abs_filtered_h", "controller_us_per_step", "wall_s", "sigma_band_ratio_from_t0", "reaching_phase",
        "sliding_band", "band_noise"]
"""The keys of a strategy's metrics in ``compare --json``, in their order (before the record, the same)."""


def metrics_with(**values) -> Metrics:
    """The metrics of a made-up run of 3 joints, passing every check, with ``values`` in place of
    the made-up ones (``n_switches``: that of ``switch_times_s`` unless given)."""
    joint = JointMetrics(e_rms=1e-3, tau_rms=100.0, h_dec_rms=50.0, h_cen_rms=1.0, tau_rms_after_10ms=90.0,
                         h_dec_raw_rms=60.0, h_cen_raw_rms=2.0, h_dec_hat_rms=49.0, h_cen_hat_rms=1.1)
    made = dict(joints=[joint] * 3, switch_times_s=[], mode1_share=0.5, peak_abs_tau=[3000.0, 500.0, 100.0],
                max_abs_sigma_int=[1.0] * 3, estimator_rel_error={"mode1": 0.01, "mode2": 0.02},
                estimator_rel_error_raw={"mode1": 0.5, "mode2": 0.6},
                estimator_rel_error_per_joint={"mode1": [0.01] * 3, "mode2": [0.02] * 3},
                estimator_rel_error_reaching=0.3, tau_total_variation_per_s=[1e4] * 3,
                share_over_torque_limit=[0.0] * 3, sigma_band_ratio={"mode1": [0.5] * 3, "mode2": [0.5] * 3},
                sup_abs_filtered_h={"mode1": [10.0] * 3, "mode2": [0.1] * 3},
                controller_us_per_step={"mode1": None, "mode2": None}, wall_s=1.0)
    made.update(values)
    made.setdefault("n_switches", len(made["switch_times_s"]))
    return Metrics(**made)


@pytest.fixture(scope="module")
def full():
    """The metrics of a hand-made full result of both modes, with its band (so with the reaching phase)."""
    flag = np.array([1] * 200 + [-1] * 200)
    r = make_result(flag, np.full((400, 3), 2.0), tau=np.tile([3.0, -4.0, 0.5], (400, 1)), reaching_s=0.05)
    r.facts.update(switch_times_s=[0.2], wall_s=0.5, sliding_band=[[0.1] * 3, [1e-3] * 3],
                   sliding_band_noise=[[0.01] * 3, [1e-4] * 3])
    r.series["Sigma"][:20] = 0.5  # out of the band during the reaching phase
    return summarize(r)


def test_the_json_has_the_keys_and_values_of_the_record(full):
    j = full.to_json()
    assert list(j) == KEYS
    assert [list(row) for row in j["joints"]] == [list(JOINT_METRICS)] * 3
    assert j["joints"][1]["tau_rms"] == full.joints[1].tau_rms == pytest.approx(4.0)
    assert j["reaching_phase"] == {"duration_s": full.reaching_phase.duration_s,
                                   "peak_band_ratio": full.reaching_phase.peak_band_ratio}
    assert full.reaching_phase.duration_s == pytest.approx([0.02] * 3)
    assert j["sliding_band"] == {"mode1": [0.1] * 3, "mode2": [1e-3] * 3}
    assert j["band_noise"] == {"mode1": [0.01] * 3, "mode2": [1e-4] * 3}
    assert j["switch_times_s"] == [0.2] and j["n_switches"] == 1 and j["wall_s"] == 0.5
    assert j["mode1_share"] == 0.5 and j["estimator_rel_error"] == full.estimator_rel_error
    assert set(j["sigma_band_ratio_from_t0"]) == {"mode1", "mode2"}


def test_the_json_reads_back_as_the_same_record(full):
    j = full.to_json()
    assert Metrics.from_json(j) == full
    assert Metrics.from_json(json.loads(strict_json(j))) == full  # through the JSON text, as stored
    assert isinstance(Metrics.from_json(j).reaching_phase, ReachingPhase)
    assert Metrics.from_json({**j, "checks": {"toggles": 0}}) == full  # a comparison entry: its checks left out
    with pytest.raises(KeyError, match="band_noise"):
        Metrics.from_json({k: v for k, v in j.items() if k != "band_noise"})


def test_the_json_and_the_record_share_nothing(full):
    j = full.to_json()
    j["joints"][0]["e_rms"] = -1.0
    j["estimator_rel_error"]["mode1"] = -1.0
    assert full.joints[0].e_rms >= 0 and full.estimator_rel_error["mode1"] != -1.0
    read = Metrics.from_json(full.to_json())
    j = full.to_json()
    back = Metrics.from_json(j)
    j["peak_abs_tau"][0] = -1.0
    assert back == read == full


def test_a_metrics_only_run_has_its_reaching_phase_and_none_for_the_band():
    from ism_robot.engine.batched import run_batch

    m = run_batch([build(Scenario(horizon_s=0.05))], "cen", threads=1)["metrics"][0]
    assert m.sliding_band is None  # (a full result's only)
    assert isinstance(m.reaching_phase, ReachingPhase) and len(m.reaching_phase.duration_s) == 3
    assert m.sigma_band_ratio_from_t0["mode1"] is None and len(m.sigma_band_ratio_from_t0["mode2"]) == 3
    assert set(m.band_noise) == {"mode1", "mode2"}
    assert m.controller_us_per_step == {"mode1": None, "mode2": None}
    j = m.to_json()
    assert list(j) == KEYS
    assert Metrics.from_json(json.loads(strict_json(j))) == m


def test_the_row_is_flat_with_a_column_per_joint_and_mode():
    m = metrics_with(sigma_band_ratio={"mode1": [0.5, 2.0, 0.9], "mode2": None}, switch_times_s=[0.1, 5.0])
    row = m.to_row()
    assert len(row) == 9 * 3 + 3 + 4 * 3 + 2 * 2 + 1 + 2 * 2 * 3 + 2 * 3 + 1
    assert all(not isinstance(v, (list, dict)) for v in row.values())
    assert {f"{key}_j{j}" for key in JOINT_METRICS for j in (1, 2, 3)} <= set(row)
    assert row["h_cen_hat_rms_j3"] == 1.1 and row["peak_abs_tau_j1"] == 3000.0 and row["n_switches"] == 2
    assert row["sigma_band_ratio_mode1_j2"] == 2.0 and row["sigma_band_ratio_mode2_j2"] is None
    assert row["estimator_rel_error_raw_mode2"] == 0.6 and row["estimator_rel_error_reaching"] == 0.3
    assert json.loads(row["switch_times_s"]) == [0.1, 5.0]
    assert row["reaching_duration_s_j1"] is None  # made up without a reaching phase
    phased = replace(m, reaching_phase=ReachingPhase(duration_s=[0.1, 0.2, 0.0], peak_band_ratio=[30.0, 2.0, 0.5]))
    assert phased.to_row()["reaching_duration_s_j2"] == 0.2 and phased.to_row()["reaching_peak_band_ratio_j1"] == 30.0
    for left_out in ("estimator_rel_error_per_joint", "controller_us_per_step", "reaching_phase", "sliding_band"):
        assert not any(key.startswith(left_out) for key in row), left_out


def test_the_campaign_table_stores_the_row_of_the_batched_runs_metrics():
    from ism_robot import campaign
    from ism_robot.campaign import DIVERGED_COLUMNS
    from ism_robot.engine.batched import run_batch

    parsed = campaign.parse({"name": "rows", "strategies": ["dec"], "horizon_s": 0.05, "chunk_runs": 1,
                             "parameters": {"checks.reaching_s": [0.02]}})
    run = parsed.runs[0]
    row = campaign.run_chunk(parsed.chunks()[0], threads=1)[0]
    m = run_batch([build(run.scenario)], "dec", threads=1)["metrics"][0]
    expected = m.to_row()
    assert m.sigma_band_ratio["mode1"] is not None  # judged: the band columns hold numbers
    assert {k: v for k, v in row.items() if k in expected and k != "wall_s"} == {
        k: v for k, v in expected.items() if k != "wall_s"}
    metric_columns = [k for k in expected if k != "switch_times_s"]
    assert list(row) == ["run_id", "strategy", "seed", "checks.reaching_s", *metric_columns, "toggles", "admissible",
                         "inadmissible_because", "switch_times_s", *DIVERGED_COLUMNS]
    # A record changed changes its row (the table is the record's, not a copy of the logic).
    assert replace(m, n_switches=7).to_row()["n_switches"] == 7
