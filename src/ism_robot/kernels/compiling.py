"""Saying when the compiled layer compiles, which only a first run does.

numba compiles the driver and a robot's generated dynamics on their first use and caches the
machine code on disk; later processes load it in a fraction of a second. A first run therefore
waits several seconds before its first sample, with nothing to show for it. :func:`compiling`
wraps a compile-or-load: if it is still busy after :data:`ANNOUNCE_AFTER_S` (far longer than a
load from the cache takes), it tells the listeners (the CLI prints one line) and logs it.
"""

from __future__ import annotations

import logging
import threading
from contextlib import contextmanager

ANNOUNCE_AFTER_S = 1.0
"""A load from numba's cache takes 0.1-0.3 s here, a compile 1-10 s."""

_LISTENERS: list = []
_LOG = logging.getLogger("ism_robot")


def add_listener(listener) -> None:
    """Call ``listener(what)`` whenever a compile is under way (``what`` names it)."""
    _LISTENERS.append(listener)


def remove_listener(listener) -> None:
    """Undo :func:`add_listener`."""
    _LISTENERS.remove(listener)


def _announce(what: str) -> None:
    _LOG.info("compiling %s (a first run; later runs load it from the cache)", what)
    for listener in list(_LISTENERS):
        listener(what)


@contextmanager
def compiling(what: str):
    """Announce ``what`` if the block is still running after :data:`ANNOUNCE_AFTER_S`."""
    timer = threading.Timer(ANNOUNCE_AFTER_S, _announce, (what,))
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()
