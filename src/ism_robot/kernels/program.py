"""What the compiled driver runs for one scenario: the strategy's composition as arrays.

A strategy object fills a :class:`Program` with its parameters and components
(:meth:`ism_robot.control.base.Strategy.compile_into`: each mode's law and filter, each mode's
index, the rule); the engines add the plant's and the metrics' rows. :meth:`Program.addresses`
is the driver's table of the components' compiled code, :meth:`Program.check_complete` refuses
a composition the driver cannot run. The layouts are those of :mod:`.layout`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError, counted, shown
from . import layout as L
from .dynamics import for_model, no_dynamics
from .pieces import (ACTUATOR_SIGNATURE, FILTER_SIGNATURE, INDEX_SIGNATURE, LAW_SIGNATURE, NOMINAL_SIGNATURE,
                     RULE_SIGNATURE, compiled_address, first_order_filter, hysteresis_rule, ideal_actuator, pd_nominal,
                     rms_index, sign_law)

SIGNATURES = {L.C_NOMINAL: NOMINAL_SIGNATURE, L.C_NOMINAL + 1: NOMINAL_SIGNATURE,
              L.C_LAW: LAW_SIGNATURE, L.C_LAW + 1: LAW_SIGNATURE, L.C_RULE: RULE_SIGNATURE,
              L.C_FILTER: FILTER_SIGNATURE, L.C_FILTER + 1: FILTER_SIGNATURE,
              L.C_INDEX: INDEX_SIGNATURE, L.C_INDEX + 1: INDEX_SIGNATURE, L.C_ACTUATOR: ACTUATOR_SIGNATURE}
"""Each compiled component's numba signature, by its code (:data:`~.layout.COMPONENTS`)."""


class NotCompiled(NotImplementedError):
    """The strategy (or the scenario) has a part the compiled driver does not implement."""


