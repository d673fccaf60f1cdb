"""End to end: each strategy on the SMART3-S2, reproducibility, and the switched behaviour."""

import numpy as np
import pytest

from ism_robot import Scenario, build, simulate, summarize
from ism_robot.control import available

T = 5e-5


@pytest.fixture(scope="module")
def short_runs(short_setup):
    return {name: simulate(short_setup, name) for name in ("sw", "dec", "cen")}


def sliding_band(result, scenario, samples):
    """Per-sample bound on |Sigma| while sliding, in the active mode's coordinates.

    Sigma moves by T (u_ISM + h) per step and turns back each step while K > |h|, so it stays
    within T (K + H), H = sup|h| of the mode over ``samples`` (2x for the hold-interval terms);
    on top, the measurement noise enters sigma = m e1 + e2 directly: 6 standard deviations.
    """
    flag = result["mode_flag"][samples]
    bound = np.empty((flag.size, 3))
    for f, cfg, mode_flag in ((1, scenario.mode1, 1), (2, scenario.mode2, -1)):
        rows = flag == mode_flag
        if not rows.any():
            continue
        scale = np.asarray(result.facts["gear_ratio"]) if f == 1 else np.ones(3)
        H = np.max(np.abs(result["h_true"][samples][rows]), axis=0)
        noise = 6 * scale * np.hypot(cfg.m * scenario.noise.q_std, scenario.noise.dq_std)
        bound[rows] = 2 * T * (np.asarray(cfg.K) + H) + noise
    return bound


def test_every_registered_strategy_runs(short_setup):
    for name in available():
        result = simulate(short_setup, name)
        assert result.n_samples == short_setup.n_steps
        assert np.all(np.isfinite(result["tau"]))


def test_centralized_slides_from_t0_and_tracks(short_runs, short_scenario):
    r = short_runs["cen"]
    assert r["Sigma"][0].tolist() == [0.0, 0.0, 0.0]
    # K > |h| holds all along in Mode 2: Sigma stays within the discrete sliding band.
    everywhere = slice(None)
    assert np.all(np.abs(r["Sigma"]) <= sliding_band(r, short_scenario, everywhere))
    # Small: 1e-3 plus what the measurement noise puts into sigma directly (6 std devs).
    noise = 6 * np.hypot(short_scenario.mode2.m * short_scenario.noise.q_std, short_scenario.noise.dq_std)
    assert np.max(np.abs(r["Sigma"])) < 1e-3 + noise
    e = np.abs(r["e"][:, 0])
    assert e[-1] < 0.75 * e[0]  # the initial error pi/15 decays at the nominal PD's rate
    m = summarize(r)
    assert m.estimator_rel_error["mode2"] < 0.05
    assert m.mode1_share == 0.0 and m.joints[0].h_dec_rms is None


def test_decentralized_regains_sliding_after_the_initial_transient(short_runs, short_scenario):
    r = short_runs["dec"]
    assert r["Sigma"][0].tolist() == [0.0, 0.0, 0.0]
    # The PD meets the initial error with ~4.6e5 N m: |h| >> K for a few ms, sliding is lost.
    assert np.max(np.abs(r["tau"][:, 0])) > 1e5
    # Then K > |h| holds again and Sigma returns to the band and stays there.
    assert np.max(np.abs(r["Sigma"][: int(0.05 / T)])) > 10.0
    late = r["t"] >= 0.25
    assert np.all(np.abs(r["Sigma"][late]) <= sliding_band(r, short_scenario, late))
    assert abs(r["e"][-1, 0]) < 0.5 * abs(r["e"][0, 0])


def test_switched_starts_in_mode1_switches_with_Sigma_zero_and_keeps_sliding(short_runs, short_scenario):
    r = short_runs["sw"]
    flag = r["mode_flag"]
    assert flag[0] == 1
    switches = np.flatnonzero(np.diff(flag)) + 1
    assert len(switches) == 1  # the start asks for Mode 2 once the dwell has passed
    k = switches[0]
    assert r["t"][k] == pytest.approx(short_scenario.switching.dwell_s, abs=2 * T)
    np.testing.assert_array_equal(r["Sigma"][k], 0.0)
    after = np.arange(r.n_samples) >= k
    assert np.all(np.abs(r["Sigma"][after]) <= sliding_band(r, short_scenario, after))
    assert r.facts["switch_times_s"] == [pytest.approx(r["t"][k])]


