"""The compiled pieces of the control loop and of the plant: each formula once.

Every engine calls these functions: the strategy classes of :mod:`ism_robot.control` (one sample
at a time, from Python), and the compiled driver of :mod:`ism_robot.kernels.driver` (one
scenario or B scenarios, chunk by chunk). They work on one scenario's vectors of n joints,
write into arrays they are given and allocate nothing.

Six kinds of piece are components, each with one documented signature, built-ins here, and
plug-ins of the same signature that run exactly as the built-ins do:

- the nominal law, :data:`NOMINAL_SIGNATURE`, the loop's u for one joint;
- the reaching law, :data:`LAW_SIGNATURE`, ``law(Sigma, K, a, b, w, dt) -> (u_ism, w_next)``
  for one joint (``Sigma`` the integral sliding variable, ``K`` the joint's gain, ``a``, ``b``
  two per-joint parameters, ``w`` the law's own state, ``dt`` the sample time);
- the equivalent-control filter, :data:`FILTER_SIGNATURE`;
- the switching index, :data:`INDEX_SIGNATURE`;
- the switching rule, :data:`RULE_SIGNATURE`;
- the actuator, :data:`ACTUATOR_SIGNATURE`, between the controller's torque and the plant.

The drivers take them as the addresses of their compiled code (:func:`compiled_address`, a table
indexed by :data:`~.layout.COMPONENTS`' codes), call them through :func:`call_nominal`,
:func:`call_law`, :func:`call_filter`, :func:`call_index`, :func:`call_rule`,
:func:`call_actuator`, which return
the call's status, and
record a failure instead of running on; a new component does not recompile them.

Functions called from Python with a law (and the driver) are compiled on their first call, for
that signature (:class:`CompiledOnFirstCall`), not when the package is imported: importing
ism_robot compiles and writes nothing.
"""

from __future__ import annotations

import math
import re

import numba
import numpy as np
from numba import types
from numba.extending import intrinsic

from ..errors import InputError
from .calls import address_of, call_at
from .compiling import compiling
from .layout import (A_FILTER_PARAMETERS, A_FILTER_STATE, A_INDEX_GRAVITY, A_PARAMETERS, A_RULE_PARAMETERS, A_STATE,
                     C_ACTUATOR, C_RULE, C_STATE, F_ARGS, F_COMPONENT, F_JOINT, F_RETURNED)
from .dynamics import call_dynamics

LAW_SIGNATURE = types.UniTuple(types.float64, 2)(types.float64, types.float64, types.float64, types.float64,
                                                 types.float64, types.float64)
"""numba signature of a reaching law: (Sigma, K, a, b, w, dt) -> (u_ism, w_next)."""
RULE_SIGNATURE = types.UniTuple(types.float64, 2)(types.float64, types.float64, types.float64,
                                                  types.Array(types.float64, 1, "C", readonly=False))
"""numba signature of a switching rule: (mode, index, elapsed, parameters) -> (switch, threshold).

``mode`` is the active mode (1.0 or 2.0), ``index`` the smoothed switching index, ``elapsed``
the time since t0 or the last switch, ``parameters`` the rule's (:data:`~.layout.RULE_SLOTS`,
in the order it declares them). It returns 1.0 to switch (0.0 to stay) and the threshold the
index is compared with, which the run logs beside the index."""

FILTER_SIGNATURE = types.float64(types.float64, types.Array(types.float64, 1, "C", readonly=False),
                                  types.Array(types.float64, 1, "A", readonly=False), types.float64)
"""numba signature of an equivalent-control filter, for one joint: (x, parameters, state, dt) -> y.

It returns the filter's output at the sample for the input ``x`` (u_ISM in the loops; the
estimate is h_hat = -y) and advances its ``state`` (:data:`~.layout.FILTER_STATES` values, zero
at t0 and at each switch) over the hold interval; ``parameters`` are its own
(:data:`~.layout.FILTER_SLOTS`, in the order it declares them), ``dt`` the sample time."""

INDEX_SIGNATURE = types.float64(types.Array(types.float64, 1, "A", readonly=False),
                                 types.Array(types.float64, 1, "A", readonly=False),
                                 types.Array(types.float64, 2, "A", readonly=False))
"""numba signature of a switching index: (h_hat, gravity, parameters) -> p_sw.

``h_hat`` is the active loop's estimate (n,), ``gravity`` the controller model's g_hat(q) at the
measured q if the index declares it takes it (zeros otherwise), ``parameters`` its per-joint
rows ((:data:`~.layout.INDEX_ROWS`, n), in the order it declares them). It returns the index
before the block's smoothing."""

ACTUATOR_SIGNATURE = types.float64(types.float64, types.float64, types.Array(types.float64, 1, "C", readonly=False),
                                    types.Array(types.float64, 1, "A", readonly=False), types.float64)
