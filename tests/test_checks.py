"""Checks: the discrete sliding band, toggling, the warnings, and the paper's scenario as printed."""

import numpy as np
import pytest

from ism_robot import Scenario, build, config, paper, simulate, summarize
from ism_robot.analysis.band import sliding_band
from ism_robot.checks import assess, inadmissible, judge, toggles

from .test_metrics_records import metrics_with


@pytest.fixture(scope="module")
def paper_runs():
    """Dec and Cen over the paper's full 10 s (fast engine)."""
    setup = build(Scenario())
    return setup, {name: simulate(setup, name, engine="fast") for name in ("dec", "cen")}


def test_the_paper_scenario_is_the_model_as_printed():
    setup = build(Scenario())
    assert list(setup.scenario.mode1.K) == paper.TABLE_I_K["mode1"]
    assert list(setup.scenario.mode2.K) == paper.TABLE_I_K["mode2"]
    assert setup.scenario.switching.t_max == paper.SECTION_V["t_max"]
    assert setup.scenario.switching.a_min == paper.SECTION_V["a_min"]
    # eq. (2)-(3): viscous friction only, in the plant and in n-hat; Fs stays in the robot data.
    np.testing.assert_array_equal(setup.robot.coulomb_friction, 0.0)
    np.testing.assert_array_equal(setup.controller_coulomb_friction, 0.0)
    assert np.all(setup.robot.viscous_friction > 0)
    coulomb = build(config.from_dict({"plant": {"coulomb_friction": True}}))
    np.testing.assert_allclose(coulomb.robot.coulomb_friction, [66.3430, 14.7050, 8.2911])


def test_nominal_inertia_comes_from_the_controller_model():
    plain = build(Scenario())
    heavier = build(config.from_dict({"mismatch": {"mass_scale": 1.2}}))
    assert not np.allclose(heavier.nominal_inertia, plain.nominal_inertia)
    np.testing.assert_allclose(plain.nominal_inertia, plain.robot.mean_inertia_diagonal())


def test_dec_and_cen_keep_the_sliding_band_after_the_reaching_phase_with_table_i_gains(paper_runs):
    setup, runs = paper_runs
    band = setup.sliding_band
    late = runs["dec"]["t"] >= setup.scenario.checks.reaching_s
    for name, row in (("dec", 0), ("cen", 1)):
        r = runs[name]
        assert np.all(np.abs(r["Sigma"][late]) <= band[row]), name
        m = summarize(r)
        checks = assess(m, r.scenario, label=name)
        assert checks["warnings"] == [] and not inadmissible(judge(m, r.scenario))
    # The band is tight enough to see a loss: the reaching phase itself is far outside it.
    early = ~late
    assert np.max(np.abs(runs["dec"]["Sigma"][early]) / band[0]) > 50


def test_a_lost_sliding_mode_is_reported_by_joint_and_mode():
    scenario = config.from_dict({"horizon_s": 1.0, "mode1": {"K": [1000.0, 500.0, 50.0]}})
    r = simulate(build(scenario), "dec", engine="fast")
    m = summarize(r)
    checks = assess(m, r.scenario, label="Dec")
    assert checks["sliding_kept"]["mode1"] == [True, True, False]
    assert any("Mode 1 on joint 3" in w for w in checks["warnings"])
    assert checks["gain_ok"]["mode1"][2] is False
    assert "sliding lost in mode1 on joint(s) [3]" in inadmissible(judge(m, r.scenario))[0]


def test_toggles_count_switches_a_dwell_apart():
    assert toggles([0.05, 5.0], 0.05, 5e-5) == 0
    assert toggles([0.05, 0.10005, 0.15, 3.0], 0.05, 5e-5) == 2
    assert toggles([], 0.05, 5e-5) == 0


def test_toggles_allow_for_the_index_period():
    """A decision comes at the first evaluation of the index after the dwell: with a 23.85 ms
    dwell and a 1 ms period the toggles of a designed scenario came 24.05 ms apart."""
    times = [0.02405 * k for k in range(1, 6)]
    assert toggles(times, 0.02385, 5e-5) == 0  # the period left out: none seen
    assert toggles(times, 0.02385, 5e-5, 1e-3) == 4
    assert toggles([0.05, 0.2], 0.02385, 5e-5, 1e-3) == 0


