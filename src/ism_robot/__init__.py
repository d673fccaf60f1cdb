"""ism_robot: integral sliding mode switched-structure control of robot manipulators.

Implements and extends Ferrara, Incremona, Sangiovanni, "Integral Sliding Mode Based Switched
Structure Control Scheme for Robot Manipulators", on Pinocchio, with the COMAU SMART3-S2 bundled.

Data flows one way: scenario -> setup (robot, plant, reference, strategy) -> simulate -> Result
-> metrics.
"""

from .config import Scenario
from .control import available as available_strategies
from .errors import InputError, SimulationError
from .metrics import summarize
from .reference import TrapezoidalProfile
from .results import Result
from .robot import Robot, load_robot
from .setup import Setup, build
from .simulate import simulate

try:
    from importlib.metadata import version as _version

    __version__ = _version("ism_robot")
except Exception:  # pragma: no cover - source tree without installation
    __version__ = "unknown"

__all__ = [
    "InputError",
    "Result",
    "Robot",
    "Scenario",
    "Setup",
    "SimulationError",
    "TrapezoidalProfile",
    "available_strategies",
    "build",
    "load_robot",
    "simulate",
    "summarize",
]
