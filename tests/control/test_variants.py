"""Boundary-layer and super-twisting ISM: on the double integrator and on the SMART3-S2."""

import warnings

import numpy as np
import pytest

from ism_robot import Scenario, build, simulate, summarize
from ism_robot.control import IntegralSlidingMode

from .test_ism import MU, T, run_double_integrator, smooth_h


def make(law, K=2.0, width=0.01):
    return IntegralSlidingMode.from_gains(kp=20.0, kd=9.0, K=np.atleast_1d(K), m=1.0, mu=MU, dt=T, law=law,
                                          width=width)


def test_boundary_layer_keeps_sigma_in_the_layer_and_estimates_h():
    width = 0.01
    log = run_double_integrator(make("boundary_layer", width=width), smooth_h, e0=([0.3], [-0.2]), horizon=2.0)
    assert log["Sigma"][0, 0] == 0.0
    # Inside the layer the law is linear: Sigma settles at -width h / K, within the layer.
    assert np.max(np.abs(log["Sigma"])) <= width
    settled = log["t"] >= 5 * MU
    assert np.max(np.abs(log["h_hat"][settled] - log["h"][settled])) < 0.05
    # No switching at the sample rate: the control is continuous.
    assert np.max(np.abs(np.diff(log["v"][:, 0]))) < 0.05


def test_super_twisting_reaches_second_order_sliding_with_a_continuous_control():
    log = run_double_integrator(make("super_twisting", K=2.0), smooth_h, e0=([0.3], [-0.2]), horizon=2.0)
    late = log["t"] >= 1.0  # finite-time convergence from z0 = h(0) = 1 takes most of a second
    # 2-sliding: Sigma of order T^2 L, far below the sign law's band T (K + H) = 1.75e-4.
    assert np.max(np.abs(log["Sigma"][late])) < 1e-5
    assert np.max(np.abs(np.diff(log["v"][late, 0]))) < 1e-2
    assert np.max(np.abs(log["h_hat"][late] - log["h"][late])) < 0.05


def test_sign_law_chatters_where_the_others_do_not():
    sign = run_double_integrator(make("sign"), smooth_h, e0=([0.3], [-0.2]), horizon=1.0)
    assert np.max(np.abs(np.diff(sign["v"][:, 0]))) > 3.0  # +-K at the sample rate


@pytest.mark.parametrize("name", ["sw_bl", "sw_st", "dec_bl", "cen_bl", "cen_st"])
def test_variants_track_on_the_smart3s2_and_chatter_less(name):
    setup = build(Scenario().replace(horizon_s=0.6))
    base = summarize(simulate(setup, name.split("_")[0]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = simulate(setup, name)
    m = summarize(r)
    assert r.strategy == name
    assert abs(r["e"][-1, 0]) < 0.5 * abs(r["e"][0, 0])
    assert np.max(np.abs(r["e"][-1, 1:])) < 1e-3
    # Less torque chattering than the sign law on every joint.
    assert np.all(np.array(m.tau_total_variation_per_s) < np.array(base.tau_total_variation_per_s))
    if name.endswith("_bl"):
        late = r["t"] > 0.3
        width = np.where(r["mode_flag"][late] == 1, setup.scenario.mode1.boundary_width,
                         setup.scenario.mode2.boundary_width)
        assert np.all(np.abs(r["Sigma"][late]) <= width[:, None] * 1.05)


def test_variants_run_compiled():
    setup = build(Scenario().replace(horizon_s=0.02))
    assert simulate(setup, "sw_bl", engine="fast").facts["engine"] == "fast"