"""numba signature of an actuator, for one joint: (tau, limit, parameters, state, dt) -> applied.

It returns the torque the joint receives over the hold interval for the controller's ``tau``;
``limit`` is the robot's torque limit on that joint (N m), ``parameters`` the actuator's own
(:data:`~.layout.ACTUATOR_SLOTS`, in the order it declares them), ``state`` its memory per
joint (:data:`~.layout.ACTUATOR_STATES` values, zero at t0, kept across switches), advanced in
place, ``dt`` the sample time. With anti-windup on, the driver feeds the active loop's integral
the control this torque realises (:func:`actuate`)."""

NOMINAL_SIGNATURE = types.float64(types.float64, types.float64, types.Array(types.float64, 1, "C", readonly=False),
                                   types.Array(types.float64, 1, "A", readonly=False), types.float64)
"""numba signature of a nominal law, for one joint: (e1, e2, parameters, state, dt) -> u.

It returns the nominal control u of the loop v = u + u_ISM for the mode's error coordinates
e1, e2 at the sample (the ISM integral follows it: dphi/dt = -(m e2 + u)); ``parameters`` are
its own (:data:`~.layout.NOMINAL_SLOTS`, in the order it declares them), ``state`` its memory
per joint (:data:`~.layout.NOMINAL_STATES` values, zero at t0 and at each switch), advanced in
place over the hold interval, ``dt`` the sample time."""

LAW = types.intp
"""The numba type of a reaching law as an argument of the compiled functions: the address of
its compiled code (:func:`law_address`), called by :func:`call_law`. An address, not a numba
first-class function, because numba converts a function argument at every call from Python at
a cost of about 50-160 us, which a controller stepped from Python would pay at every sample."""
ADDRESSES = types.Array(types.intp, 1, "C")
"""The numba type of the components' address table (indexed by :data:`~.layout.COMPONENTS`' codes)."""


_CHECKED: dict = {}  # (plug-in function, signature) -> its bounds-checked build, kept for the process's life


def checked(function, signature):
    """The dispatcher whose code the driver calls for a component: the layer's own as they are
    (tested against their oracles), a plug-in's built again from its Python source with numba's
    bounds checks on (its own options kept), so that an index past a state or parameter array
    raises an IndexError, which stops the run by name, instead of writing over the driver's
    memory. Not cached on disk: a plug-in file may be imported under several module names."""
    py_func = getattr(function, "py_func", None)
    if py_func is None or getattr(py_func, "__module__", "").startswith(__name__.rpartition(".")[0]):
        return function
    key = (function, signature)
    built = _CHECKED.get(key)
    if built is None:
        options = {name: value for name, value in getattr(function, "targetoptions", {}).items() if name != "nopython"}
        options["boundscheck"] = True  # (njit implies nopython; numba warns when it is given again)
        built = _CHECKED[key] = numba.njit(signature, **options)(py_func)
    return built


def compiled_address(function, signature, *, what: str = "the component") -> int:
    """The address of a component's compiled code for ``signature`` (compiled, or loaded from
    the cache, on first use; a plug-in's bounds-checked, :func:`checked`). The function object
    must stay alive while the address is used: the programs keep it.

    Raises
    ------
    InputError
        Naming ``what`` and the function, if it is not a numba-compiled function or does not
        compile for ``signature`` (a wrong number of arguments, a wrong return type, ...).
    """
    name = getattr(function, "__name__", repr(function))
    if not (hasattr(function, "compile") and hasattr(function, "overloads")):
        raise InputError(f"{what} '{name}' is not a compiled function: decorate it with @numba.njit "
                         f"(signature {signature})")
    try:
        function.compile(signature)
        dispatcher = checked(function, signature)
    except Exception as exc:  # numba's TypingError, TypeError for a wrong arity, ...
        text = re.sub(r"\x1b\[[0-9;]*m", "", str(exc))  # numba's terminal highlighting
        lines = [line.strip() for line in text.splitlines() if line.strip()]
        detail = next((line for line in lines if "No conversion" in line or "Signature mismatch" in line),
                      lines[0] if lines else type(exc).__name__)
        detail = re.sub(r" for '\$[\w.]+', defined at \w+", "", detail)  # numba's name of its temporary
        raise InputError(f"{what} '{name}' does not compile for its signature {signature}: {detail}") from exc
    return address_of(dispatcher, signature)


def law_address(function, *, what: str = "the reaching law") -> int:
    """:func:`compiled_address` of a reaching law (:data:`LAW_SIGNATURE`)."""
    return compiled_address(function, LAW_SIGNATURE, what=what)


