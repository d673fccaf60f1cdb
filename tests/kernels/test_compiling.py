"""A compile still running after a second is announced once; a load from the cache is not."""

import time

from ism_robot.kernels import compiling


def test_a_long_block_is_announced_and_a_short_one_is_not(monkeypatch):
    monkeypatch.setattr(compiling, "ANNOUNCE_AFTER_S", 0.2)
    heard = []
    compiling.add_listener(heard.append)
    try:
        with compiling.compiling("quick"):
            pass
        with compiling.compiling("slow"):
            time.sleep(0.6)
        time.sleep(0.3)  # past the quick block's deadline: its announcement was cancelled
    finally:
        compiling.remove_listener(heard.append)
    assert heard == ["slow"]