def test_the_switched_run_on_the_paper_scenario_switches_a_few_times_without_toggling():
    r = simulate(Scenario(), "sw", engine="fast")
    m = summarize(r)
    checks = assess(m, r.scenario)
    assert 2 <= m.n_switches <= 4 and checks["toggles"] == 0
    assert checks["warnings"] == []


def test_band_rows_are_in_each_modes_units():
    band = sliding_band(build(Scenario()))
    assert band.shape == (2, 3)
    assert np.all(band[0] > 10 * band[1])  # Mode 1 is motor side (x Kr), K in the hundreds


def test_each_law_brings_its_own_band_and_a_bad_hook_is_named():
    """The band of a run is its loops' laws' own (ReachingLaw.sliding_band) over the sampled
    reach: a boundary layer widens it to the layer plus the noise, a sign law keeps the reach; a
    plug-in's hook that gives no band per joint stops before the run, naming the law."""
    import dataclasses

    from ism_robot.analysis.band import noise_allowance
    from ism_robot.analysis.laws import strategy_band
    from ism_robot.control import CompiledLaw, make
    from ism_robot.errors import ComponentError
    from ism_robot.kernels import pieces

    setup = build(Scenario().replace(horizon_s=0.02))
    reach, noise = setup.sliding_band, noise_allowance(setup)
    np.testing.assert_array_equal(strategy_band(setup, make("sw", setup)), reach)
    widths = np.array([[setup.scenario.mode1.boundary_width], [setup.scenario.mode2.boundary_width]])
    np.testing.assert_array_equal(strategy_band(setup, make("sw_bl", setup)), np.maximum(reach, widths + noise))
    dec = make("dec_bl", setup)  # Dec runs Mode 1 only: Mode 2's row keeps the reach
    np.testing.assert_array_equal(strategy_band(setup, dec)[1], reach[1])

    class OneNumberBand(CompiledLaw):
        def sliding_band(self, reach, noise):
            return 1.0

    cen = make("cen", setup)
    cen.ism = dataclasses.replace(cen.ism, law=OneNumberBand(pieces.sign_law, np.asarray(setup.scenario.mode2.K)))
    with pytest.raises(ComponentError, match=r"Mode 2's reaching law 'sign_law': its sliding_band must give one "
                                             r"finite positive value per joint, shape \(3,\); got "):
        strategy_band(setup, cen)


def test_run_and_compare_warn_through_the_console_script(tmp_path):
    from .test_cli import cli

    scenario = tmp_path / "low_k.toml"
    scenario.write_text("[mode1]\nK = [1000.0, 500.0, 50.0]\n")
    proc = cli("run", "--strategy", "dec", "--engine", "fast", "--horizon", "1", "--config", str(scenario),
               "--out", str(tmp_path / "dec.npz"), "--no-progress")
    assert proc.returncode == 0, proc.stderr
    # Labelled as compare labels it (the paper's Dec), not by the registry name.
    assert "warning: Dec: sliding lost in Mode 1 on joint 3" in proc.stdout
    assert "warning: Dec: K <= sup|h| in Mode 1 on joint 3" in proc.stdout
    proc = cli("compare", "--engine", "fast", "--horizon", "1", "--strategies", "dec", "--config", str(scenario),
               "--no-progress")
    assert proc.returncode == 0, proc.stderr
    assert "warning: Dec: sliding lost in Mode 1 on joint 3" in proc.stdout
    assert "RMS values over different horizons" in proc.stdout  # 1 s beside the paper's 10 s, said


def test_the_judgement_is_a_typed_record_with_the_json_of_assess():
    from ism_robot.checks import Finding

    metrics = metrics_with(sigma_band_ratio={"mode1": [0.5, 2.0, 0.9], "mode2": None},
                           sup_abs_filtered_h={"mode1": [10.0, 20.0, 600.0], "mode2": None},
                           estimator_rel_error={"mode1": 0.3, "mode2": None})
    scenario = config.to_dict(Scenario())
    judged = judge(metrics, scenario)
    assert judged.findings == [Finding("sliding", "mode1", 2, 2.0, 1.0), Finding("gain", "mode1", 3, 600.0, 500.0),
                               Finding("estimator", "mode1", None, 0.3, 0.25)]
    assert judged.to_json(scenario, label="Dec") == assess(metrics, scenario, label="Dec")
    assert list(assess(metrics, scenario)) == ["sliding_kept", "gain_ok", "toggles", "warnings", "failed"]
    assert judged.findings[0].to_row() == {"check": "sliding", "mode": "mode1", "joint": 2, "value": 2.0, "bound": 1.0}
    assert judged.failed and assess(metrics, scenario)["failed"]
    assert inadmissible(judged) == ["sliding lost in mode1 on joint(s) [2]", "mode1 estimator 30 % off"]