@intrinsic
def borrow(typingctx, array):
    """``array`` without its reference count (the data, shape and strides, no meminfo), for a
    compiled function's arguments, which its caller keeps alive until it returns. Every view
    taken of the result then costs no atomic increment and decrement. The pieces work on rows
    of a few arrays: on the controller called sample by sample (``python -m benchmarks``'
    replay), those counts were two thirds of Mode 1's time (213 against 61 ns a sample here).
    The driver's loop ran at the same rate either way (numba's own pruning of the counts
    reaches it); it borrows its arguments all the same, so that no piece pays them."""
    if not isinstance(array, types.Array):
        return None

    def codegen(context, builder, sig, args):
        source = context.make_array(sig.args[0])(context, builder, args[0])
        view = context.make_array(sig.return_type)(context, builder)
        context.populate_array(view, data=source.data, shape=source.shape, strides=source.strides,
                               itemsize=source.itemsize, meminfo=None)
        return view._getvalue()

    return array(array), codegen


def _checked_call(signature):
    """The signature and codegen of an intrinsic ``(address, *args) -> (ok, *results)`` that
    calls the function of numba ``signature`` compiled at ``address`` (numba's own calling
    convention, as numba calls a first-class function). ``ok`` is false when it raised: its
    exception is not propagated (the caller records the failure and stops the run), and the
    results are then meaningless. A function returning one value gives ``(ok, value)``."""
    result, args = signature.return_type, signature.args
    fields = tuple(result) if isinstance(result, types.BaseTuple) else (result,)
    checked = types.Tuple((types.boolean, *fields))

    def codegen(context, builder, sig, llargs):
        status, value = call_at(context, builder, llargs[0], result, args, llargs[1:])
        values = ([builder.extract_value(value, i) for i in range(len(fields))]
                  if isinstance(result, types.BaseTuple) else [value])
        return context.make_tuple(builder, sig.return_type, (builder.not_(status.is_error), *values))

    return checked(types.intp, *args), codegen


@intrinsic
def call_law(typingctx, address, Sigma, K, a, b, w, dt):
    """``(ok, *law(Sigma, K, a, b, w, dt))`` for the law compiled at ``address`` (:data:`LAW_SIGNATURE`)."""
    return _checked_call(LAW_SIGNATURE)


@intrinsic
def call_rule(typingctx, address, mode, index, elapsed, parameters):
    """``(ok, *rule(mode, index, elapsed, parameters))`` for the rule compiled at ``address``
    (:data:`RULE_SIGNATURE`)."""
    return _checked_call(RULE_SIGNATURE)


@intrinsic
def call_index(typingctx, address, h_hat, gravity, parameters):
    """``(ok, index(h_hat, gravity, parameters))`` for the switching index compiled at ``address``
    (:data:`INDEX_SIGNATURE`)."""
    return _checked_call(INDEX_SIGNATURE)


@intrinsic
def call_filter(typingctx, address, x, parameters, state, dt):
    """``(ok, filter(x, parameters, state, dt))`` for the filter compiled at ``address``
    (:data:`FILTER_SIGNATURE`)."""
    return _checked_call(FILTER_SIGNATURE)


@intrinsic
def call_nominal(typingctx, address, e1, e2, parameters, state, dt):
    """``(ok, nominal(e1, e2, parameters, state, dt))`` for the nominal law compiled at ``address``
    (:data:`NOMINAL_SIGNATURE`)."""
    return _checked_call(NOMINAL_SIGNATURE)


@intrinsic
def call_actuator(typingctx, address, tau, limit, parameters, state, dt):
    """``(ok, actuator(tau, limit, parameters, state, dt))`` for the actuator compiled at
    ``address`` (:data:`ACTUATOR_SIGNATURE`)."""
    return _checked_call(ACTUATOR_SIGNATURE)


class CompiledOnFirstCall:
    """``numba.njit(signature, cache=True, **options)(function)``, compiled (or loaded from the
    cache) at the first call rather than at import."""

    def __init__(self, function, signature, **options) -> None:
        self.py_func, self.signature, self.options = function, signature, options
        self._dispatcher = None
        self.__doc__ = function.__doc__

    @property
    def dispatcher(self):
        """The numba dispatcher (compiled on first use, or loaded from the cache)."""
        if self._dispatcher is None:
            with compiling(self.py_func.__name__.strip("_")):
                self._dispatcher = numba.njit(self.signature, cache=True, **self.options)(self.py_func)
        return self._dispatcher

    def __call__(self, *args):
        return self.dispatcher(*args)


@numba.njit(cache=True)
def pd_nominal(e1, e2, parameters, state, dt):
    """u = -KP e1 - KD e2, the paper's nominal PD (:data:`NOMINAL_SIGNATURE`; parameters KP, KD)."""
    return -parameters[0] * e1 - parameters[1] * e2


@numba.njit(cache=True)
def pid_nominal(e1, e2, parameters, state, dt):
    """u = -KP e1 - KD e2 - KI z with z the integral of e1 since the loop's (re)start, held over
    the interval (:data:`NOMINAL_SIGNATURE`; parameters KP, KD, KI; state 0: z)."""
    u = -parameters[0] * e1 - parameters[1] * e2 - parameters[2] * state[0]
    state[0] += dt * e1
    return u


