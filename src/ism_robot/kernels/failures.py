"""A compiled component's failure, recorded by the driver, as the exception that stops the run.

The driver cannot raise from inside its loop (a batch's other scenarios are on other workers),
so a component that raises is recorded in the scenario's failure row (:data:`.layout.NFAIL`):
which component, the sample, the joint and the call's arguments, and the scenario stops there.
This module calls the component again from Python with those arguments, which raises the same
error with its message, and reports it.
"""

from __future__ import annotations

import numpy as np

from ..errors import ComponentError, SimulationError
from . import layout as L
from .pieces import checked
from .program import SIGNATURES


def check(fail: np.ndarray, *, dt: float, functions: dict, where: str = "", names: dict | None = None,
          n: int = 0, PJ: np.ndarray | None = None) -> None:
    """Raise :class:`~ism_robot.errors.ComponentError` for the first failed scenario of ``fail``
    (:class:`~ism_robot.errors.SimulationError` if it is the plant's state that is not finite).

    Parameters
    ----------
    fail
        (B, NFAIL) or (NFAIL,) failure rows of the driver.
    dt
        Sample time, s (the failure's time is sample * dt).
    functions
        Component code (:data:`.layout.COMPONENTS`) -> the compiled function that ran.
    where
        What ran, for the message ("strategy 'sw'", "scenario 3 of the batch", ...); with a
        batch, the scenario's index is added.
    names
        Component code -> its name in the message, where it is not that of
        :data:`.layout.COMPONENTS`.
    n
        Joints: a state failure's message gives the torque held on them (up to the row's room).
    PJ
        (B, NPJ, n) the per-joint parameters: a switching index is called again with its rows.
    """
    rows = np.atleast_2d(fail)
    failed = np.flatnonzero(rows[:, L.F_COMPONENT] != 0.0)
    if failed.size == 0:
        return
    b = int(failed[0])
    row = rows[b]
    code, k, joint = int(row[L.F_COMPONENT]), int(row[L.F_SAMPLE]), int(row[L.F_JOINT])
    scenario = f"scenario {b} of the batch, " if rows.shape[0] > 1 else ""
    prefix = f"{where}: " if where else ""
    if code == L.C_STATE:
        held = row[L.F_ARGS:L.F_ARGS + min(n, L.NFAIL - L.F_ARGS)]
        error = state_not_finite(f"{prefix}{scenario}", k, joint, dt, held)
        error.scenario = b if rows.shape[0] > 1 else None
        raise error
    function = functions.get(code)
    name = getattr(function, "__name__", None) or repr(function)
    if code in SIGNATURES and function is not None:  # the build that ran (a plug-in's is bounds-checked)
        function = checked(function, SIGNATURES[code])
    args = _arguments(code, row[L.F_ARGS:], n, None if PJ is None else PJ[b])
    returned = row[L.F_RETURNED]
    if code == L.C_ACTUATOR and args is not None and not np.isfinite(args[0]):
        # Not the actuator's doing: the controller's torque it was given had already diverged.
        error = SimulationError(f"{prefix}{scenario}the controller's torque is not finite at t = {k * dt:.6g} s "
                                f"(sample {k}, joint {joint + 1}): it was {args[0]} before the actuator, the loop "
                                "having diverged (gains, or a component's output, too large for the plant)")
        error.scenario = b if rows.shape[0] > 1 else None
        error.time_s = k * dt
        raise error
    given = "" if args is None else f" (called with {_shown(args)})"
    if not np.isfinite(returned):  # from what it was given: a diverging run shows in huge arguments
        error = f"it returned {returned}, not a finite number{given}"
    elif code == L.C_RULE and returned not in (0.0, 1.0):  # (a rule that raised records 0)
        error = f"it returned {returned:g} as its decision, not 1.0 (switch) or 0.0 (stay){given}"
    elif args is None:
        error = (f"it raised in the compiled run (its arguments are recorded for at most "
                 f"{L.A_INDEX_GRAVITY} joints, so its own message cannot be shown)")
    else:
        try:
            function(*args)
        except Exception as exc:  # the component's own error, whatever it is
            error = f"{type(exc).__name__}: {exc}"
        else:
            error = f"it raised in the compiled run, but not when called again with the same arguments {args}"
    at = f"sample {k}" if code in (L.C_RULE, L.C_INDEX, L.C_INDEX + 1) else f"sample {k}, joint {joint + 1}"
    failure = ComponentError(f"{prefix}{scenario}{(names or L.COMPONENTS).get(code, f'component {code}')} '{name}' "
                             f"failed at t = {k * dt:.6g} s ({at}): {error}")
    failure.scenario = b if rows.shape[0] > 1 else None
    failure.time_s = k * dt
    raise failure


