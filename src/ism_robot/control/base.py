"""The strategy interface, the per-step diagnostics every strategy fills in, and the registry.

A strategy (Gymnasium-style registry, Pinocchio-style Model/Data split) holds parameters only.
Everything that changes during a run lives in the state object it creates with
:meth:`Strategy.new_state`; :meth:`Strategy.start` initialises it at t0 and
:meth:`Strategy.compute` maps one sampled measurement to the torque held over the next interval.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from ..errors import InputError

if TYPE_CHECKING:
    from ..setup import Setup

MODE_DEC = 1  # Mode 1, decentralized (flag +1 in the paper's Fig. 2)
MODE_CEN = 2  # Mode 2, centralized (flag -1)


@dataclass
class StepInfo:
    """What a strategy reports about its last computed sample (shape (n,) arrays).

    Attributes
    ----------
    mode
        Active mode: 1 (decentralized) or 2 (centralized).
    scale
        Error-coordinate scale of the active mode (Kr in Mode 1, motor side; ones in Mode 2), so
        that the mode's error model reads scale * (ddq_ref - ddq) = v + h.
    v, sigma, Sigma, h_hat
        Auxiliary input, sliding variable, integral sliding variable and perturbation estimate,
        in the active mode's coordinates.
    p_sw, threshold
        Switching index and the threshold it is compared with (NaN without a switching block).
    """

    n: int
    mode: int = MODE_DEC
    scale: np.ndarray = field(init=False)
    v: np.ndarray = field(init=False)
    sigma: np.ndarray = field(init=False)
    Sigma: np.ndarray = field(init=False)
    h_hat: np.ndarray = field(init=False)
    p_sw: float = float("nan")
    threshold: float = float("nan")

    def __post_init__(self) -> None:
        self.scale = np.ones(self.n)
        self.v, self.sigma, self.Sigma, self.h_hat = (np.zeros(self.n) for _ in range(4))


class Strategy(ABC):
    """A control strategy: parameters here, run-time state in :meth:`new_state`'s object."""

    name: ClassVar[str] = ""
    """Registry name (``ism-robot run --strategy NAME``)."""
    modes: ClassVar[tuple[int, ...]] = ()
    """Modes the strategy may use (1, 2 or both)."""

    @classmethod
    @abstractmethod
    def from_setup(cls, setup: "Setup") -> "Strategy":
        """Build the strategy from a scenario's setup (gains, robot, controller model)."""

    @abstractmethod
    def new_state(self):
        """A fresh state object; it has an ``info`` attribute of type :class:`StepInfo`."""

    @abstractmethod
    def start(self, state, t: float, q: np.ndarray, dq: np.ndarray, q_ref: np.ndarray, dq_ref: np.ndarray) -> None:
        """Initialise ``state`` at t0 from the first measurement and reference."""

    @abstractmethod
    def compute(
        self, state, t: float, q: np.ndarray, dq: np.ndarray, q_ref: np.ndarray, dq_ref: np.ndarray
    ) -> np.ndarray:
        """Joint torque, shape (n,), to hold over the next sample interval; updates ``state``.

        Parameters
        ----------
        state
            From :meth:`new_state`, started with :meth:`start`.
        t
            Sample time, s.
        q, dq
            Measured joint positions and velocities, shape (n,).
        q_ref, dq_ref
            Reference positions and velocities, shape (n,).
        """


_REGISTRY: dict[str, type[Strategy]] = {}


def register(cls: type[Strategy]) -> type[Strategy]:
    """Class decorator: make a strategy available by its ``name`` to the CLI and config files."""
    if not cls.name:
        raise ValueError(f"{cls.__name__} has no name")
    if cls.name in _REGISTRY and _REGISTRY[cls.name] is not cls:
        raise ValueError(f"strategy name '{cls.name}' is already registered by {_REGISTRY[cls.name].__name__}")
    _REGISTRY[cls.name] = cls
    return cls


def available() -> list[str]:
    """Registered strategy names."""
    return sorted(_REGISTRY)


def strategy_class(name: str) -> type[Strategy]:
    """The registered strategy class for ``name`` (case-insensitive).

    Raises
    ------
    InputError
        If no strategy has that name.
    """
    key = str(name).lower()
    if key not in _REGISTRY:
        raise InputError(f"unknown strategy '{name}'; available: {', '.join(available())}")
    return _REGISTRY[key]


def make(name: str, setup: "Setup") -> Strategy:
    """Build the registered strategy ``name`` for ``setup``, wrapped in torque saturation if the
    scenario asks."""
    strategy = strategy_class(name).from_setup(setup)
    if setup.scenario.saturation.enabled:
        from .wrappers import TorqueSaturation

        strategy = TorqueSaturation(strategy, setup.robot.torque_limit)
    return strategy
