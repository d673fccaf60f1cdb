"""The reasons of Table II's far entries: each bound checked against a run of the paper's scenario."""

import math
import re

import numpy as np
import pytest

from ism_robot import Scenario, build, explain, paper, simulate, summarize
from ism_robot.comparison import format_comparison, run_comparison
from ism_robot.comparison import label as comparison_label
from tests import examples


@pytest.fixture(scope="module")
def runs():
    setup = build(Scenario())
    results = {name: simulate(setup, name, engine="fast") for name in ("dec", "cen")}
    return setup, results, {name: summarize(r) for name, r in results.items()}


def column(metrics, key):
    return np.array([getattr(j, key) for j in metrics.joints])


def test_first_sample_floor_bounds_tau_rms(runs):
    _, results, metrics = runs
    for name, m in metrics.items():
        floor = [explain.first_sample_floor(p, results[name].n_samples) for p in m.peak_abs_tau]
        assert np.all(column(m, "tau_rms") >= floor)
    assert explain.first_sample_floor(metrics["dec"].peak_abs_tau[0], results["dec"].n_samples) > 1000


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
        assert metrics[name].joints[0].e_rms == pytest.approx(expected, rel=0.03)


def test_tracking_torque_is_below_what_the_centralized_loop_spends(runs):
    setup, _, metrics = runs
    needed = explain.tracking_torque(setup, explain.along_reference(setup))
    assert np.all(needed <= column(metrics["cen"], "tau_rms_after_10ms"))


REASON = re.compile(r"= (?P<bound>[-+0-9.e]+) \S+(?: m)? (?P<side>[<>]) the paper's (?P<paper>[-+0-9.e]+)$")


def check_reasons(table):
    """Every entry beyond 2x has a reason or says none explains it, and no reason contradicts
    its own numbers: the printed bound is the stored one, on the printed side of the paper's
    number, a lower bound holds and is above the paper's, a part is on ours' side."""
    for e in table:
        far = e["ratio"] is not None and max(e["ratio"], 1 / e["ratio"]) > explain.BEYOND_FACTOR
        assert (("reason" in e) or ("unexplained" in e)) == far, e
        assert not ("reason" in e and "unexplained" in e), e
        if "reason" in e:
            r = e["reason"]
            found = REASON.search(r["text"])
            assert found, r["text"]
            assert float(found["bound"]) == pytest.approx(r["bound"], rel=1e-3)
            assert float(found["paper"]) == pytest.approx(e["paper"], rel=1e-3)
            assert (found["side"] == ">") == (r["bound"] > e["paper"])
            if r["relation"] == explain.LOWER:
                assert e["ours"] >= r["bound"] * (1 - 1e-9) and r["bound"] > e["paper"], e
            elif r["relation"] == explain.UPPER:
                assert e["ours"] <= r["bound"] * (1 + 1e-9) and r["bound"] < e["paper"], e
            else:
                assert (r["bound"] > e["paper"]) == (e["ours"] > e["paper"]), e
        if "unexplained" in e:
            assert e["unexplained"]["text"].startswith(explain.UNEXPLAINED)
            for c in e["unexplained"]["candidates"]:
                reason = explain.Reason(c["kind"], c["bound"], c["relation"], "")
                assert not reason.explains(e["ours"], e["paper"]), e


@pytest.mark.parametrize("horizon_s, strategies", [(0.5, ("sw", "dec", "cen")), (3.0, ("sw", "dec", "cen")),
                                                   (0.5, ("sw", "sw_bl")), (0.5, ("dec",))])
def test_no_reason_contradicts_its_numbers_over_horizons_and_subsets(horizon_s, strategies):
    report = run_comparison(Scenario(horizon_s=horizon_s), strategies, engine="fast")
    table = report["table_ii_entries"]
    check_reasons(table)
    ran = {comparison_label(name) for name in strategies}
    assert {e["label"] for e in table} == ran & set(paper.TABLE_II)
    assert len(table) == sum(1 for label in ran & set(paper.TABLE_II) for row in paper.TABLE_II[label]
                             for v in row.values() if v is not None)
    counts = report["table_ii_counts"]
    assert counts["entries"] == len(table) and counts["missing"] == 0
    assert report["table_ii_distance"] is not None and math.isfinite(report["table_ii_distance"])
    text = format_comparison(report)
    assert "cannot hold" not in text and "noise level" not in text and " inf" not in text


def test_the_3s_gravity_bound_is_not_printed_above_ours():
    """At 3 s Sw leaves Mode 1 at 0.06 s: gravity over those samples is below the paper's
    214.3 on joint 1, so it is not offered as why ours is above it."""
    report = run_comparison(Scenario(horizon_s=3.0), ("sw",), engine="fast")
    e = next(e for e in report["table_ii_entries"] if (e["label"], e["joint"], e["column"]) == ("Sw", 1, "h_dec_rms"))
    assert e["ours"] > e["paper"]
    assert "reason" not in e or e["reason"]["bound"] > e["paper"]


