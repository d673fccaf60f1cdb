"""Each ISM piece on a perturbed double integrator de1 = e2, de2 = v + h(t) with known h.

The plant is integrated exactly over each hold interval (v + h held), so the only errors are
those of the sampled sliding mode itself. With sample time T, gain K and H = sup|h|:

- sliding band: |Sigma[k+1] - Sigma[k]| = T |u_ISM + h| + m T^2 / 2 |v + h| per step, so once
  Sigma has crossed zero it stays within T (K + H) + m T^2 (V + H) / 2, V = sup|v|;
- estimator: h_hat - F[h] = F[dSigma / T] with F the filter, bounded by 2 sup|Sigma| / mu (Abel
  summation), and |F[h] - h| <= mu sup|dh/dt| + T sup|dh/dt| after the start-up term
  exp(-t / mu) H has decayed.
"""

import numpy as np
import pytest

from ism_robot.control import EquivalentControlFilter, IntegralSlidingMode

T = 5e-5
MU = 0.01


def run_double_integrator(ism, h_of_t, *, e0, horizon):
    n_steps = int(round(horizon / T))
    state = ism.new_state()
    e1, e2 = np.array(e0[0], dtype=float), np.array(e0[1], dtype=float)
    ism.start(state, e1, e2)
    log = {k: np.empty((n_steps, e1.size)) for k in ("Sigma", "h_hat", "h", "v", "e1")}
    for k in range(n_steps):
        h = h_of_t(k * T)
        v = ism.step(state, e1, e2)
        log["Sigma"][k], log["h_hat"][k], log["h"][k], log["v"][k], log["e1"][k] = state.Sigma, state.h_hat, h, v, e1
        a = v + h
        e1, e2 = e1 + T * e2 + 0.5 * T**2 * a, e2 + T * a
    log["t"] = np.arange(n_steps) * T
    return log


def make_ism(K, kp=20.0, kd=9.0, m=1.0):
    return IntegralSlidingMode.from_gains(kp=kp, kd=kd, K=np.atleast_1d(K), m=m, mu=MU, dt=T)


def smooth_h(t):
    return np.array([1.0 + 0.5 * np.sin(2.0 * t)])  # H = 1.5, sup|dh/dt| = 1


def test_pieces_compute_their_formulas():
    from ism_robot.kernels import pieces

    # One sample of the loop: u = -3*1 - 2*(-2) = 1, sigma = 2*1 - 2 = 0, Sigma = 0 + phi = -0.5.
    K, a, b = np.array([4.0]), np.zeros(1), np.zeros(1)
    from ism_robot.kernels import layout

    phi, w, out = np.array([-0.5]), np.zeros(1), np.zeros((5, 1))
    filt = np.zeros((layout.FILTER_STATES, 1))
    filt[0, 0] = 0.25  # u~ of the paper's filter
    alpha = EquivalentControlFilter(mu=0.01, dt=T).gain
    filter_parameters = np.zeros(layout.FILTER_SLOTS)
    filter_parameters[0] = alpha
    fail = np.zeros(layout.NFAIL)
    nominal_parameters = np.zeros(layout.NOMINAL_SLOTS)
    nominal_parameters[:2] = 3.0, 2.0  # KP, KD of the PD
    nominal_state = np.zeros((layout.NOMINAL_STATES, 1))
    assert pieces.ism_step(pieces.compiled_address(pieces.pd_nominal, pieces.NOMINAL_SIGNATURE), nominal_parameters,
                           nominal_state, 9.0, 2.0, T, K, a, b, pieces.law_address(pieces.sign_law), 1.0,
                           pieces.compiled_address(pieces.first_order_filter, pieces.FILTER_SIGNATURE),
                           filter_parameters, 4.0, np.array([1.0]), np.array([-2.0]), phi, filt, w, out, fail)
    assert not fail.any()
    v, sigma, Sigma, h_hat, u_ism = out[:, 0]
    assert (sigma, Sigma, u_ism, v, h_hat) == (0.0, -0.5, 4.0, 5.0, -0.25)
    assert phi[0] == pytest.approx(-0.5 + T * -(2.0 * -2.0 + 1.0))  # dphi/dt = -(m e2 + u)
    assert filt[0, 0] == pytest.approx(0.25 + alpha * (4.0 - 0.25))
    assert alpha == pytest.approx(1 - np.exp(-T / 0.01))
    # The PID nominal: u = -3*1 - 2*(-2) - 5 z with z = 0.5 held, then z += T e1.
    z = np.array([0.5, 0.0])
    assert pieces.pid_nominal(1.0, -2.0, np.array([3.0, 2.0, 5.0, 0.0]), z, T) == 1.0 - 2.5
    assert z[0] == pytest.approx(0.5 + T)
    assert pieces.boundary_layer_law(0.05, 4.0, 0.1, 0.0, 0.0, T) == (-2.0, 0.0)
    assert pieces.boundary_layer_law(-3.0, 4.0, 0.1, 0.0, 0.0, T) == (4.0, 0.0)
    u, w_next = pieces.super_twisting_law(0.25, 0.0, 2.0, 10.0, 1.0, T)
    assert (u, w_next) == (pytest.approx(-2.0 * 0.5 + 1.0), pytest.approx(1.0 - T * 10.0))
    # The filter is exact for a held input: after one mu it is at 1 - 1/e of a step.
    ism = IntegralSlidingMode.from_gains(kp=0.0, kd=0.0, K=[1.0], m=0.0, mu=0.01, dt=T)
    state = ism.new_state()
    ism.start(state, np.zeros(1), np.zeros(1))
    for _ in range(int(round(0.01 / T))):
        ism.step(state, np.zeros(1), np.zeros(1))  # Sigma = 0: sgn 0 = 0, u_ISM = 0: no input
    assert state.u_filtered[0] == 0.0
    state.phi[:] = -1.0  # Sigma = -1 from now on: u_ISM = +1 held
    for _ in range(int(round(0.01 / T))):
        ism.step(state, np.zeros(1), np.zeros(1))
    assert state.u_filtered[0] == pytest.approx(1 - np.exp(-1), rel=1e-9)


