"""The plant's pieces: one hold interval, noise stream, payload picked up mid-run, Levant's differentiator."""

import numpy as np
import pytest

from ism_robot import build, config, simulate
from ism_robot.plant import LevantDifferentiator, PlantState, Sensor


def test_noise_is_one_stream_whatever_the_draw_sizes():
    a = Sensor(q_std=1.0, dq_std=2.0, rng=np.random.default_rng(5), n=3, block=7)
    b = Sensor(q_std=1.0, dq_std=2.0, rng=np.random.default_rng(5), n=3, block=7)
    chunks = np.concatenate([a.noise(3), a.noise(11), a.noise(1)])
    state = PlantState(np.zeros(3), np.zeros(3))
    steps = np.array([np.stack(b.measure(state)) for _ in range(15)])
    np.testing.assert_array_equal(chunks, steps)
    # Into given arrays, contiguous (as the batched engine) or strided, after a measure().
    c = Sensor(q_std=1.0, dq_std=2.0, rng=np.random.default_rng(5), n=3, block=7)
    first = np.stack(c.measure(state))
    rows, strided = np.zeros((2, 14, 2, 3)), np.zeros((14, 2, 2, 3))
    c.noise(9, out=rows[1, :9])
    c.noise(5, out=strided[:5, 1])
    np.testing.assert_array_equal(np.concatenate([first[None], rows[1, :9], strided[:5, 1]]), steps)
    assert not rows[0].any() and not rows[1, 9:].any() and not strided[:, 0].any()


def test_levant_differentiates_a_smooth_signal_exactly_in_finite_time():
    dt, L = 1e-4, 10.0  # |f''| = 4 <= L
    diff = LevantDifferentiator(lipschitz=L, dt=dt, n=1)
    t = np.arange(30000) * dt
    estimate = np.array([diff(np.array([np.sin(2 * tk)]))[0] for tk in t])
    late = t > 1.0
    # Discrete RED accuracy is O(L dt); without noise the error is far below the signal's scale.
    assert np.max(np.abs(estimate[late] - 2 * np.cos(2 * t[late]))) < 20 * L * dt


def test_levant_velocity_feeds_the_centralized_loop_on_the_smart3s2():
    sc = config.from_dict({"horizon_s": 1.0, "sensor": {"velocity": "levant", "levant_lipschitz": 50.0}})
    r = simulate(build(sc), "cen")
    assert abs(r["e"][-1, 0]) < 0.5 * abs(r["e"][0, 0])
    assert np.max(np.abs(r["e"][-1, 1:])) < 1e-3


def test_unknown_velocity_source_is_named():
    from ism_robot import InputError

    with pytest.raises(InputError, match="sensor.velocity"):
        config.from_dict({"sensor": {"velocity": "guess"}})


def _oracle_interval(model, q, dq, tau, viscous, coulomb, vs, dt, substeps):
    """The hold interval in plain numpy and Pinocchio: substeps of dq += h ddq, q += h dq."""
    import pinocchio as pin

    data, h, first = model.createData(), dt / substeps, None
    q, dq = q.copy(), dq.copy()
    for _ in range(substeps):
        ddq = pin.aba(model, data, q, dq, tau - viscous * dq - coulomb * np.tanh(dq / vs)).copy()
        first = ddq if first is None else first
        dq = dq + h * ddq
        q = q + h * dq
    return q, dq, first


@pytest.mark.parametrize("substeps", [1, 5])
def test_one_hold_interval_of_the_plant_is_the_oracle_in_both_engines(substeps):
    """The reference engine's plant (Pinocchio's aba in the substep loop's Python source) and the
    compiled loop (the generated ABA) step one interval of the stiff Coulomb plant with a payload
    as the oracle does."""
    scenario = config.from_dict({"plant": {"coulomb_friction": True, "substeps": substeps},
                                 "mismatch": {"payload_kg": 2.0}})
    setup = build(scenario)
    plant, rng = setup.new_plant(), np.random.default_rng(3)
    q, dq, tau = rng.uniform(-1, 1, 3), rng.uniform(-0.01, 0.01, 3), rng.uniform(-200, 200, 3)
    want_q, want_dq, want_ddq = _oracle_interval(plant.model, q, dq, tau, plant.viscous, plant.coulomb,
                                                 plant.coulomb_velocity, plant.dt, substeps)
    state = PlantState(q.copy(), dq.copy())
    ddq = plant.step(state, tau)
    for got, want in ((state.q, want_q), (state.dq, want_dq), (ddq, want_ddq)):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    # The compiled loop with the generated articulated-body algorithm, as the driver calls it.
    from ism_robot.control import make
    from ism_robot.engine import plan
    from ism_robot.kernels import pieces

    model = plan.batch([setup], [make("dec", setup)]).plant
    q_c, dq_c, ddq_c, net, fric, substep = q.copy(), dq.copy(), *(np.empty(3) for _ in range(4))
    pieces.hold_interval(pieces.forward_dynamics, model, q_c, dq_c, tau, plant.viscous, plant.coulomb,
                         plant.coulomb_velocity, substeps, plant.dt, net, fric, ddq_c, substep)
    for got, want in ((q_c, want_q), (dq_c, want_dq), (ddq_c, want_ddq)):
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)