@numba.njit(cache=True)
def sign_law(Sigma, K, a, b, w, dt):
    """u_ISM = -K sgn(Sigma), eq. (20)."""
    return -K * np.sign(Sigma), w


@numba.njit(cache=True)
def boundary_layer_law(Sigma, K, a, b, w, dt):
    """u_ISM = -K sat(Sigma / a): the saturated sign, continuous inside the layer |Sigma| <= a."""
    x = Sigma / a
    if x > 1.0:
        x = 1.0
    elif x < -1.0:
        x = -1.0
    return -K * x, w


@numba.njit(cache=True)
def super_twisting_law(Sigma, K, a, b, w, dt):
    """u_ISM = -a |Sigma|^(1/2) sgn(Sigma) + w, dw/dt = -b sgn(Sigma) (Levant), w held over T."""
    s = np.sign(Sigma)
    return -a * np.sqrt(np.abs(Sigma)) * s + w, w - dt * b * s


@numba.njit(cache=True)
def ideal_actuator(tau, limit, parameters, state, dt):
    """The joint receives the controller's torque as it is (:data:`ACTUATOR_SIGNATURE`): the
    paper's simulation, which reports no saturation."""
    return tau


@numba.njit(cache=True)
def saturating_actuator(tau, limit, parameters, state, dt):
    """The torque clipped to +-limit after an optional rate limit (:data:`ACTUATOR_SIGNATURE`;
    parameter 0: the largest |d tau / dt|, N m / s, inf for none; state 0: the torque applied
    over the previous interval, zero at t0, where the arm is at rest)."""
    previous = state[0]
    step = parameters[0] * dt
    applied = min(max(tau, previous - step), previous + step)
    applied = min(max(applied, -limit), limit)
    state[0] = applied
    return applied


@numba.njit(cache=True, inline="always")
def tanh(x):
    """tanh(x) = sgn(x) (1 − e) / (1 + e) with e = exp(−2|x|), exactly ±1 for |x| ≥ 22.

    The Coulomb terms take six per sample (plant and Mode 2's model), and libm's ``tanh``
    (through ``expm1``) measured 26 ns a call here against 9 ns for this form. Its absolute
    error against ``np.tanh`` is at most 2.3e-16 (one ulp of 1; measured over 10^7 points of
    |x| < 22), which friction of a few N·m turns into 1e-15 N·m. For |x| ≥ 22,
    1 − tanh|x| < 1.6e-19 is below half an ulp of 1."""
    if x >= 22.0:
        return 1.0
    if x <= -22.0:
        return -1.0
    e = np.exp(-2.0 * abs(x))
    magnitude = (1.0 - e) / (1.0 + e)
    return magnitude if x >= 0.0 else -magnitude


@numba.njit(cache=True, inline="always")
def friction(viscous, coulomb, velocity, dq, out):
    """Fv dq + Fs tanh(dq / v_s) per joint, into ``out``: viscous plus smoothed Coulomb friction
    (the tanh skipped where Fs = 0, as in the paper's model: the same numbers)."""
    for j in range(dq.shape[0]):
        f = viscous[j] * dq[j]
        if coulomb[j] != 0.0:
            f += coulomb[j] * tanh(dq[j] / velocity)
        out[j] = f
    return out


@numba.njit(cache=True, inline="always")
def mode_errors(scale, qm, dqm, q_ref, dq_ref, e1, e2):
    """The mode's error coordinates e1 = s (q_ref - q), e2 = s (dq_ref - dq), into ``e1``, ``e2``:
    s = Kr in Mode 1 (motor side), ones in Mode 2 (joint side)."""
    for j in range(qm.shape[0]):
        e1[j] = scale[j] * (q_ref[j] - qm[j])
        e2[j] = scale[j] * (dq_ref[j] - dqm[j])


@numba.njit(cache=True)
def first_order_filter(x, parameters, state, dt):
    """The paper's filter mu du~/dt = u_ISM - u~, eq. (21) (:data:`FILTER_SIGNATURE`; parameter
    alpha = 1 - exp(-T / mu), one state u~): the output u~ at the sample, then :func:`low_pass`."""
    y = state[0]
    state[0] = low_pass(y, x, parameters[0])
    return y


@numba.njit(cache=True, inline="always")
def ism_start(m, e1, e2, phi, filter_state, nominal_state, w):
    """Start (or restart, at a switch) a loop at the current errors: phi = -sigma, so Sigma = 0,
    eq. (19); the equivalent-control filter (``filter_state``, (FILTER_STATES, n)), the nominal
    law (``nominal_state``, (NOMINAL_STATES, n)) and the reaching law's state from zero."""
    for j in range(e1.shape[0]):
        phi[j] = -(m * e1[j] + e2[j])
        for i in range(filter_state.shape[0]):
            filter_state[i, j] = 0.0
        for i in range(nominal_state.shape[0]):
            nominal_state[i, j] = 0.0
        w[j] = 0.0


