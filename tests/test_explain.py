"""The reasons of Table II's far entries: each bound checked against a run of the paper's scenario."""

import math

import numpy as np
import pytest

from ism_robot import Scenario, build, explain, simulate, summarize
from ism_robot.comparison import run_comparison


@pytest.fixture(scope="module")
def runs():
    setup = build(Scenario())
    results = {name: simulate(setup, name, engine="fast") for name in ("dec", "cen")}
    return setup, results, {name: summarize(r) for name, r in results.items()}


def column(metrics, key):
    return np.array([j[key] for j in metrics["joints"]])


def test_first_sample_floor_bounds_tau_rms(runs):
    _, results, metrics = runs
    for name, m in metrics.items():
        floor = [explain.first_sample_floor(p, results[name].n_samples) for p in m["peak_abs_tau"]]
        assert np.all(column(m, "tau_rms") >= floor)
    assert explain.first_sample_floor(metrics["dec"]["peak_abs_tau"][0], results["dec"].n_samples) > 1000


def test_mode1_torque_stays_above_the_sign_laws_amplitude_while_sliding(runs):
    setup, results, _ = runs
    r = results["dec"]
    late = r["t"] >= setup.scenario.checks.reaching_s
    rms = np.sqrt(np.mean(r["tau"][late] ** 2, axis=0))
    assert np.all(rms >= explain.switching_amplitude(setup))


def test_gravity_makes_up_most_of_h_dec(runs):
    setup, results, metrics = runs
    share = explain.gravity_share(setup, results["dec"]["q"]) / column(metrics["dec"], "h_dec_rms")
    assert np.all((share > 0.8) & (share < 1.25))


def test_the_mismatch_along_the_reference_does_not_exceed_the_runs_h_cen(runs):
    setup, _, metrics = runs
    ratio = explain.h_cen_along_reference(explain.along_reference(setup)) / column(metrics["cen"], "h_cen_rms")
    assert np.all(ratio < 1.1) and np.any(ratio > 0.8)


def test_initial_error_decay_is_joint_1s_e_rms(runs):
    setup, _, metrics = runs
    s = setup.scenario
    e0 = s.initial.q[0] - s.reference.q_start[0]
    for name, cfg in (("dec", s.mode1), ("cen", s.mode2)):
        expected = explain.initial_error_rms(e0, cfg.kp, cfg.kd, s.horizon_s)
        assert metrics[name]["joints"][0]["e_rms"] == pytest.approx(expected, rel=0.03)


def test_tracking_torque_is_below_what_the_centralized_loop_spends(runs):
    setup, _, metrics = runs
    needed = explain.tracking_torque(setup, explain.along_reference(setup))
    assert np.all(needed <= column(metrics["cen"], "tau_rms_after_10ms"))


def test_compare_names_a_reason_for_every_entry_beyond_3x():
    report = run_comparison(Scenario(), engine="fast")
    table = report["table_ii_entries"]
    assert len(table) == 30
    for e in table:
        far = max(e["ratio"], 1 / e["ratio"]) > explain.BEYOND_FACTOR
        assert ("reason" in e) == far, e
        if far:
            assert math.isfinite(e["reason"]["bound"]) and e["reason"]["text"]
    assert report["table_ii_counts"]["within_2x"] >= 10
