"""The gain check: closed-form h along the reference against an independent evaluation."""

import numpy as np
import pinocchio as pin

from ism_robot import build, simulate
from ism_robot.design import gain_check, perturbation_along_reference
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
    """During the cruise the loops track closely, so the filtered true h of a run is the bound's h.
    With the generic settings: the closed forms leave the noise out, and with the paper fit's 47 %
    friction error Cen's joint 1, still 0.02 rad off at 1.2 s, feels it at its own velocity."""
    from ism_robot import config
    from ism_robot.scenarios import GENERIC_SETTINGS

    setup = build(config.from_dict({"horizon_s": 2.0, **GENERIC_SETTINGS}, base=short_scenario))
    along = perturbation_along_reference(setup, samples=2001)
    for name, mode in (("cen", "mode2"), ("dec", "mode1")):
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
