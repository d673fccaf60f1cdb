"""The gain check: closed-form h along the reference against an independent evaluation; the
design checked by closed-loop runs before it is printed."""

import re
from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from ism_robot import build, config, simulate
from ism_robot import design as design_mod
from ism_robot._io import strict_json
from ism_robot.cli import main
from ism_robot.analysis.model import perturbation_along_reference
from ism_robot.design import gain_check
from ism_robot.metrics import filtered_true_h
from ism_robot.plant import friction_torque


def test_mode2_bound_is_the_paper_formula(short_setup):
    h = perturbation_along_reference(short_setup, samples=7)
    plant = short_setup.new_plant()
    vs = short_setup.scenario.plant.coulomb_velocity
    for k, t in enumerate(h["t"]):
        q, dq, ddq = short_setup.reference.sample(t)
        n = pin.rnea(plant.model, plant.data, q, dq, np.zeros(3)) + friction_torque(dq, plant.viscous, plant.coulomb, vs)
        n_hat = pin.rnea(short_setup.controller_model, short_setup.controller_model.createData(), q, dq, np.zeros(3))
        n_hat = n_hat + friction_torque(dq, short_setup.controller_viscous_friction, short_setup.controller_coulomb_friction, vs)
        B = pin.crba(plant.model, plant.data, q)
        B = np.triu(B) + np.triu(B, 1).T
        np.testing.assert_allclose(h["mode2"][k], ddq - np.linalg.solve(B, n_hat - n), atol=1e-9)


def test_bounds_agree_with_the_simulated_perturbation_while_tracking(short_scenario):
    """During the cruise the loops track closely, so the filtered true h of a run is the bound's h,
    with and without Mode 1's gravity feed-forward. With the generic settings: the closed forms leave the noise out, and with the paper fit's 47 %
    friction error Cen's joint 1, still 0.02 rad off at 1.2 s, feels it at its own velocity."""
    from ism_robot import config
    from ism_robot.scenarios import GENERIC_SETTINGS

    setup = build(config.from_dict({"horizon_s": 2.0, **GENERIC_SETTINGS}, base=short_scenario))
    along = perturbation_along_reference(setup, samples=2001)
    # Mode 1 with the gravity feed-forward: its torque holds g_hat, so h_dec is the rest.
    feedforward = build(setup.scenario.replace(**{"mode1.gravity_feedforward": True}))
    along_feedforward = perturbation_along_reference(feedforward, samples=2001)
    assert np.max(np.abs(along_feedforward["mode1"])) < 0.5 * np.max(np.abs(along["mode1"]))
    for name, mode, setup, along in (("cen", "mode2", setup, along), ("dec", "mode1", setup, along),
                                     ("dec", "mode1", feedforward, along_feedforward)):
        r = simulate(setup, name)
        filtered = filtered_true_h(r)
        for t in (1.2, 1.8):
            k_run, k_ref = int(round(t / setup.dt)), int(round(t / 2.0 * 2000))
            np.testing.assert_allclose(filtered[k_run], along[mode][k_ref], rtol=0.05, atol=0.02 * np.max(np.abs(along[mode])))


def test_table_i_satisfies_the_existence_condition_without_coulomb_friction_and_not_with_it():
    from ism_robot import config, paper, scenarios

    check = gain_check(build(config.from_dict({})))  # the paper's model as printed, Table I's K
    assert all(check["mode1"]["ok"]) and all(check["mode2"]["ok"])
    table_i = {"mode1": {"K": paper.TABLE_I_K["mode1"]}, "mode2": {"K": paper.TABLE_I_K["mode2"]}}
    coulomb = gain_check(build(config.from_dict(table_i, base=scenarios.paper_coulomb())))
    assert coulomb["mode1"]["ok"] == [True, True, False]  # Kr3 Fs3 / B-bar3 ~ 1000 > 500
    assert all(gain_check(build(scenarios.paper_coulomb()))["mode1"]["ok"])


# --- the design checks its proposal in closed loop (issue 12) ---------------------------------

CHECK_S = 2.0  # check horizon of these tests: the reaching phase (0.3 s) and the Mode-2 transient


@pytest.fixture(scope="module")
def paper_verified():
    from ism_robot import Scenario

    return design_mod.verified_design(build(Scenario()), horizon_s=CHECK_S)