@numba.njit(cache=True, inline="always")
def low_pass(previous, x, alpha):
    """One sample of the equivalent-control filter mu dy/dt = x - y, exactly discretised with x
    held: y + alpha (x - y), alpha = 1 - exp(-T / mu), eq. (21). The loops filter u_ISM with it,
    the metrics the true h (F[h])."""
    return previous + alpha * (x - previous)


@numba.njit(cache=True, inline="always")
def failed(ok, value, fail):
    """Whether a component's call failed: it raised (``ok`` false), or it returned ``value`` that
    is not a finite number, which is then kept in ``fail`` for the message (its first failure
    only; the caller records the rest). A NaN or an infinite torque, estimate or control would
    otherwise run on silently: an estimate that is NaN never crosses a threshold."""
    if ok and math.isfinite(value):
        return False
    if fail[F_COMPONENT] == 0.0:
        fail[F_RETURNED] = value if ok else 0.0
    return True


@numba.njit(cache=True, inline="always")
def record_failure(fail, component, joint, x0, x1, x2, x3, x4, x5):
    """Record the first failure of a compiled component in the scenario's ``fail`` row
    (:data:`~.layout.NFAIL`): its code, the joint and the call's scalar arguments (the driver
    adds the sample)."""
    if fail[F_COMPONENT] == 0.0:
        fail[F_COMPONENT], fail[F_JOINT] = component, joint
        a = fail[F_ARGS:]
        a[0], a[1], a[2], a[3], a[4], a[5] = x0, x1, x2, x3, x4, x5


@numba.njit(cache=True, inline="always")
def record_stateful_failure(fail, component, joint, x0, x1, dt, parameters, state):
    """Record the failure of a component of the form ``(x0, x1, parameters, state, dt)`` (a
    nominal law, the actuator): its scalars, then its parameters and its state as the failed call
    left it (:func:`~.failures.check` calls it again with them; the caller adds the sample)."""
    if fail[F_COMPONENT] == 0.0:
        record_failure(fail, component, joint, x0, x1, dt, 0.0, 0.0, 0.0)
        for i in range(parameters.shape[0]):
            fail[F_ARGS + A_PARAMETERS + i] = parameters[i]
        for i in range(state.shape[0]):
            fail[F_ARGS + A_STATE + i] = state[i]


@numba.njit(cache=True, inline="always")
def record_filter_failure(fail, component, joint, x, dt, parameters, state):
    """Record a filter's failure: its input, the sample time, its parameters and its state as the
    failed call left it (:func:`~.failures.check` calls the filter again with them; the caller
    adds the sample). The callers write the :func:`call_filter` and this record out themselves:
    a helper doing both cost the batched loop 10-15 % here (inlined, measured side by side), and
    with this record compiled apart the replayed controller read 105 ns a Mode-1 sample against 66
    (two benchmark runs)."""
    if fail[F_COMPONENT] == 0.0:
        record_failure(fail, component, joint, x, dt, 0.0, 0.0, 0.0, 0.0)
        for i in range(parameters.shape[0]):
            fail[F_ARGS + A_FILTER_PARAMETERS + i] = parameters[i]
        for i in range(state.shape[0]):
            fail[F_ARGS + A_FILTER_STATE + i] = state[i]


@numba.njit(cache=True, inline="always")
def finite_state(q, dq, tau, fail):
    """Whether the plant's state is finite after a hold interval; if not, the first joint that is
    not and the torque held (its first joints) are recorded in ``fail`` (the driver adds the
    sample), so the run stops where it left the finite numbers."""
    for j in range(q.shape[0]):
        if not (np.isfinite(q[j]) and np.isfinite(dq[j])):
            if fail[F_COMPONENT] == 0.0:
                fail[F_COMPONENT], fail[F_JOINT] = C_STATE, j
                for i in range(min(tau.shape[0], fail.shape[0] - F_ARGS)):
                    fail[F_ARGS + i] = tau[i]
            return False
    return True


@numba.njit(cache=True, inline="always")
def switching_index(address, component, h_hat, gravity, parameters, fail):
    """:func:`call_index`; a failure is recorded in ``fail`` (the first joints' h_hat and gravity)
    and reads as NaN. Returns ``(ok, index)``."""
    ok, value = call_index(address, h_hat, gravity, parameters)
    ok = not failed(ok, value, fail)
    if not ok and fail[F_COMPONENT] == 0.0:
        fail[F_COMPONENT] = component
        for j in range(min(h_hat.shape[0], A_INDEX_GRAVITY)):
            fail[F_ARGS + j] = h_hat[j]
            fail[F_ARGS + A_INDEX_GRAVITY + j] = gravity[j]
    return ok, value


