"""The messages' words: a count and its noun agree."""

import pytest

from ism_robot import Scenario, build
from ism_robot.errors import InputError, counted


def test_a_count_and_its_noun_agree():
    assert counted(1, "joint") == "1 joint" and counted(3, "joint") == "3 joints"
    assert counted(0, "entry", "entries") == "0 entries" and counted(1, "entry", "entries") == "1 entry"


def test_a_key_with_one_entry_says_so():
    with pytest.raises(InputError, match=r"'initial\.q' has 1 entry; the robot has 3 joints"):
        build(Scenario().replace(**{"initial.q": [0.1]}))