def test_true_h_follows_the_paper_closed_form_in_mode2(short_runs, short_setup):
    """h_cen = ddq_ref - B^-1 (n_hat - n), evaluated independently at a few samples."""
    import pinocchio as pin

    from ism_robot.plant import friction_torque

    r = short_runs["cen"]
    plant = short_setup.new_plant()
    model, data = plant.model, plant.data
    vs = short_setup.scenario.plant.coulomb_velocity
    # The controller saw noisy measurements; with noise off the formula is exact.
    quiet = build(short_setup.scenario.replace(noise=type(short_setup.scenario.noise)(q_std=0.0, dq_std=0.0)))
    rq = simulate(quiet, "cen")
    for k in (10, 1000, 5000):
        q, dq = rq["q"][k], rq["dq"][k]
        n_true = pin.rnea(model, data, q, dq, np.zeros(3)) + friction_torque(dq, plant.viscous, plant.coulomb, vs)
        n_hat = pin.rnea(quiet.controller_model, quiet.controller_model.createData(), q, dq, np.zeros(3)) + friction_torque(
            dq, quiet.controller_viscous_friction, quiet.controller_coulomb_friction, vs
        )
        B = pin.crba(model, data, q)
        B = np.triu(B) + np.triu(B, 1).T
        expected = rq["ddq_ref"][k] - np.linalg.solve(B, n_hat - n_true)
        np.testing.assert_allclose(rq["h_true"][k], expected, atol=1e-8)
    assert r is not rq


def test_same_seed_same_result_bit_for_bit(short_setup):
    a, b = simulate(short_setup, "sw"), simulate(short_setup, "sw")
    for name in ("q", "dq", "tau", "Sigma", "h_hat", "mode_flag"):
        np.testing.assert_array_equal(a[name], b[name])


def test_other_seed_other_noise(short_scenario):
    a = simulate(build(short_scenario.replace(seed=1)), "dec")
    b = simulate(build(short_scenario.replace(seed=2)), "dec")
    assert not np.array_equal(a["tau"], b["tau"])
    assert a.seed == 1 and b.seed == 2 and a.scenario["seed"] == 1


def test_switched_scheme_on_the_full_paper_scenario():
    """The behaviour the paper describes: few switches, at changes of demand, sliding kept."""
    scenario = Scenario()
    r = simulate(build(scenario), "sw")
    m = summarize(r)
    times = m.switch_times_s
    assert 2 <= len(times) <= 4, times
    # To Mode 2 at the start (initial error, accelerations), back to Mode 1 when joint 3
    # has arrived (5 s) and only the slow joints 1-2 move.
    assert times[0] < 0.2
    assert 5.0 <= times[1] <= 5.3
    assert np.min(np.diff(times)) > 20 * scenario.switching.dwell_s  # no toggling
    # Sliding kept across the switches: after the initial reaching, every joint stays in the
    # discrete band of its active mode.
    for k in np.searchsorted(r["t"], times):
        np.testing.assert_array_equal(r["Sigma"][k], 0.0)
    late = r["t"] > 0.3
    assert np.all(np.abs(r["Sigma"][late]) <= sliding_band(r, scenario, late))
    assert m.estimator_rel_error["mode1"] < 0.05 and m.estimator_rel_error["mode2"] < 0.05
    e_final = np.abs(r["e"][-1])
    assert np.all(e_final < 1e-3)


def test_with_coulomb_friction_table_i_mode1_gain_loses_sliding_on_joint3():
    """Why paper_coulomb raises Mode 1's K3 above Table I's 500: with the identified Coulomb
    friction joint 3's h_dec reaches ~1000 rad/s^2 (Kr3 Fs3 / B-bar3) while it moves."""
    from ism_robot import config, paper, scenarios

    base = scenarios.paper_coulomb(substeps=4)
    scenario = config.from_dict({"horizon_s": 1.5, "mode1": {"K": paper.TABLE_I_K["mode1"]}}, base=base)
    r = simulate(build(scenario), "dec")
    late = r["t"] >= 0.5
    bound = sliding_band(r, scenario, late)
    assert np.all(np.abs(r["Sigma"][late][:, :2]) <= bound[:, :2])  # joints 1 and 2 slide
    assert np.max(np.abs(r["Sigma"][late][:, 2]) / bound[:, 2]) > 100  # joint 3 does not


def test_saturation_wrapper_clips_and_the_metrics_say_so(short_scenario):
    from ism_robot import config

    scenario = config.from_dict({"horizon_s": 0.1, "actuator": {"name": "saturation"}})
    r = simulate(build(scenario), "dec")
    limit = np.array(r.facts["torque_limit"])
    assert np.all(np.abs(r["tau"]) <= limit + 1e-9)
    m = summarize(r)
    assert m.share_over_torque_limit[0] > 0  # the initial error saturates joint 1
