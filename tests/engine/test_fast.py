"""The fast engine runs the reference engine's loop: same numbers, or an explicit fallback."""

import warnings

import numpy as np
import pytest

from ism_robot import Scenario, build, config, simulate, summarize
from ism_robot.control import DecentralizedISM, available, register


@pytest.fixture(scope="module")
def setup():
    return build(Scenario().replace(horizon_s=0.6))


@pytest.mark.parametrize("name", ["sw", "dec", "cen"])
def test_fast_engine_agrees_with_the_reference_engine(setup, name):
    ref = simulate(setup, name)
    fast = simulate(setup, name, engine="fast")
    assert fast.facts["engine"] == "fast" and ref.facts["engine"] == "reference"
    # Same formulas in the same order: only the dynamics' rounding differs (numba's RNEA against
    # Pinocchio's, ~1e-14), and no sign of Sigma flips over this horizon.
    np.testing.assert_array_equal(np.sign(fast["Sigma"]), np.sign(ref["Sigma"]))
    np.testing.assert_array_equal(fast["mode_flag"], ref["mode_flag"])
    for key in ("q", "dq", "e"):
        np.testing.assert_allclose(fast[key], ref[key], rtol=0, atol=1e-12)
    scale = np.max(np.abs(ref["tau"]), axis=0)
    np.testing.assert_allclose(fast["tau"], ref["tau"], rtol=0, atol=1e-12 * scale.max())
    np.testing.assert_allclose(fast["h_hat"], ref["h_hat"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast["p_sw"], ref["p_sw"], rtol=1e-12, atol=1e-12, equal_nan=True)
    assert fast.facts["switch_times_s"] == pytest.approx(ref.facts["switch_times_s"])
    a, b = summarize(fast), summarize(ref)
    for ja, jb in zip(a["joints"], b["joints"]):
        for key in ("e_rms", "tau_rms"):
            assert ja[key] == pytest.approx(jb[key], rel=1e-9)
    assert a["controller_us_per_step"] == {"mode1": None, "mode2": None}  # not measured there


def test_fast_engine_with_saturation_and_substeps():
    scenario = config.from_dict({"horizon_s": 0.2, "saturation": {"enabled": True}, "plant": {"substeps": 2},
                                 "mismatch": {"payload_kg": 2.0, "mass_scale": 1.05}})
    setup = build(scenario)
    ref, fast = simulate(setup, "sw"), simulate(setup, "sw", engine="fast")
    np.testing.assert_allclose(fast["q"], ref["q"], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(fast["mode_flag"], ref["mode_flag"])


def test_every_registered_strategy_runs_fast_or_says_it_falls_back(setup):
    @register
    class Custom(DecentralizedISM):
        """A subclass the kernel does not know."""

        name = "test_custom_dec"

    short = build(Scenario().replace(horizon_s=0.05))
    for name in available():
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = simulate(short, name, engine="fast")
        if result.facts["engine"] == "reference":
            assert "fast engine unavailable" in result.facts["engine_note"]
            assert any("fast engine unavailable" in str(w.message) for w in caught)
        else:
            assert result.facts["engine"] == "fast"
    assert simulate(short, "test_custom_dec", engine="fast").facts["engine"] == "reference"
    assert simulate(short, "sw", engine="fast").facts["engine"] == "fast"


def test_metrics_only_run_equals_the_summary_of_a_full_run(setup):
    from ism_robot.engine.fast import run_metrics

    full = summarize(simulate(setup, "sw", engine="fast"))
    lean = run_metrics(setup, "sw", chunk=777)  # chunk boundaries anywhere
    assert lean["switch_times_s"] == pytest.approx(full["switch_times_s"])
    for a, b in zip(lean["joints"], full["joints"]):
        for key, value in b.items():
            assert a[key] == pytest.approx(value, rel=1e-12), key
    for mode, value in full["estimator_rel_error"].items():
        assert (value is None and lean["estimator_rel_error"][mode] is None) or \
            lean["estimator_rel_error"][mode] == pytest.approx(value, rel=1e-12)
    assert lean["max_abs_sigma_int"] == pytest.approx(full["max_abs_sigma_int"])