def test_compare_names_a_reason_for_every_entry_beyond_3x():
    report = run_comparison(Scenario(), engine="fast")
    table = report["table_ii_entries"]
    assert len(table) == 30
    check_reasons(table)
    for e in table:
        if "reason" in e:
            assert math.isfinite(e["reason"]["bound"]) and e["reason"]["text"]
    assert report["table_ii_counts"]["within_2x"] >= 10


def test_with_mode1s_gravity_feedforward_gravity_is_no_reason_for_h_dec():
    """With tau = -B-bar Kr^-1 v + g_hat(q) the static load is not in h_dec: gravity is no part of it."""
    scenario = Scenario(horizon_s=0.5).replace(**{"mode1.gravity_feedforward": True, "switching.mode1_index": "rms",
                                                   "actuator.name": "saturation"})
    report = run_comparison(scenario, ("sw", "dec"), engine="fast")
    check_reasons(report["table_ii_entries"])
    assert not any(e.get("reason", {}).get("kind") == "gravity_share" for e in report["table_ii_entries"])
    assert "gravity alone" not in format_comparison(report)


def test_pd_free_response_and_noise_gains_match_their_definitions():
    kp, kd, m = 200.0, 100.0, 1.0
    t = np.linspace(0.0, 2.0, 2001)
    x = explain.pd_free_response(np.array([0.3]), np.array([-1.0]), kp, kd, t)[:, 0]
    dt = t[1] - t[0]
    residual = np.gradient(np.gradient(x, dt), dt) + kd * np.gradient(x, dt) + kp * x
    assert x[0] == pytest.approx(0.3) and np.gradient(x, dt)[0] == pytest.approx(-1.0, abs=0.06)
    assert np.max(np.abs(residual[5:-5])) < 1e-2 * kp * 0.3
    under = explain.pd_free_response(np.array([1.0]), np.array([0.0]), 100.0, 2.0, t)[:, 0]  # complex roots
    assert under.min() < -0.5 and np.isrealobj(under)
    # H2 norms by Parseval: (1 / 2 pi) integral of |G(j w)|^2 over all w.
    w = np.linspace(-2e5, 2e5, 2_000_001)
    D = -(w ** 2) + 1j * kd * w + kp
    for gain, G in zip(explain.pd_noise_gains(kp, kd, m), ((m * 1j * w + kp) / D, (m - kd - 1j * w) / D)):
        assert gain ** 2 == pytest.approx(np.trapezoid(np.abs(G) ** 2, w) / (2 * np.pi), rel=2e-3)


@pytest.mark.parametrize("actuator, rate_limit", [("none", 0.0), ("saturation", 0.0), ("saturation", 2e5)])
def test_the_closed_loop_bound_is_above_every_joints_e_rms_of_every_strategy(actuator, rate_limit):
    """With a rate limit the samples it limited count as the run's own error too (counting only
    those at the torque limit, the bound read 0.0011 rad for Cen's joint 2 against e_RMS 0.010)."""
    setup = build(Scenario(horizon_s=1.0).replace(**{"actuator.name": actuator,
                                                    "actuator.rate_limit_nm_per_s": rate_limit}))
    for name in ("sw", "dec", "cen"):
        result = simulate(setup, name, engine="fast")
        bound, own = explain.closed_loop_error_bound(setup, result)
        ours = column(summarize(result), "e_rms")
        assert np.all(ours <= bound * (1 + 1e-12)) and np.all(own <= ours * (1 + 1e-12)), (name, ours, bound)
        if actuator == "none":
            assert np.all(own == 0)
    assert explain.closed_loop_error_bound(build(Scenario(horizon_s=1.0).replace(**{"mode1.nominal": "pid"})),
                                           result) is None  # another loop: no such bound


def test_no_closed_loop_bound_is_claimed_where_the_actuator_cannot_tell_or_the_integral_winds_up():
    """A plug-in actuator that cannot say where it changed the torque, and a saturation without
    the anti-windup that limited a torque, get no bound (the latter's read below Sw's e_RMS)."""
    with examples.imported("plugin_actuator"):
        setup = build(Scenario(horizon_s=0.2).replace(actuator={"name": "motor_lag", "parameters": [200.0]}))
        assert explain.closed_loop_error_bound(setup, simulate(setup, "sw", engine="fast")) is None
    for changes in ({"actuator.name": "saturation", "actuator.anti_windup": False},):
        setup = build(Scenario(horizon_s=0.2).replace(**changes))
        assert explain.closed_loop_error_bound(setup, simulate(setup, "sw", engine="fast")) is None, changes