# --- A check with no data says so and never passes --------------------------------------------

def test_a_horizon_within_the_reaching_phase_judges_nothing_and_does_not_pass():
    scenario = config.from_dict({"horizon_s": 0.2})  # checks.reaching_s = 0.3
    r = simulate(build(scenario), "dec", engine="fast")
    m = summarize(r)
    judged = judge(m, r.scenario)
    assert [f.check for f in judged.findings] == ["no_data"]
    checks = assess(m, r.scenario, label="Dec")
    assert checks["sliding_kept"] == {"mode1": None, "mode2": None}
    assert any("not verified: no sample after the reaching phase" in w for w in checks["warnings"])
    assert not judged.failed and not checks["failed"]  # not judged is no failure
    assert inadmissible(judged) == ["not judged: no sample after the reaching phase"]


def test_a_campaign_row_without_a_judged_sample_is_not_admissible():
    from ism_robot import campaign

    parsed = campaign.parse({"name": "short", "strategies": ["dec"], "horizon_s": 0.05, "chunk_runs": 2,
                             "parameters": {"seed": [0, 1]}})
    rows = campaign.run_chunk(parsed.chunks()[0], threads=1)
    assert [row["admissible"] for row in rows] == [False, False]
    assert all("no sample after the reaching phase" in row["inadmissible_because"] for row in rows)
    # Cen slides from t0: with samples after a shorter reaching phase it is judged, and passes.
    judged = campaign.parse({"name": "judged", "strategies": ["cen"], "horizon_s": 0.05, "chunk_runs": 1,
                             "parameters": {"checks.reaching_s": [0.02]}})
    row = campaign.run_chunk(judged.chunks()[0], threads=1)[0]
    assert row["admissible"], row["inadmissible_because"]


# --- Sliding judged from t0: the reaching phase as its own figure -------------------------------

def test_the_reaching_phase_is_reported_with_its_duration_and_peak(paper_runs):
    setup, runs = paper_runs
    reaching = setup.scenario.checks.reaching_s
    m = summarize(runs["dec"])
    phase = m.reaching_phase
    # The PD's kick at t0 throws every joint out of the band; each is back before reaching_s.
    assert all(0 < d < reaching for d in phase.duration_s)
    assert all(p > 10 for p in phase.peak_band_ratio)
    # From t0 the band ratio includes the reaching phase; after it, the check's own figure.
    assert m.sigma_band_ratio_from_t0["mode1"] == pytest.approx(phase.peak_band_ratio)
    assert all(a <= 1 < b for a, b in zip(m.sigma_band_ratio["mode1"], m.sigma_band_ratio_from_t0["mode1"]))
    assert m.sigma_band_ratio_from_t0["mode2"] is None
    # What the phase's end means: |Sigma| within the band from then to reaching_s, on every joint.
    r = runs["dec"]
    band = np.asarray(r.facts["sliding_band"])[0]
    for j, end in enumerate(phase.duration_s):
        window = (r["t"] >= end) & (r["t"] < reaching)
        assert np.all(np.abs(r["Sigma"][window, j]) <= band[j])
        assert np.abs(r["Sigma"][r["t"] < end, j]).max() > band[j]


def test_the_noise_allowance_is_reported_beside_the_band(paper_runs):
    from ism_robot.analysis.band import noise_allowance

    setup, runs = paper_runs
    m = summarize(runs["cen"])
    for mode in ("mode1", "mode2"):
        assert all(0 < x < b for x, b in zip(m.band_noise[mode], m.sliding_band[mode]))
    quiet = build(config.from_dict({"noise": {"q_std": 0.0, "dq_std": 0.0}}))
    np.testing.assert_array_equal(noise_allowance(quiet), 0.0)
    # The band is the reach plus the allowance: removing the noise removes exactly it.
    np.testing.assert_allclose(setup.sliding_band - noise_allowance(setup), quiet.sliding_band, rtol=1e-9)
