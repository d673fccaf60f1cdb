"""The README's plug-in examples (``examples/*.py``) imported for a test module, and every
registry put back as it was afterwards, so that what an example registers reaches no other test."""

import importlib.util
from contextlib import contextmanager
from pathlib import Path

from ism_robot.control import ACTUATORS, FILTERS, INDICES, LAWS, NOMINALS, RULES, base

FOLDER = Path(__file__).resolve().parents[1] / "examples"
REGISTRIES = (base._REGISTRY, RULES, FILTERS, INDICES, LAWS, ACTUATORS, NOMINALS)


@contextmanager
def imported(name: str):
    """``examples/<name>.py`` as a fresh module; the strategy, rule, filter, index, law,
    nominal-law and actuator registries are restored when the block ends."""
    saved = [dict(registry) for registry in REGISTRIES]
    spec = importlib.util.spec_from_file_location(f"{name}_example", FOLDER / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
        yield module
    finally:
        for registry, before in zip(REGISTRIES, saved):
            registry.clear()
            registry.update(before)