@dataclass
class Program:
    """One scenario's parameters for the compiled driver.

    Attributes
    ----------
    P, PJ
        Scalar (NP,) and per-joint (NPJ, n) parameters.
    nominals
        The nominal law of Mode 1 and of Mode 2 (compiled functions of
        :data:`~.pieces.NOMINAL_SIGNATURE`); their parameters are ``P[P_NOMINAL:]``.
    laws
        The reaching law of Mode 1 and of Mode 2 (compiled functions of
        :data:`~.pieces.LAW_SIGNATURE`).
    rule
        The switching rule (a compiled function of :data:`~.pieces.RULE_SIGNATURE`); its
        parameters are ``P[P_RULE:]`` (:meth:`set_rule`).
    filters, time_constants
        The equivalent-control filter of Mode 1 and of Mode 2 (compiled functions of
        :data:`~.pieces.FILTER_SIGNATURE`; their parameters are ``P[P_FILTER:]``) and their time
        constants, s (0 for a mode the strategy does not set), which the metrics' settling
        windows are made of.
    indices
        The switching index of Mode 1 and of Mode 2 (compiled functions of
        :data:`~.pieces.INDEX_SIGNATURE`); their rows are ``PJ[J_INDEX:]``, whether they take
        the gravity ``P[P_INDEX_GRAVITY:]`` (:meth:`set_index`).
    actuator
        The actuator between the controller's torque and the plant (a compiled function of
        :data:`~.pieces.ACTUATOR_SIGNATURE`); its parameters are ``P[P_ACTUATOR:]``, its limits
        ``PJ[J_LIMIT]``, whether the loops' integrals are fed the applied control
        ``P[P_ANTI_WINDUP]`` (:meth:`set_actuator`). The ideal one by default.
    controller_model
        The Pinocchio model Mode 2, the gravity index and Mode 1's gravity feed-forward evaluate
        (:meth:`set_controller`); ``None`` if the strategy needs none of them.
    """

    n: int
    P: np.ndarray = field(init=False)
    PJ: np.ndarray = field(init=False)
    nominals: list = field(init=False)
    laws: list = field(init=False)
    rule: object = field(init=False)
    filters: list = field(init=False)
    time_constants: list = field(init=False)
    indices: list = field(init=False)
    actuator: object = field(init=False)
    controller_model: object = None
    _controller: tuple | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self.P = np.zeros(L.NP)
        self.P[L.P_SUBSTEPS] = 1.0
        self.P[L.P_VS] = np.nan  # the controller's, if it has a friction model; the engine sets the plant's
        self.PJ = np.zeros((L.NPJ, self.n))
        self.PJ[L.J_LIMIT] = np.inf
        self.PJ[L.J_BAND:L.J_BAND + 2] = np.inf
        self.PJ[L.J_GEAR] = 1.0
        self.nominals = [pd_nominal, pd_nominal]
        self.laws = [sign_law, sign_law]
        self.rule = hysteresis_rule
        self.filters = [first_order_filter, first_order_filter]
        self.time_constants = [0.0, 0.0]
        self.indices = [rms_index, rms_index]
        self.actuator = ideal_actuator
        for r in range(2):  # alpha = 1: the filter passes u_ISM through (a mode the strategy does not set)
            self.P[L.P_FILTER + r * L.FILTER_SLOTS] = 1.0

    def set_loop(self, mode: int, *, nominal, nominal_parameters, m: float, dt: float, K, a, b, law, estimator,
                 estimator_parameters, time_constant_s: float) -> None:
        """The ISM loop of ``mode`` (1 or 2): its nominal law with its parameters (at most
        :data:`~.layout.NOMINAL_SLOTS`), the manifold slope, its reaching law, and its
        equivalent-control filter with the filter's parameters (at most :data:`~.layout.FILTER_SLOTS`)."""
        r = mode - 1
        law_name = _named(L.C_LAW + r, law)
        K, a, b = (_signed_joint_values(x, self.n, f"{law_name}: {key}", "finite")
                   for x, key in ((K, "K"), (a, "a"), (b, "b")))
        self.P[L.P_NOMINAL + r * L.NOMINAL_SLOTS:L.P_NOMINAL + (r + 1) * L.NOMINAL_SLOTS] = slot_values(
            nominal_parameters, L.NOMINAL_SLOTS, _named(L.C_NOMINAL + r, nominal))
        self.nominals[r] = nominal
        self.P[L.P_M + r] = m
        self.P[L.P_DT] = dt
        self.PJ[L.J_K + r], self.PJ[L.J_LAW_A + r], self.PJ[L.J_LAW_B + r] = K, a, b
        self.laws[r] = law
        self.P[L.P_FILTER + r * L.FILTER_SLOTS:L.P_FILTER + (r + 1) * L.FILTER_SLOTS] = slot_values(
            estimator_parameters, L.FILTER_SLOTS, _named(L.C_FILTER + r, estimator))
        self.filters[r] = estimator
        given = time_constant_s
        mu = float(given) if isinstance(given, (int, float, np.floating, np.integer)) and not isinstance(given, bool) \
            else np.nan
        if not (np.isfinite(mu) and 0 <= mu <= MAX_TIME_CONSTANT_S):  # the metrics wait 5 of them to judge
            raise InputError(f"{_named(L.C_FILTER + r, estimator)}: its time constant must be a number of seconds "
                             f"from 0 to {MAX_TIME_CONSTANT_S:g}, got {shown(repr(given))}")
        self.time_constants[r] = mu

    def set_rule(self, function, parameters) -> None:
        """The switching rule and its parameters, in the order the rule reads them (at most
        :data:`~.layout.RULE_SLOTS`)."""
        self.P[L.P_RULE:L.P_RULE + L.RULE_SLOTS] = slot_values(parameters, L.RULE_SLOTS, _named(L.C_RULE, function))
        self.rule = function

    def set_index(self, mode: int, function, rows, *, gravity: bool) -> None:
        """The switching index of ``mode`` (1 or 2), its per-joint rows (at most
        :data:`~.layout.INDEX_ROWS` of n) and whether it takes the controller model's gravity."""
        r = mode - 1
        self.PJ[L.J_INDEX + r * L.INDEX_ROWS:L.J_INDEX + (r + 1) * L.INDEX_ROWS] = index_rows(
            rows, self.n, _named(L.C_INDEX + r, function))
        self.P[L.P_INDEX_GRAVITY + r] = 1.0 if gravity else 0.0
        self.indices[r] = function

    def set_actuator(self, function, parameters, limit, *, anti_windup: bool) -> None:
        """The actuator, its parameters (at most :data:`~.layout.ACTUATOR_SLOTS`), its torque
        limit per joint (N m; inf for none: the metrics count the share at the limit) and whether
        the loops' integrals are fed the control it applied."""
        what = _named(L.C_ACTUATOR, function)
        self.P[L.P_ACTUATOR:L.P_ACTUATOR + L.ACTUATOR_SLOTS] = slot_values(parameters, L.ACTUATOR_SLOTS, what)
        self.PJ[L.J_LIMIT] = _joint_values(limit, self.n, f"{what}: its torque limit")
        self.P[L.P_ANTI_WINDUP] = 1.0 if anti_windup else 0.0
        self.actuator = function

    @property
    def components(self) -> dict:
        """The compiled components called by address, by their code (:data:`~.layout.COMPONENTS`)."""
        return {L.C_NOMINAL: self.nominals[0], L.C_NOMINAL + 1: self.nominals[1],
                L.C_LAW: self.laws[0], L.C_LAW + 1: self.laws[1], L.C_RULE: self.rule,
                L.C_FILTER: self.filters[0], L.C_FILTER + 1: self.filters[1],
                L.C_INDEX: self.indices[0], L.C_INDEX + 1: self.indices[1], L.C_ACTUATOR: self.actuator}

    def addresses(self) -> np.ndarray:
        """The components' address table, the driver's ``components`` argument (compiled, or
        loaded from the cache, on first use)."""
        table = np.zeros(L.NCOMPONENTS, dtype=np.intp)
        for code, function in self.components.items():
            table[code] = compiled_address(function, SIGNATURES[code], what=L.COMPONENTS[code])
        return table

    def set_controller(self, model) -> None:
        """The Pinocchio model Mode 2 and the gravity index evaluate (``None``: none).

        Raises
        ------
        InputError
            If it is not a Pinocchio model of the robot's number of joints (the driver would read
            and write past its arrays).
        """
        if model is not None:
            nv, nq = getattr(model, "nv", None), getattr(model, "nq", None)
            if not isinstance(nv, int) or nq != nv:
                got = (f"a {type(model).__name__} with nq = {nq}, nv = {nv}" if isinstance(nv, int)
                       else f"{shown(model)} ({type(model).__name__})")
                raise InputError(f"the controller model must be a Pinocchio model with one coordinate per joint "
                                 f"(nq = nv), got {got}")
            if nv != self.n:
                raise InputError(f"the controller model has {counted(nv, 'joint')}; the robot has {self.n}")
        self.controller_model, self._controller = model, None

    def set_joints(self, row: int, values, what: str, *, sign: str) -> None:
        """One finite value per joint into the per-joint row ``row`` (:mod:`~.layout`, ``PJ``; a
        scalar is taken for every joint), of the ``sign`` the loop needs: ``"positive"``,
        ``"non-negative"`` or ``"nonzero"``; an InputError naming ``what`` otherwise."""
        self.PJ[row] = _signed_joint_values(values, self.n, what, sign)

    def needs_controller(self) -> str | None:
        """What of the program evaluates the controller model (Mode 2's inverse dynamics; an index
        that takes the gravity runs only in a switched program, which has Mode 2), or ``None``."""
        fixed = self.P[L.P_FIXED_MODE]
        if fixed in (0.0, 2.0):
            return "Mode 2 (the centralized loop's inverse dynamics)"
        if self.P[L.P_GRAVITY_FEEDFORWARD] != 0.0:
            return "Mode 1's gravity feed-forward"
        return None

    def check_complete(self, what: str = "the strategy") -> None:
        """Refuse, before any run, a program the driver cannot run safely.

        Raises
        ------
        InputError
            If a part that evaluates the controller model has none (the driver would call
            address 0), or a mode number is not 0, 1 or 2.
        """
        if self.P[L.P_FIXED_MODE] not in (0.0, 1.0, 2.0):
            raise InputError(f"{what}: mode {self.P[L.P_FIXED_MODE]:g} does not exist (1 decentralized, 2 "
                             "centralized, 0 switched)")
        if self.P[L.P_FIXED_MODE] == 0.0 and self.P[L.P_INITIAL_MODE] not in (1.0, 2.0):
            raise InputError(f"{what}: the switched strategy's initial mode must be 1 or 2, not "
                             f"{self.P[L.P_INITIAL_MODE]:g}")
        needs = self.needs_controller()
        if needs is not None and self.controller_model is None:
            raise InputError(f"{what} runs {needs} but gives no controller model: its compile_into must call "
                             "Program.set_controller(model)")

    @property
    def controller(self) -> tuple:
        """The controller model as the driver takes it (:data:`~.dynamics.MODEL`), its dynamics
        generated on first use (a batch uses its first scenario's): :func:`~.dynamics.no_dynamics`
        if there is none (:meth:`check_complete` refuses a program that would call it)."""
        if self._controller is None:
            self.check_complete()
            self._controller = (no_dynamics() if self.controller_model is None
                                else for_model(self.controller_model).arguments())
        return self._controller