@numba.njit(cache=True, inline="always")
def switching_rule(address, mode, index, elapsed, parameters, fail):
    """:func:`call_rule`; a failure is recorded in ``fail`` (its arguments and parameters).
    Returns ``(ok, switch, threshold)``."""
    ok, switch, threshold = call_rule(address, float(mode), index, elapsed, parameters)
    ok = not failed(ok, switch, fail)
    if ok and switch != 0.0 and switch != 1.0:  # its decision is 1.0 or 0.0: anything else is no decision
        if fail[F_COMPONENT] == 0.0:
            fail[F_RETURNED] = switch
        ok = False
    if ok and math.isnan(threshold):  # the threshold may be infinite (none), never NaN
        ok = not failed(True, threshold, fail)
    if not ok and fail[F_COMPONENT] == 0.0:
        record_failure(fail, C_RULE, 0, float(mode), index, elapsed, 0.0, 0.0, 0.0)
        for i in range(parameters.shape[0]):
            fail[F_ARGS + A_RULE_PARAMETERS + i] = parameters[i]
    return ok, switch != 0.0, threshold


@numba.njit(cache=True, inline="always")
def ism_step(nominal, nominal_parameters, nominal_state, nominal_code, m, dt, K, a, b, law, law_code, estimator,
             estimator_parameters, estimator_code, e1, e2, phi, filter_state, w, out, fail):
    """One sample of an ISM loop v = u + u_ISM (Section IV), then its integrators over the hold
    interval.

    u = nominal(e1, e2) (:data:`NOMINAL_SIGNATURE`; the paper's PD, :func:`pd_nominal`, by
    default); sigma = m e1 + e2; Sigma = sigma + phi, eq. (18);
    u_ISM = law(Sigma), eq. (20); dphi/dt = -(m e2 + u), eq. (19), exact over the held interval;
    the equivalent-control filter's output y for u_ISM gives the estimate h_hat = -y, eq. (21)
    (:func:`first_order_filter` by default, any filter of :data:`FILTER_SIGNATURE`).

    Parameters
    ----------
    nominal, nominal_parameters, nominal_state, nominal_code
        The nominal law's address, its parameters, its state (NOMINAL_STATES, n), advanced in
        place, and its code in ``fail``.
    m, dt
        Manifold slope, sample time.
    K, a, b, law
        The reaching law and its per-joint gain and parameters (:data:`LAW_SIGNATURE`).
    law_code
        The law's code in ``fail`` (:data:`~.layout.COMPONENTS`).
    estimator, estimator_parameters, estimator_code
        The filter's address, its parameters and its code in ``fail``.
    e1, e2
        The mode's error coordinates, (n,).
    phi, w
        The loop's integral term and the law's state, (n,), advanced in place.
    filter_state
        (FILTER_STATES, n): the filter's state per joint, advanced in place.
    out
        (5, n), written: rows v, sigma, Sigma, h_hat, u_ism.
    fail
        The scenario's failure row (:data:`~.layout.NFAIL`).

    Returns
    -------
    bool
        False if the nominal law, the reaching law or the filter raised: the failure is in
        ``fail`` and the step stops there.
    """
    for j in range(e1.shape[0]):
        column = nominal_state[:, j]
        ok, u = call_nominal(nominal, e1[j], e2[j], nominal_parameters, column, dt)
        if failed(ok, u, fail):
            record_stateful_failure(fail, nominal_code, j, e1[j], e2[j], dt, nominal_parameters, column)
            return False
        sigma = m * e1[j] + e2[j]
        Sigma = sigma + phi[j]
        ok, u_ism, w_next = call_law(law, Sigma, K[j], a[j], b[j], w[j], dt)
        if failed(ok, u_ism, fail) or failed(True, w_next, fail):
            record_failure(fail, law_code, j, Sigma, K[j], a[j], b[j], w[j], dt)
            return False
        w[j] = w_next
        state = filter_state[:, j]
        ok, y = call_filter(estimator, u_ism, estimator_parameters, state, dt)
        if failed(ok, y, fail):
            record_filter_failure(fail, estimator_code, j, u_ism, dt, estimator_parameters, state)
            return False
        out[3, j] = -y
        phi[j] += dt * (-(m * e2[j] + u))
        out[0, j] = u + u_ism
        out[1, j] = sigma
        out[2, j] = Sigma
        out[4, j] = u_ism
    return True


@numba.njit(cache=True, inline="always")
def decentralized_torque(torque_per_v, v, tau):
    """Mode 1: tau = -B-bar Kr^-1 v (diagonal), into ``tau``."""
    for j in range(v.shape[0]):
        tau[j] = torque_per_v[j] * v[j]


@numba.njit(cache=True, inline="always")
def forward_dynamics(model, q, dq, tau, out):
    """ddq of the model (:data:`~.dynamics.MODEL`) under ``tau``, by its articulated-body
    algorithm, into ``out`` (the compiled plant's ``accelerate`` of :func:`hold_interval`)."""
    aba, _, parameters = model
    call_dynamics(aba, parameters, q, dq, tau, out)