def test_the_paper_design_passes_its_own_closed_loop_check(paper_verified):
    v = paper_verified
    assert v.verified and v.stopped == "passed" and v.evidence["passed"]
    ev = v.evidence
    assert ev["horizon_s"] == CHECK_S and not ev["full_horizon"] and ev["engine"] == "fast"
    for label, run in ev["strategies"].items():
        assert run["toggles"] == 0 and run["warnings"] == [], label
        for mode, kept in run["sliding_kept"].items():
            assert kept is None or all(kept), (label, mode)
            ratio = run["sigma_band_ratio"][mode]
            assert ratio is None or max(ratio) <= 1.0, (label, mode)
    # What the model alone missed: the initial error's transient on Cen's joint 2 (issue 12).
    first = v.rounds[0]["failures"]
    assert {"strategy": "Cen", "check": "sliding", "mode": "mode2", "joint": 2} in [
        {k: f.get(k) for k in ("strategy", "check", "mode", "joint")} for f in first]
    assert v.design.mode2_K[1] > v.proposed.mode2_K[1]
    assert "0.3 s" in v.guarantee and "2 s (a check horizon shorter" in v.guarantee
    # The record's JSON: the designs as their own JSON, the rest as it is.
    j = v.to_json()
    assert list(j) == ["verified", "stopped", "design", "proposed", "rounds", "evidence", "guarantee"]
    assert j["design"] == v.design.to_json() and j["proposed"] == v.proposed.to_json()
    assert j["evidence"] == v.evidence and j["rounds"] == v.rounds and j["guarantee"] == v.guarantee
    strict_json(j)  # JSON-ready


def test_a_design_with_k_forced_low_is_repaired(paper_verified):
    from ism_robot import Scenario

    bad = replace(paper_verified.proposed, mode2_K=[0.02, 0.02, 0.02])
    v = design_mod.verified_design(build(Scenario()), horizon_s=CHECK_S, start=bad)
    failed = {(f["mode"], f["joint"]) for f in v.rounds[0]["failures"] if f["check"] == "sliding"}
    assert failed >= {("mode2", 1), ("mode2", 2), ("mode2", 3)}
    assert v.verified and len(v.rounds) > 1
    assert all(k > 0.02 for k in v.design.mode2_K)
    assert v.proposed == bad  # the start is the first design checked


def test_a_design_that_stays_unverified_is_refused_naming_joint_and_mode(tmp_path, monkeypatch, capsys):
    scenario = tmp_path / "short.toml"
    scenario.write_text(f"horizon_s = {CHECK_S}\n")
    out = tmp_path / "designed.toml"
    monkeypatch.setattr(design_mod, "MAX_REPAIRS", 0)  # the proposal alone: it fails on Cen's joint 2
    code = main(["design", "--scenario", str(scenario), "--out", str(out)])
    text = capsys.readouterr()
    assert code == 1
    assert "no verified design found" in text.out and "designed (verified)" not in text.out
    assert "Cen: sliding lost in Mode 2 on joint 2" in text.out and "Mode 2 on joint 2" in text.err
    assert not out.exists()


def test_the_ur5_design_does_not_claim_toggle_free_when_the_closed_loop_toggles(tmp_path, monkeypatch, capsys):
    """The UR5's proposal toggles in closed loop though it cannot along perfect tracking; the
    output says which is which, and what it finally prints is what the last check measured."""
    from ism_robot.scenarios import for_robot

    scenario = tmp_path / "ur5.toml"
    scenario.write_text(config.dumps(for_robot("ur5").replace(horizon_s=1.5)))
    monkeypatch.setattr(design_mod, "MAX_REPAIRS", 1)  # short: two checks, too few for this arm
    code = main(["design", "--scenario", str(scenario)])
    captured = capsys.readouterr()
    text = captured.out
    assert "toggle-free along perfect tracking: True" in text and "toggle-free: True" not in text
    first = text.split("closed-loop check 1")[1].split("closed-loop check 2")[0]
    assert "Sw: the rule toggled" in first and "repair: T_max" in first
    # identical sup|h_cen| on every joint: h_cen = ddq_ref (an exact model), explained
    assert "h_cen along perfect tracking is ddq_ref itself" in text
    # Mode 1 still loses sliding after one repair (no diagonal dominance): refused, by joint and mode
    assert code == 1 and "no verified design found" in text and "designed (verified)" not in text
    assert re.search(r"spectral radius 1\.\d+ >= 1\): no constant K", text)
    assert "sliding lost in Mode 1 on joint" in captured.err


def test_the_dwell_waits_for_the_index_to_settle_from_a_restart():
    """With the paper's 50-ms index window a dwell of 5 mu (24 ms) let the rule decide on the
    restart itself; the designed dwell leaves at most e^-5 of it."""
    from ism_robot import Scenario

    d = design_mod.design(build(Scenario()))
    assert design_mod.restart_residual(d.dwell_s, d.mu_s, 0.05) <= np.exp(-5) * (1 + 1e-9)
    assert d.dwell_s > 5 * 0.05
    assert design_mod.restart_residual(5 * d.mu_s, d.mu_s, 0.0) == pytest.approx(np.exp(-5))


