"""Shared fixtures. Nothing here reads ../shared: the tests use only what the package ships."""

import pytest

from ism_robot import build, config, load_robot


@pytest.fixture(scope="session")
def robot():
    return load_robot()


@pytest.fixture(scope="session")
def short_scenario():
    """The paper's scenario on a 0.3 s horizon: the initial transient and the first switch; the
    reaching phase judged to end at 0.15 s (Dec is back in its band by 0.14 s)."""
    return config.from_dict({"horizon_s": 0.3, "checks": {"reaching_s": 0.15}})


@pytest.fixture(scope="session")
def short_setup(short_scenario):
    return build(short_scenario)
