"""The result type: validation, save/load round trip, atomic writes."""

import numpy as np
import pytest

from ism_robot import InputError, Result, simulate


@pytest.fixture(scope="module")
def result(short_setup):
    return simulate(short_setup, "sw")


def test_round_trip_keeps_arrays_scenario_seed_versions(result, tmp_path):
    path = result.save(tmp_path / "r.npz")
    back = Result.load(path)
    assert back.strategy == result.strategy and back.seed == result.seed
    assert back.scenario == result.scenario and back.versions == result.versions
    assert back.facts["switch_times_s"] == result.facts["switch_times_s"]
    for name, value in result.series.items():
        np.testing.assert_array_equal(back[name], value)


def test_time_is_the_first_axis_and_series_are_labelled(result):
    n = result.n_samples
    assert result["t"].shape == (n,) and result["q"].shape == (n, 3) and result["p_sw"].shape == (n,)
    np.testing.assert_allclose(np.diff(result["t"]), result.sample_time)


def test_inconsistent_series_are_rejected(result):
    series = dict(result.series)
    series["q"] = series["q"][:-1]
    with pytest.raises(InputError, match="'q'"):
        Result(strategy="sw", series=series, scenario=result.scenario, seed=0)


def test_failed_save_leaves_no_file(result, tmp_path, monkeypatch):
    target = tmp_path / "r.npz"

    def explode(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(np, "savez_compressed", explode)
    with pytest.raises(RuntimeError):
        result.save(target)
    assert list(tmp_path.iterdir()) == []


def test_loading_something_else_is_a_clear_error(tmp_path):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(InputError, match="junk.npz"):
        Result.load(junk)
    with pytest.raises(InputError, match="absent.npz"):
        Result.load(tmp_path / "absent.npz")