@numba.njit(cache=True, inline="always")
def inverse_dynamics(model, q, dq, ddq, out):
    """B(q) ddq + C(q, dq) dq + g(q) of the model (:data:`~.dynamics.MODEL`), by its recursive
    Newton-Euler algorithm, into ``out``."""
    _, rnea, parameters = model
    call_dynamics(rnea, parameters, q, dq, ddq, out)


@numba.njit(cache=True, inline="always")
def centralized_torque(model, qm, dqm, v, viscous, coulomb, velocity, minus_v, fric, tau):
    """Mode 2: tau = B(q)(-v) + C(q, dq) dq + g(q) + friction model, one RNEA of the controller's
    model (:data:`~.dynamics.MODEL`), into ``tau``. ``minus_v``, ``fric`` (n,) are scratch."""
    for j in range(v.shape[0]):
        minus_v[j] = -v[j]
    inverse_dynamics(model, qm, dqm, minus_v, tau)
    friction(viscous, coulomb, velocity, dqm, fric)
    for j in range(v.shape[0]):
        tau[j] = tau[j] + fric[j]


@numba.njit(cache=True)
def rms_index(h_hat, gravity, parameters):
    """sqrt(mean(h_hat^2)) over the joints: the paper's switching index p_sw, eq. (13)
    (:data:`INDEX_SIGNATURE`; no gravity, no parameters)."""
    acc = 0.0
    for j in range(h_hat.shape[0]):
        acc += h_hat[j] * h_hat[j]
    return np.sqrt(acc / h_hat.shape[0])


@numba.njit(cache=True)
def rms_minus_gravity_index(h_hat, gravity, parameters):
    """RMS over joints of h_hat - Kr B-bar^-1 g_hat(q) (:data:`INDEX_SIGNATURE`; it takes the
    gravity; parameter row 0: Kr / B-bar): Mode 1's index without the static load its nominal
    gravity explains."""
    acc = 0.0
    for j in range(h_hat.shape[0]):
        d = h_hat[j] - parameters[0, j] * gravity[j]
        acc += d * d
    return np.sqrt(acc / h_hat.shape[0])


@numba.njit(cache=True, inline="always")
def controller_gravity(model, q, zero, out):
    """g_hat(q) of the controller's model (:data:`~.dynamics.MODEL`), one RNEA at zero velocity
    and acceleration, into ``out``; ``zero`` (n,) must be zeros."""
    inverse_dynamics(model, q, zero, zero, out)
    return out


@numba.njit(cache=True, inline="always")
def add_gravity(model, q, zero, gravity, tau):
    """tau += g_hat(q) (:func:`controller_gravity` into ``gravity``): Mode 1's gravity
    feed-forward, tau = -B-bar Kr^-1 v + g_hat(q)."""
    controller_gravity(model, q, zero, gravity)
    for j in range(tau.shape[0]):
        tau[j] += gravity[j]


@numba.njit(cache=True, inline="always")
def smoothed_index(previous, raw, smoothing):
    """The index through the block's exponential window; it restarts (NaN) at each switch."""
    if np.isnan(previous):
        return raw
    return previous + smoothing * (raw - previous)


@numba.njit(cache=True)
def hysteresis_rule(mode, index, elapsed, parameters):
    """The paper's rule (13)-(15) with a dwell time (:data:`RULE_SIGNATURE`; parameters T_max,
    A_min, dwell): Mode 1 -> 2 when the index exceeds T_max, Mode 2 -> 1 when it falls below
    A_min, once the dwell has passed since t0 or the last switch."""
    t_max, a_min, dwell = parameters[0], parameters[1], parameters[2]
    threshold = t_max if mode == 1.0 else a_min
    crosses = index > t_max if mode == 1.0 else index < a_min
    return (1.0 if crosses and elapsed >= dwell - 1e-12 else 0.0), threshold


@numba.njit(cache=True, inline="always")
def actuate(address, limit, parameters, state, dt, tau, commanded, fail):
    """The actuator (:data:`ACTUATOR_SIGNATURE`) on each joint's torque ``tau``, in place, the
    controller's kept in ``commanded``; ``state`` (ACTUATOR_STATES, n). Returns ``(ok,
    changed)``: ``ok`` false if it raised (recorded in ``fail``: the torque, limit, dt,
    parameters and state; the caller adds the sample), ``changed`` whether any joint receives
    another torque than the controller's."""
    changed = False
    for j in range(tau.shape[0]):
        commanded[j] = tau[j]
        column = state[:, j]
        ok, applied = call_actuator(address, tau[j], limit[j], parameters, column, dt)
        if failed(ok, applied, fail):
            record_stateful_failure(fail, C_ACTUATOR, j, tau[j], limit[j], dt, parameters, column)
            return False, changed
        if applied != tau[j]:
            changed = True
            tau[j] = applied
    return True, changed