def state_not_finite(where: str, sample: int, joint: int, dt: float, torque) -> SimulationError:
    """The error of a plant state that left the finite numbers over the hold interval of
    ``sample`` (the first such ``joint``), under ``torque`` (its first joints; none: not shown):
    one wording for every engine. ``where`` ("strategy 'sw': ") leads the message."""
    held = f"; the torque held was [{', '.join(f'{x:.4g}' for x in torque)}] N m" if len(torque) else ""
    error = SimulationError(f"{where}the state is not finite at t = {(sample + 1) * dt:.6g} s (joint {joint + 1}, "
                            f"after the hold interval of sample {sample}){held}")
    error.time_s = (sample + 1) * dt
    return error


def _shown(args: tuple) -> str:
    """A call's arguments in a line: scalars and arrays to 4 significant digits."""
    def one(x):
        return f"[{', '.join(f'{v:.4g}' for v in np.ravel(x))}]" if np.ndim(x) else f"{x:.4g}"

    return ", ".join(one(x) for x in args)


def _arguments(code: int, recorded: np.ndarray, n: int, pj: np.ndarray | None) -> tuple | None:
    """The failing call's arguments from what :mod:`.pieces` recorded: a law's six scalars; the
    rule's mode, index and elapsed time, then its parameters (:func:`~.pieces.switching_rule`);
    a filter's input, parameters, state (as the failed call left it) and sample time; the
    actuator's torque and limit, or a nominal law's errors, then parameters, state and sample
    time; an
    index's h_hat and gravity (:func:`~.pieces.switching_index`) and its rows of ``pj``
    (``None`` if they do not fit the row)."""
    if code in (L.C_INDEX, L.C_INDEX + 1):
        if pj is None or not 0 < n <= L.A_INDEX_GRAVITY:
            return None
        r = code - L.C_INDEX
        rows = np.ascontiguousarray(pj[L.J_INDEX + r * L.INDEX_ROWS:L.J_INDEX + (r + 1) * L.INDEX_ROWS])
        return np.array(recorded[:n]), np.array(recorded[L.A_INDEX_GRAVITY:L.A_INDEX_GRAVITY + n]), rows
    if code == L.C_RULE:
        return (*(float(x) for x in recorded[:L.A_RULE_PARAMETERS]),
                np.array(recorded[L.A_RULE_PARAMETERS:L.A_RULE_PARAMETERS + L.RULE_SLOTS]))
    stateful = {L.C_ACTUATOR: (L.ACTUATOR_SLOTS, L.ACTUATOR_STATES), L.C_NOMINAL: (L.NOMINAL_SLOTS, L.NOMINAL_STATES),
                L.C_NOMINAL + 1: (L.NOMINAL_SLOTS, L.NOMINAL_STATES)}
    if code in stateful:  # (tau, limit) or (e1, e2), dt, the parameters, the state (pieces.record_stateful_failure)
        slots, states = stateful[code]
        parameters = np.array(recorded[L.A_PARAMETERS:L.A_PARAMETERS + slots])
        state = np.array(recorded[L.A_STATE:L.A_STATE + states])
        return float(recorded[0]), float(recorded[1]), parameters, state, float(recorded[2])
    if code in (L.C_FILTER, L.C_FILTER + 1):  # x, dt, the parameters, the state (pieces.record_filter_failure)
        parameters = np.array(recorded[L.A_FILTER_PARAMETERS:L.A_FILTER_PARAMETERS + L.FILTER_SLOTS])
        state = np.array(recorded[L.A_FILTER_STATE:L.A_FILTER_STATE + L.FILTER_STATES])
        return float(recorded[0]), parameters, state, float(recorded[1])
    return tuple(float(x) for x in recorded[:6])