def test_sigma_is_zero_at_t0_and_sliding_is_kept_while_K_exceeds_sup_h():
    K, H = 2.0, 1.5
    ism = make_ism(K)
    log = run_double_integrator(ism, smooth_h, e0=([0.3], [-0.2]), horizon=2.0)
    assert log["Sigma"][0, 0] == 0.0
    V = np.max(np.abs(log["v"]))
    band = T * (K + H) + 0.5 * ism.manifold.m * T**2 * (V + H)
    assert np.max(np.abs(log["Sigma"])) <= band * (1 + 1e-9)
    # In sliding the error follows the nominal closed loop: it decays.
    assert abs(log["e1"][-1, 0]) < 0.05 * 0.3


def test_sliding_is_lost_when_K_is_below_sup_h():
    """The same check fails when the existence condition K > |h| is violated."""
    ism = make_ism(1.0)  # h reaches 1.5
    log = run_double_integrator(ism, smooth_h, e0=([0.3], [-0.2]), horizon=2.0)
    band = T * (1.0 + 1.5) + T**2 * 10
    assert np.max(np.abs(log["Sigma"])) > 100 * band


def test_estimator_recovers_h_once_the_filter_has_settled():
    K, H, dh = 2.0, 1.5, 1.0
    ism = make_ism(K)
    log = run_double_integrator(ism, smooth_h, e0=([0.3], [-0.2]), horizon=2.0)
    settled = log["t"] >= 5 * MU
    sup_sigma = np.max(np.abs(log["Sigma"]))
    tolerance = 2 * sup_sigma / MU + (MU + T) * dh + np.exp(-5) * H
    error = np.max(np.abs(log["h_hat"][settled] - log["h"][settled]))
    assert error <= tolerance
    assert tolerance < 0.05 * H  # the bound is informative: under 5 % of H
    # Against h passed through the same filter the only error left is the ripple term.
    filtered = np.zeros_like(log["h"])
    alpha = ism.estimator.gain
    for k in range(1, len(filtered)):
        filtered[k] = filtered[k - 1] + alpha * (log["h"][k - 1] - filtered[k - 1])
    assert np.max(np.abs(log["h_hat"][settled] - filtered[settled])) <= 2 * sup_sigma / MU


def test_constant_disturbance_is_estimated_to_the_ripple_bound():
    ism = make_ism(np.array([3.0, 3.0]))
    h = np.array([2.0, -1.0])
    log = run_double_integrator(ism, lambda t: h, e0=([0.1, -0.1], [0.0, 0.0]), horizon=1.0)
    settled = log["t"] >= 10 * MU  # start-up term exp(-10) * 2 < 1e-4
    sup_sigma = np.max(np.abs(log["Sigma"]), axis=0)
    assert np.all(np.abs(log["h_hat"][settled] - h) <= 2 * sup_sigma / MU + 1e-4)


def test_loops_do_not_share_state():
    ism = make_ism(2.0)
    a, b = ism.new_state(), ism.new_state()
    ism.start(a, np.array([1.0]), np.array([0.0]))
    ism.start(b, np.array([-1.0]), np.array([0.0]))
    assert a.phi[0] == -1.0 and b.phi[0] == 1.0


def test_laws_are_chosen_from_their_registry_and_an_unknown_one_is_refused_naming_its_key():
    from ism_robot import Scenario, build, simulate
    from ism_robot.control import LAWS, CompiledLaw, SignLaw, register_law
    from ism_robot.errors import InputError
    from ism_robot.kernels import pieces

    assert {"sign", "boundary_layer", "super_twisting"} <= set(LAWS)
    assert isinstance(LAWS["sign"](np.ones(3), width=0.1, dt=T), SignLaw)
    with pytest.raises(InputError, match=r"'mode2.law': unknown law 'nope'; available: boundary_layer, sign"):
        simulate(build(Scenario().replace(horizon_s=0.01, **{"mode2.law": "nope"})), "dec")  # every strategy
    saved = dict(LAWS)
    try:  # a registered law runs by name, as the built-ins do
        register_law("sign_again", lambda K, *, width, dt: CompiledLaw(pieces.sign_law, K=K))
        setup = build(Scenario().replace(horizon_s=0.05, **{"mode1.law": "sign_again", "mode2.law": "sign_again"}))
        np.testing.assert_array_equal(simulate(setup, "sw")["tau"],
                                      simulate(build(Scenario().replace(horizon_s=0.05)), "sw")["tau"])
    finally:
        LAWS.clear()
        LAWS.update(saved)