@numba.njit(cache=True, inline="always")
def anti_windup(v_commanded, v_applied, dt, phi, v):
    """Feed the loop's integral the control the actuator applied: dphi/dt = -(m e2 + u + dv)
    with dv = v_applied - v, so that dSigma/dt = u_ISM + h holds while the torque is limited
    (sliding is kept through saturation; the nominal loop sees its control limited), and the
    loop's v (the true h's reference) becomes the applied one. :func:`ism_step` advanced phi by
    -dt (m e2 + u) already; this adds -dt dv."""
    for j in range(v.shape[0]):
        dv = v_applied[j] - v_commanded[j]
        phi[j] -= dt * dv
        v[j] = v_applied[j]


@numba.njit(cache=True, inline="always")
def decentralized_applied_v(torque_per_v, commanded, applied, v, out):
    """Mode 1's control realised by the ``applied`` torque where the controller asked
    ``commanded``: v + (applied - commanded) / (-B-bar / Kr) (a gravity feed-forward cancels)."""
    for j in range(v.shape[0]):
        out[j] = v[j] + (applied[j] - commanded[j]) / torque_per_v[j]


@numba.njit(cache=True, inline="always")
def centralized_applied_v(model, qm, dqm, applied, fric, net, out):
    """Mode 2's control realised by the ``applied`` torque: -B^-1 (tau - n_hat - friction model),
    one articulated-body call of the controller's model (:data:`~.dynamics.MODEL`), into ``out``;
    ``fric`` the friction model at dqm (as :func:`centralized_torque` left it), ``net`` (n,) scratch."""
    for j in range(qm.shape[0]):
        net[j] = applied[j] - fric[j]
    forward_dynamics(model, qm, dqm, net, out)
    for j in range(qm.shape[0]):
        out[j] = -out[j]


@numba.njit(cache=True, inline="always")
def semi_implicit_euler(q, dq, ddq, h):
    """dq += h ddq, then q += h dq (symplectic Euler), in place."""
    for j in range(q.shape[0]):
        dq[j] = dq[j] + h * ddq[j]
        q[j] = q[j] + h * dq[j]


@numba.njit(cache=True, inline="always")
def hold_interval(accelerate, model, q, dq, tau, viscous, coulomb, velocity, substeps, dt, net, fric, ddq,
                  ddq_substep):
    """The plant over one hold interval ``dt`` with ``tau`` held (ZOH): ``substeps`` semi-implicit
    Euler steps of B(q) ddq + n(q, dq) + friction = tau, ``q``, ``dq`` advanced in place.

    ``accelerate(model, q, dq, tau_net, out)`` writes the model's ddq under the net torque: the
    generated articulated-body algorithm in the compiled engines (:func:`forward_dynamics`),
    Pinocchio's ``aba`` in the reference engine, which runs this function's Python source
    (``hold_interval.py_func``), so the substep loop is written once and the dynamics stay
    independent. ``ddq`` receives the first substep's acceleration (the sample's, which defines the
    true h); ``net``, ``fric``, ``ddq_substep`` (n,) are scratch."""
    h = dt / substeps
    for sub in range(substeps):
        friction(viscous, coulomb, velocity, dq, fric)
        for j in range(q.shape[0]):
            net[j] = tau[j] - fric[j]
        # The first substep's acceleration is the sample's: keep it in ddq, step with a copy.
        target = ddq if sub == 0 else ddq_substep
        accelerate(model, q, dq, net, target)
        semi_implicit_euler(q, dq, target, h)


@numba.njit(cache=True, inline="always")
def true_perturbation(scale, ddq_ref, ddq, v, out):
    """h = s (ddq_ref - ddq) - v of the active mode, from the plant's true acceleration (only a
    simulator knows it): the definition of h in de2/dt = v + h."""
    for j in range(v.shape[0]):
        out[j] = scale[j] * (ddq_ref[j] - ddq[j]) - v[j]


def _ism_step_from_python(nominal, nominal_parameters, nominal_state, nominal_code, m, dt, K, a, b, law, law_code,
                          estimator, estimator_parameters, estimator_code, e1, e2, phi, filter_state, w, out, fail):
    return ism_step(nominal, nominal_parameters, nominal_state, nominal_code, m, dt, K, a, b, law, law_code, estimator,
                    estimator_parameters, estimator_code, e1, e2, phi, filter_state, w, out, fail)


_V = types.float64[::1]
_M = types.float64[:, ::1]
ism_step_from_python = CompiledOnFirstCall(
    _ism_step_from_python, types.boolean(LAW, _V, _M, types.float64, types.float64, types.float64, _V, _V, _V, LAW,
                                         types.float64, LAW, _V, types.float64, _V, _V, _V, _M, _V, _M, _V))
""":func:`ism_step` for Python callers (any nominal law, reaching law and filter, compiled once)."""
