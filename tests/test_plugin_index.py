"""The README's plug-in index (examples/plugin_index.py): a new compiled switching index that
takes the controller model's gravity and a per-joint row, chosen by name through
``switching.mode1_index``, runs compiled, single and batched, and equals a numpy oracle on
every series; the design evaluates it along the reference with the same compiled function."""

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from ism_robot import Scenario, build, simulate
from ism_robot.engine.batched import run_batch
from tests import examples, oracle
from tests.engine.test_fast import assert_equals_oracle

PEAK = {"switching.mode1_index": "peak_minus_gravity"}


@pytest.fixture(scope="module")
def plugin():
    with examples.imported("plugin_index") as module:
        yield module


class PeakMinusGravityOracle:
    """max_j |h_hat_j - (Kr / B-bar)_j g_j(q)| with Pinocchio's gravity, in numpy."""

    def __init__(self, model, gear_ratio, nominal_inertia):
        self.model, self.gain = model, np.asarray(gear_ratio) / np.asarray(nominal_inertia)

    def new_workspace(self):
        return self.model.createData()

    def __call__(self, workspace, h_hat, q):
        return float(np.max(np.abs(h_hat - self.gain * pin.computeGeneralizedGravity(self.model, workspace, q))))


def oracle_run(setup):
    sw = oracle.make("sw", setup)
    index = PeakMinusGravityOracle(setup.controller_model, setup.robot.gear_ratio, setup.nominal_inertia)
    sw.block = dataclasses.replace(sw.block, mode1_index=index)
    return oracle.run(setup, "sw", strategy=sw)


def test_the_plugin_index_runs_compiled_and_equals_its_oracle(plugin):
    setup = build(Scenario().replace(horizon_s=0.3, **PEAK))
    expected = oracle_run(setup)
    single = simulate(setup, "sw", engine="fast")
    assert single.facts["engine"] == "fast" and "engine_note" not in single.facts
    assert_equals_oracle(single.series, expected, "sw with peak_minus_gravity, compiled")
    assert_equals_oracle(run_batch([setup], "sw", full=True)["series"][0], expected, "peak index, batched B = 1")
    assert_equals_oracle(run_batch([setup, setup], "sw", full=True)["series"][1], expected, "peak index, batched")
    # A genuinely different index: the peak over joints exceeds their RMS.
    paper = simulate(build(Scenario().replace(horizon_s=0.3)), "sw")
    mode1 = single["mode_flag"] == 1
    assert np.nanmax(single["p_sw"][mode1]) > np.nanmax(paper["p_sw"][paper["mode_flag"] == 1])


def test_the_design_evaluates_the_plugin_index_along_the_reference(plugin):
    from ism_robot.analysis.laws import switching_indices_along_reference

    setup = build(Scenario().replace(horizon_s=0.3, **PEAK))
    t = np.linspace(0.0, 0.3, 7)
    rng = np.random.default_rng(1)
    h = {"t": t, "mode1": rng.normal(0, 100, (7, 3)), "mode2": rng.normal(0, 1, (7, 3))}
    index1, index2 = switching_indices_along_reference(setup, h)
    q, _, _ = setup.reference.sample(t)
    ref = PeakMinusGravityOracle(setup.controller_model, setup.robot.gear_ratio, setup.nominal_inertia)
    data = setup.controller_model.createData()
    np.testing.assert_allclose(index1, [ref(data, h["mode1"][k], q[k]) for k in range(7)], rtol=1e-12)
    np.testing.assert_allclose(index2, np.sqrt(np.mean(h["mode2"] ** 2, axis=1)), rtol=1e-12)


def test_design_takes_the_plugin_through_the_console_script_and_the_designed_sw_does_not_toggle(tmp_path):
    """With the paper's T_max (set for its RMS index) the peak index toggles; ``design --import``
    sets the thresholds from this index and verifies them, and the designed scenario keeps it."""
    import tomllib

    from tests.test_cli import cli

    plugin, config = str(examples.FOLDER / "plugin_index.py"), str(examples.FOLDER / "peak_index.toml")
    out = tmp_path / "designed.toml"
    proc = cli("design", "--import", plugin, "--config", config, "--out", str(out), "--no-progress")
    assert proc.returncode == 0, proc.stderr
    designed = tomllib.loads(out.read_text())
    assert designed["switching"]["mode1_index"] == "peak_minus_gravity"
    proc = cli("compare", "--import", plugin, "--config", str(out), "--horizon", "6", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    assert "Sw: 2 switch(es)" in proc.stdout and "toggled" not in proc.stdout + proc.stderr, proc.stdout