def test_the_saturation_says_where_it_may_have_changed_the_torque():
    from ism_robot.control import SaturatingActuator
    limit = np.array([10.0, 5.0])
    applied = np.array([[1.0, 5.0], [3.0, 4.0], [3.5, -5.0], [-10.0, -4.5]])
    np.testing.assert_array_equal(SaturatingActuator(limit).changed(applied, 0.1),
                                  [[False, True], [False, False], [False, True], [True, False]])
    # 20 N m/s over 0.1 s: a step of 2 N m is the whole rate limit's (from 0 before t0).
    np.testing.assert_array_equal(SaturatingActuator(limit, rate_limit=20.0).changed(applied, 0.1),
                                  [[False, True], [True, False], [False, True], [True, False]])


@pytest.mark.parametrize("name", ["saturated", "gravity_compensated_fitted"])
def test_under_the_best_admissible_readings_every_entry_beyond_2x_has_a_computed_reason(name):
    """The best admissible readings of the readings table (saturation with anti-windup; the
    gravity-compensated reading with its settings refitted), over the paper's 10 s: every entry
    beyond 2x of the paper's is explained by a computed bound, checked in direction against the
    paper's number."""
    from ism_robot import readings

    report = run_comparison(readings.scenario_of(readings.reading(name)), engine="fast")
    check_reasons(report["table_ii_entries"])
    far = [e for e in report["table_ii_entries"] if max(e["ratio"], 1 / e["ratio"]) > 2]
    assert far and all("reason" in e for e in far), [e for e in far if "reason" not in e]
    kinds = {e["reason"]["kind"] for e in far}
    assert "closed_loop_error_bound" in kinds


def test_the_pd_noise_torque_is_the_direct_part_of_what_the_noise_makes_of_tau():
    """With K ~ 0 the Mode-1 torque is the PD's: its sample-to-sample change is the noise's. The
    direct term B_j (KP sigma_q, KD sigma_dq) is a part of it (the loop's reaction adds to it)."""
    scenario = Scenario(horizon_s=0.2).replace(**{"mode1.K": [1e-6] * 3, "noise.q_std": 4.9e-5,
                                                  "noise.dq_std": 3.9e-3, "initial.q": [0.0, 0.0, math.pi / 2]})
    setup = build(scenario)
    tau = simulate(setup, "dec", engine="fast")["tau"]
    white = np.sqrt(np.mean(np.diff(tau, axis=0) ** 2, axis=0)) / math.sqrt(2)
    part = explain.pd_noise_torque(setup)
    assert np.all(part <= white) and np.all(white <= 1.5 * part), (part, white)


@pytest.mark.parametrize("feedforward", [False, True])
def test_h_dec_along_the_reference_is_a_part_of_the_runs_on_the_moving_joints(feedforward):
    """What perfect tracking needs is part of h_dec (the transient and the coupling of the joints'
    switching add to it): not above the run's on any joint."""
    scenario = Scenario(horizon_s=2.0).replace(**{"mode1.gravity_feedforward": feedforward,
                                                  "actuator.name": "saturation"})
    setup = build(scenario)
    metrics = summarize(simulate(setup, "dec", engine="fast"))
    ratio = explain.h_dec_along_reference(setup, explain.along_reference(setup)) / column(metrics, "h_dec_rms")
    assert np.all(ratio < 1.1) and np.all(ratio > 0), ratio


def test_a_closed_loop_bound_that_does_not_hold_for_the_run_is_not_offered():
    """Its noise term is an expected norm: on the "fast" scenario with saturation, Dec's joint 3
    (noise-level error, never limited) read 1.9e-6 rad against e_RMS 4.2e-6 (second review)."""
    from ism_robot import scenarios
    from ism_robot.setup import build as build_setup

    scenario = scenarios.named("fast").replace(horizon_s=1.0, **{"actuator.name": "saturation"})
    report = run_comparison(scenario, ("dec",), engine="fast", keep_results=True)
    setup, results = build_setup(scenario), report.pop("results")
    raw = explain.closed_loop_error_bound(setup, results["Dec"])[0]
    ours = np.sqrt(np.mean(results["Dec"]["e"] ** 2, axis=0))
    assert np.any(raw < ours), (raw, ours)  # the case this test is about
    bounds = explain._Bounds(setup, report, results)
    for j in range(3):
        offered = [c for c in bounds.candidates("Dec", "e_rms", j) if c.kind == "closed_loop_error_bound"]
        assert (len(offered) == 1) == (raw[j] >= ours[j]), (j, raw[j], ours[j])