def test_the_design_is_a_typed_record_with_the_json_of_before():
    """The proposal's record: its JSON has the keys the design dict had (``toggle_free``, the
    older name, and ``mode1_sliding_guaranteed``, from the coupling, among them)."""
    from ism_robot import Scenario

    d = design_mod.design(build(Scenario()))
    j = d.to_json()
    assert list(j) == ["mode1_kp", "mode1_kd", "mode1_K", "mode2_K", "mu_s", "dwell_s", "t_max", "a_min",
                       "toggle_free_along_reference", "toggle_free", "mode1_restart_index",
                       "mode2_h_is_reference_acceleration", "mode1_coupling", "mode1_sliding_guaranteed", "margin",
                       "sup_abs_h", "index_range"]
    assert j["toggle_free"] is j["toggle_free_along_reference"] is d.toggle_free_along_reference
    assert j["mode1_sliding_guaranteed"] is (d.mode1_coupling < 1) is True  # 0.58 on the SMART3-S2
    assert j["mode1_K"] == d.K("mode1") and j["mode2_K"] == d.K("mode2") and j["margin"] == 0.3
    assert set(j["sup_abs_h"]) == set(j["index_range"]) == {"mode1", "mode2"}
    strict_json(j)  # JSON-ready
    j["mode1_K"][0] = -1.0  # a copy
    assert d.mode1_K[0] > 0


def test_a_check_horizon_within_the_reaching_phase_is_not_verified(tmp_path, capsys):
    scenario = tmp_path / "short.toml"
    scenario.write_text("horizon_s = 0.2\n")  # checks.reaching_s = 0.3: no sample judged
    code = main(["design", "--config", str(scenario), "--out", str(tmp_path / "d.toml")])
    text = capsys.readouterr()
    assert code == 1
    assert "not verified: no sample after the reaching phase" in text.out and "Verified" not in text.out
    assert "\nguarantee:" not in text.out and not (tmp_path / "d.toml").exists()


def test_design_for_another_robot_does_not_blame_a_k_the_file_never_set(tmp_path, capsys):
    from ism_robot.scenarios import for_robot

    text = config.dumps(for_robot("ur5").replace(horizon_s=0.2))
    scenario = tmp_path / "ur5.toml"
    scenario.write_text("\n".join(line for line in text.splitlines() if not line.startswith("K =")) + "\n")
    code = main(["design", "--config", str(scenario)])
    captured = capsys.readouterr()
    assert "mode1.K" not in captured.err and "mode2.K" not in captured.err
    assert code == 1 and "no sample after the reaching phase" in captured.out  # designed, then checked
    assert re.search(r"Mode-1 K\s+not set", captured.out)
    # A K the file does set, of the wrong size, is still the file's error.
    scenario.write_text(scenario.read_text().replace("[mode1]\n", "[mode1]\nK = [1.0, 2.0]\n"))
    assert main(["design", "--config", str(scenario)]) == 2
    assert "mode1.K" in capsys.readouterr().err


def test_a_design_is_written_rounded_to_what_people_read():
    from ism_robot import Scenario
    from ism_robot.design import DESIGN_DIGITS, apply_design

    designed = replace(design_mod.design(build(Scenario())), mode1_K=[0.1 + 0.2, 762.123456789, 1366.0],
                       mode2_K=[0.42, 0.75, 2.38], mu_s=0.1 + 0.2, mode1_kp=2.5e4, mode1_kd=5e3, t_max=34.1234567,
                       a_min=0.248, dwell_s=0.0338488123)
    scenario = apply_design(config.Scenario(), designed)
    assert scenario.mode1.K == (0.3, 762.123, 1366.0) and scenario.mode1.mu_s == 0.3
    assert scenario.switching.t_max == 34.1235 and scenario.switching.dwell_s == 0.0338488 and DESIGN_DIGITS == 6
    assert "0.30000000000000004" not in config.dumps(scenario)


def test_a_repair_line_shows_a_change_with_the_digits_it_takes():
    from ism_robot.design import _arrow

    assert _arrow(1000.0, 1300.0) == "1000 -> 1300"
    assert _arrow(28.4101, 28.4103) == "28.4101 -> 28.4103"  # not "28.41 -> 28.41"
    assert _arrow(0.5, 0.5) == "0.5 -> 0.5"


@pytest.mark.parametrize("command", ["design", "tune"])
@pytest.mark.parametrize("index, message", [
    ("failing", "Mode 1's switching index 'failing_index' failed along the reference at t = 0 s: "
                "ZeroDivisionError: division by zero"),
    ("nan", "Mode 1's switching index 'nan_index' failed along the reference at t = 0 s: it returned nan, not a "
            "finite number"),
])
def test_a_plugin_index_that_fails_along_the_reference_stops_design_and_tune_by_name(tmp_path, command, index,
                                                                                     message):
    """The designer evaluates the index along the reference from Python: a failing one was a
    traceback there, and one that returned NaN was blamed on switching.t_max."""
    from tests.test_cli import cli, said
    from tests.test_component_failures import PLUGIN

    config_file = tmp_path / "index.toml"
    config_file.write_text(f'[switching]\nmode1_index = "{index}"\n')
    proc = cli(command, "--import", str(PLUGIN), "--config", str(config_file), "--out", "d.toml", "--no-progress",
               cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr
    assert said(proc)[-1] == f"ism-robot: run stopped: {message}", proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "d.toml").exists()