MAX_TIME_CONSTANT_S = 1e6
"""The largest filter time constant taken (s): far beyond any horizon, and its samples still a
number the metrics can count (1e300 s overflowed them)."""


def _named(code: int, function) -> str:
    """The component ``code`` and its function's name, for messages."""
    return f"{L.COMPONENTS[code]} '{getattr(function, '__name__', function)}'"


def _values(values, what: str) -> np.ndarray:
    """A component's parameters as floats, flat; an InputError naming ``what`` otherwise."""
    try:
        return np.asarray(values, dtype=float).ravel()
    except (TypeError, ValueError) as exc:
        raise InputError(f"{what}: its parameters must be numbers, got {values!r}") from exc


def slot_values(values, slots: int, what: str) -> np.ndarray:
    """A component's parameters as its ``slots`` of the driver's arrays: floats, in order, zeros
    after them.

    Raises
    ------
    InputError
        Naming ``what``, if they are not numbers or more than ``slots``.
    """
    given = _values(values, what)
    if given.size > slots:
        raise InputError(f"{what} has {given.size} parameters; the compiled driver holds at most {slots}")
    block = np.zeros(slots)
    block[:given.size] = given
    return block


def index_rows(rows, n: int, what: str) -> np.ndarray:
    """A switching index's per-joint rows as the driver holds them, (INDEX_ROWS, n), zero rows
    after them (``rows`` ``None``: none).

    Raises
    ------
    InputError
        Naming ``what``, if they are not numbers, more rows than INDEX_ROWS or not one per joint.
    """
    try:
        given = np.zeros((0, n)) if rows is None else np.atleast_2d(np.asarray(rows, dtype=float))
    except (TypeError, ValueError) as exc:
        raise InputError(f"{what}: its parameters must be numbers, got {rows!r}") from exc
    if given.ndim != 2 or given.shape[0] > L.INDEX_ROWS or (given.size and given.shape[1] != n):
        raise InputError(f"{what}: its parameters are {given.shape[0]} rows of {given.shape[1]}; the compiled "
                         f"driver holds at most {L.INDEX_ROWS} rows of one value per joint ({n})")
    block = np.zeros((L.INDEX_ROWS, n))
    block[:given.shape[0]] = given
    return block


