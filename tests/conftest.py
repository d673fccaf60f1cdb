"""Shared fixtures. Nothing here reads ../shared: the tests use only what the package ships."""

import pytest

from ism_robot import Scenario, build, load_robot


@pytest.fixture(scope="session")
def robot():
    return load_robot()


@pytest.fixture(scope="session")
def short_scenario():
    """The paper's scenario on a 0.3 s horizon: the initial transient and the first switch."""
    return Scenario().replace(horizon_s=0.3)


@pytest.fixture(scope="session")
def short_setup(short_scenario):
    return build(short_scenario)