def _joint_values(values, n: int, what: str) -> np.ndarray:
    """One number per joint (a scalar is taken for every joint); an InputError naming ``what``."""
    array = _values(values, what) if np.ndim(values) else _values([values] * n, what)
    if array.shape != (n,):
        raise InputError(f"{what} has {counted(array.size, 'entry', 'entries')}; the robot has {counted(n, 'joint')}")
    return array


def _signed_joint_values(values, n: int, what: str, sign: str) -> np.ndarray:
    """:func:`_joint_values`, each finite and of ``sign``: ``"finite"`` (any), ``"positive"``,
    ``"non-negative"`` or ``"nonzero"``; an InputError naming ``what`` otherwise (a NaN gain ran
    to its first sample, where the law returned NaN)."""
    values = _joint_values(values, n, what)
    allowed = {"finite": True, "positive": values > 0, "non-negative": values >= 0, "nonzero": values != 0}[sign]
    if not np.all(np.isfinite(values) & allowed):
        kind = "finite" if sign == "finite" else f"{sign} and finite"
        raise InputError(f"{what} must be {kind} on every joint, "
                         f"got {shown('[' + ', '.join(f'{v:.4g}' for v in values) + ']')}")
    return values


def new_state(batch: int, n: int) -> dict:
    """Zeroed switching state S, loop and plant state X and work vectors WK for ``batch`` scenarios."""
    WK = np.zeros((batch, L.NWK, n))
    WK[:, L.W_ONES] = 1.0
    return {"S": np.zeros((batch, L.NS)), "X": np.zeros((batch, L.NX, n)), "WK": WK}
