"""The pieces of an integral sliding mode (ISM) loop, per joint (Section IV of the paper).

On the error model  de1/dt = e2,  de2/dt = v + h  (one entry per joint):

- :class:`NominalPD`:  u = -KP e1 - KD e2, the nominal controller (or :class:`NominalPID`, or a
  plug-in :class:`CompiledNominal`);
- :class:`IntegralManifold`:  Sigma = sigma + phi with sigma = m e1 + e2 and
  dphi/dt = -(m e2 + u), phi(t0) = -sigma(t0), eq. (18)-(19), so Sigma(t0) = 0 and
  dSigma/dt = u_ISM + h;
- :class:`SignLaw`:  u_ISM = -K sgn(Sigma), eq. (20): sliding (Sigma = 0) exists while K > |h|;
  or :class:`BoundaryLayerLaw` (saturated sign) or :class:`SuperTwistingLaw` (second order);
- :class:`EquivalentControlFilter`:  mu du~/dt = u_ISM - u~, u~(t0) = 0, eq. (21): in sliding
  u~ follows the equivalent control -h, so h_hat = -u~ estimates the perturbation.

Each class holds parameters; the arithmetic is compiled once in :mod:`ism_robot.kernels.pieces`.
Eq. (22) of the paper, as printed, is sign-inconsistent (with it dSigma/dt would contain 2u and
2u_ISM); we implement (19) and (21).

:class:`IntegralSlidingMode` composes the four. Each piece holds parameters only; the mutable
memory (phi, u~) lives in an :class:`IsmState` that the loop creates, so two runs never share
state. Time is sampled: the loop is evaluated at t_k and its integrators are advanced over the
hold interval T (ZOH), phi exactly (its input is held), u~ with the exact discretisation of the
first-order filter.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..errors import ComponentError, InputError, shown
from ..kernels import failures, layout, pieces
from ..kernels.program import slot_values
from .base import Registry, component_parameters


@dataclass(frozen=True)
class NominalPD:
    """Nominal controller u = -KP e1 - KD e2 (:func:`~ism_robot.kernels.pieces.pd_nominal`)."""

    kp: float
    kd: float
    function = staticmethod(pieces.pd_nominal)

    def parameters(self) -> tuple[float, ...]:
        """The compiled law's parameters: KP, KD."""
        return (float(self.kp), float(self.kd))


@dataclass(frozen=True)
class NominalPID:
    """Nominal controller u = -KP e1 - KD e2 - KI z, z the integral of e1 since the loop's
    (re)start (:func:`~ism_robot.kernels.pieces.pid_nominal`): integral action on the residual
    the ISM leaves in the nominal dynamics (a bias the discrete sliding does not reject)."""

    kp: float
    kd: float
    ki: float
    function = staticmethod(pieces.pid_nominal)

    def parameters(self) -> tuple[float, ...]:
        """The compiled law's parameters: KP, KD, KI."""
        return (float(self.kp), float(self.kd), float(self.ki))


@dataclass(frozen=True)
class CompiledNominal:
    """A nominal law brought as a compiled function: the plug-in point for a new nominal controller.

    Parameters
    ----------
    function
        ``@numba.njit`` function ``nominal(e1, e2, parameters, state, dt) -> u`` for one joint,
        of :data:`ism_robot.kernels.pieces.NOMINAL_SIGNATURE` (its state: at most
        :data:`ism_robot.kernels.layout.NOMINAL_STATES` values per joint, zero at each (re)start).
    values
        Its parameters, in the order it reads them (at most :data:`ism_robot.kernels.layout.NOMINAL_SLOTS`).
    """

    function: object
    values: tuple

    def parameters(self) -> tuple[float, ...]:
        return component_parameters("nominal law", self.function, self.values)


@dataclass(frozen=True)
class IntegralManifold:
    """Integral sliding manifold Sigma = m e1 + e2 + phi, eq. (18)-(19)."""

    m: float = 1.0


class ReachingLaw:
    """What every reaching law brings beside its compiled function: its own analysis hook."""

    def sliding_band(self, reach: np.ndarray, noise: np.ndarray) -> np.ndarray:
        """The band |Sigma| stays in while this law slides, per joint, in the mode's Sigma units.

        ``reach`` is the band of a sampled discontinuous law, two samples' reach plus the noise
        allowance (:func:`ism_robot.analysis.band.sliding_band`); ``noise`` that allowance. A
        discontinuous law keeps ``reach`` (this default); a law that is continuous near
        Sigma = 0 overrides it (:class:`BoundaryLayerLaw`). A plug-in law may too: subclass
        :class:`CompiledLaw`."""
        return reach


def law_band(law, reach: np.ndarray, noise: np.ndarray, *, what: str) -> np.ndarray:
    """``law.sliding_band(reach, noise)`` (the default's ``reach`` for a law without the hook),
    checked: one finite positive value per joint.

    Raises
    ------
    ComponentError
        If the hook raises or returns anything else (``what`` names the law).
    """
    hook = getattr(law, "sliding_band", None)
    if hook is None:
        return np.array(reach, dtype=float)
    try:  # copies: a hook that writes into its arguments changes no other run's band
        band = np.asarray(hook(np.array(reach, dtype=float), np.array(noise, dtype=float)), dtype=float)
    except (Exception, SystemExit) as exc:  # a plug-in's own error (or exit): one line naming it
        raise ComponentError(f"{what}: its sliding_band raised {type(exc).__name__}: {shown(str(exc))}") from exc
    if band.shape != np.shape(reach) or not np.all(np.isfinite(band)) or not np.all(band > 0):
        raise ComponentError(f"{what}: its sliding_band must give one finite positive value per joint, shape "
                             f"{np.shape(reach)}; got {shown(band)}")
    return band


@dataclass(frozen=True)
class SignLaw(ReachingLaw):
    """Discontinuous law u_ISM = -K sgn(Sigma), eq. (20) (:func:`~ism_robot.kernels.pieces.sign_law`)."""

    K: np.ndarray
    function = staticmethod(pieces.sign_law)

    def parameters(self) -> tuple[np.ndarray, np.ndarray]:
        """The law's per-joint parameters (a, b) of the compiled signature."""
        zeros = np.zeros(np.shape(self.K))
        return zeros, zeros


@dataclass(frozen=True)
class BoundaryLayerLaw(ReachingLaw):
    """Saturated sign: u_ISM = -K sat(Sigma / width), continuous inside a boundary layer
    (:func:`~ism_robot.kernels.pieces.boundary_layer_law`).

    It trades the ideal sliding Sigma = 0 for |Sigma| <= width (practical sliding, Slotine) and
    removes the chattering at the sample rate.
    """

    K: np.ndarray
    width: float
    function = staticmethod(pieces.boundary_layer_law)

    def parameters(self) -> tuple[np.ndarray, np.ndarray]:
        return np.full(np.shape(self.K), float(self.width)), np.zeros(np.shape(self.K))

    def sliding_band(self, reach: np.ndarray, noise: np.ndarray) -> np.ndarray:
        """Inside the layer the law is continuous: |Sigma| settles within the layer's width
        plus the noise, whatever a sign law's reach."""
        return np.maximum(reach, self.width + noise)


@dataclass(frozen=True)
class SuperTwistingLaw(ReachingLaw):
    """Super-twisting (second-order) law: u_ISM = -alpha |Sigma|^(1/2) sgn(Sigma) + w,
    dw/dt = -beta sgn(Sigma) (Levant; :func:`~ism_robot.kernels.pieces.super_twisting_law`).
    u_ISM is continuous; w integrates the switching.

    With the usual choice alpha = 1.5 sqrt(L), beta = 1.1 L it reaches Sigma = dSigma/dt = 0 in
    finite time when |dh/dt| <= L. Here L is the mode's K.
    """

    alpha: np.ndarray
    beta: np.ndarray
    dt: float
    function = staticmethod(pieces.super_twisting_law)

    @property
    def K(self) -> np.ndarray:
        """The bound L the gains were made from."""
        return self.beta / 1.1

    @classmethod
    def from_bound(cls, L: np.ndarray, dt: float) -> "SuperTwistingLaw":
        L = np.asarray(L, dtype=float)
        return cls(alpha=1.5 * np.sqrt(L), beta=1.1 * L, dt=dt)

    def parameters(self) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(self.alpha, dtype=float), np.asarray(self.beta, dtype=float)


@dataclass(frozen=True)
class CompiledLaw(ReachingLaw):
    """A reaching law brought as a compiled function: the plug-in point for a new law.

    Parameters
    ----------
    function
        ``@numba.njit(ism_robot.kernels.pieces.LAW_SIGNATURE)`` function
        ``law(Sigma, K, a, b, w, dt) -> (u_ism, w_next)`` for one joint.
    K
        Per-joint gain, shape (n,) (what the sliding checks read as the law's bound).
    a, b
        Per-joint parameters passed to ``function`` (zeros if omitted).
    """

    function: object
    K: np.ndarray
    a: np.ndarray | None = None
    b: np.ndarray | None = None

    def parameters(self) -> tuple[np.ndarray, np.ndarray]:
        zeros = np.zeros(np.shape(self.K))
        return (zeros if self.a is None else np.broadcast_to(np.asarray(self.a, dtype=float), zeros.shape).copy(),
                zeros if self.b is None else np.broadcast_to(np.asarray(self.b, dtype=float), zeros.shape).copy())


@dataclass(frozen=True)
class EquivalentControlFilter:
    """First-order filter mu du~/dt = u_ISM - u~ of eq. (21), exactly discretised at step T.

    Parameters
    ----------
    mu
        Time constant, s. It must be much larger than T (to average the switching) and smaller
        than the time scale of h (not to distort it).
    dt
        Sample time T, s.
    """

    mu: float
    dt: float

    function = staticmethod(pieces.first_order_filter)

    @cached_property
    def gain(self) -> float:
        """alpha = 1 - exp(-T / mu): u~[k+1] = u~[k] + alpha (u_ISM[k] - u~[k])."""
        return -np.expm1(-self.dt / self.mu)

    @property
    def time_constant_s(self) -> float:
        """mu: the metrics skip a few after each (re)start and judge an estimate only over a
        segment at least this long."""
        return self.mu

    def parameters(self) -> tuple[float, ...]:
        """The compiled filter's parameters (:func:`~ism_robot.kernels.pieces.first_order_filter`): alpha."""
        return (self.gain,)


@dataclass(frozen=True)
class CompiledFilter:
    """An equivalent-control filter brought as a compiled function: the plug-in point for a new
    estimator filter.

    Parameters
    ----------
    function
        ``@numba.njit`` function ``filter(x, parameters, state, dt) -> y`` for one joint, of
        :data:`ism_robot.kernels.pieces.FILTER_SIGNATURE`: the output at the sample for the
        input ``x`` (the loop's u_ISM; the estimate is h_hat = -y), its ``state`` (at most
        :data:`ism_robot.kernels.layout.FILTER_STATES` values per joint, zero at each (re)start)
        advanced in place over the hold interval.
    values
        Its parameters, in the order it reads them (at most :data:`ism_robot.kernels.layout.FILTER_SLOTS`).
    time_constant_s
        Its time constant, s: the metrics skip five of them after each (re)start before judging
        the estimate, as they do with mu for the paper's filter.
    dt
        Sample time, s.
    """

    function: object
    values: tuple
    time_constant_s: float
    dt: float

    def parameters(self) -> tuple[float, ...]:
        return component_parameters("filter", self.function, self.values)


NOMINALS = Registry("nominal law", {
    "pd": lambda cfg: NominalPD(cfg.kp, cfg.kd),
    "pid": lambda cfg: NominalPID(cfg.kp, cfg.kd, cfg.ki),
})
"""Nominal laws by name (the scenario keys ``mode1.nominal`` / ``mode2.nominal``): each
``factory(mode_config)`` builds one from the mode's table (``kp``, ``kd``, ``ki`` among its keys;
a :class:`CompiledNominal` for a plug-in)."""
register_nominal = NOMINALS.register

LAWS = Registry("law", {
    "sign": lambda K, *, width, dt: SignLaw(K),
    "boundary_layer": lambda K, *, width, dt: BoundaryLayerLaw(K, width),
    "super_twisting": lambda K, *, width, dt: SuperTwistingLaw.from_bound(K, dt),
})
"""Reaching laws by name (the scenario keys ``mode1.law`` / ``mode2.law``): each
``factory(K, width=, dt=)`` builds one from the mode's gain K (per joint), its ``boundary_width``
and the sample time (a :class:`CompiledLaw` for a plug-in)."""
register_law = LAWS.register

FILTERS = Registry("filter", {"first_order": lambda cfg, dt: EquivalentControlFilter(cfg.mu_s, dt)})
"""Equivalent-control filters by name (the scenario key ``mode1.filter`` / ``mode2.filter``):
each ``factory(mode_config, dt)`` builds one from the mode's table (``mu_s`` among its keys)."""
register_filter = FILTERS.register


def filter_from_config(cfg, dt: float, *, key: str = "filter"):
    """The registered filter ``cfg.filter``, built from the mode's configuration.

    Raises
    ------
    InputError
        If no filter has that name (the message names ``key``).
    """
    return FILTERS.factory(cfg.filter, key=key)(cfg, dt)


@dataclass
class IsmState:
    """Memory of one ISM loop and the outputs of its last step (shape (n,) each).

    ``outputs`` is (5, n): v, sigma, Sigma, h_hat (-u~ at the last computed sample: the
    perturbation estimate) and u_ISM, the rows of :func:`~ism_robot.kernels.pieces.ism_step`.
    """

    phi: np.ndarray
    filter_state: np.ndarray  # (FILTER_STATES, n): the filter's state (u~ in row 0 for the paper's)
    nominal_state: np.ndarray  # (NOMINAL_STATES, n): the nominal law's state (PID: the integral of e1)
    w: np.ndarray  # state of the law (the super-twisting integral; unused by the others)
    outputs: np.ndarray

    @property
    def u_filtered(self) -> np.ndarray:
        """The paper's filter's state u~ (row 0 of ``filter_state``)."""
        return self.filter_state[0]

    @property
    def v(self) -> np.ndarray:
        return self.outputs[0]

    @property
    def sigma(self) -> np.ndarray:
        return self.outputs[1]

    @property
    def Sigma(self) -> np.ndarray:
        return self.outputs[2]

    @property
    def h_hat(self) -> np.ndarray:
        return self.outputs[3]

    @property
    def u_ism(self) -> np.ndarray:
        return self.outputs[4]


@dataclass(frozen=True)
class IntegralSlidingMode:
    """One ISM loop v = u + u_ISM on the error coordinates (e1, e2) of its mode.

    Parameters
    ----------
    nominal, manifold, law, estimator
        The pieces; see the module docstring. The arithmetic is that of the compiled
        :func:`~ism_robot.kernels.pieces.ism_step`, which the engines call too.
    """

    nominal: NominalPD | NominalPID | CompiledNominal
    manifold: IntegralManifold
    law: SignLaw | BoundaryLayerLaw | SuperTwistingLaw | CompiledLaw
    estimator: EquivalentControlFilter | CompiledFilter

    @classmethod
    def from_gains(cls, *, kp, kd, K, m: float, mu: float, dt: float, law: str = "sign",
                   width: float = 0.01, estimator=None, nominal=None, key: str = "law") -> "IntegralSlidingMode":
        """Build the loop from gains (K one entry per joint).

        ``law`` names a registered law (:data:`LAWS`): ``"sign"`` (eq. 20), ``"boundary_layer"``
        (layer ``width`` in Sigma's units), ``"super_twisting"`` (gains from K) or a plug-in;
        ``estimator`` the filter (default: the paper's, :class:`EquivalentControlFilter` with
        ``mu``); ``nominal`` the nominal law (default: :class:`NominalPD` with ``kp``, ``kd``);
        ``key`` the scenario key that names the law, for messages.
        """
        factory = LAWS.factory(law, key=key)
        return cls(nominal if nominal is not None else NominalPD(float(kp), float(kd)), IntegralManifold(float(m)),
                   factory(np.asarray(K, dtype=float), width=width, dt=dt),
                   estimator if estimator is not None else EquivalentControlFilter(mu, dt))

    @property
    def n(self) -> int:
        """Number of joints."""
        return np.shape(self.law.K)[0]

    @cached_property
    def _law_address(self) -> int:
        return pieces.law_address(self.law.function, what="the ISM loop's reaching law")

    @cached_property
    def _nominal(self) -> tuple[int, np.ndarray]:
        what = "the ISM loop's nominal law"
        values = slot_values(self.nominal.parameters(), layout.NOMINAL_SLOTS, what)
        return pieces.compiled_address(self.nominal.function, pieces.NOMINAL_SIGNATURE, what=what), values

    @cached_property
    def _filter(self) -> tuple[int, np.ndarray]:
        what = "the ISM loop's equivalent-control filter"
        values = slot_values(self.estimator.parameters(), layout.FILTER_SLOTS, what)
        return pieces.compiled_address(self.estimator.function, pieces.FILTER_SIGNATURE, what=what), values

    @cached_property
    def _arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        what = f"the reaching law '{getattr(self.law.function, '__name__', self.law.function)}'"
        try:
            a, b = self.law.parameters()
            return (np.ascontiguousarray(self.law.K, dtype=float), np.ascontiguousarray(a, dtype=float),
                    np.ascontiguousarray(b, dtype=float))
        except (TypeError, ValueError) as exc:  # a, b that do not fit K, strings, ...
            raise InputError(f"{what}: its gain K and parameters a, b must be numbers, one per joint ({exc})") from exc

    def compile_into(self, program, mode: int) -> None:
        """Write this loop as ``mode``'s loop of a :class:`~ism_robot.kernels.program.Program`."""
        K, a, b = self._arrays
        program.set_loop(mode, nominal=self.nominal.function, nominal_parameters=self.nominal.parameters(),
                         m=self.manifold.m, dt=self.estimator.dt, K=K,
                         a=a, b=b, law=self.law.function, estimator=self.estimator.function,
                         estimator_parameters=self.estimator.parameters(),
                         time_constant_s=self.estimator.time_constant_s)

    def new_state(self) -> IsmState:
        """Fresh memory (call :meth:`start` before the first step)."""
        n = self.n
        return IsmState(np.zeros(n), np.zeros((layout.FILTER_STATES, n)), np.zeros((layout.NOMINAL_STATES, n)),
                        np.zeros(n), np.zeros((5, n)))

    def start(self, state: IsmState, e1: np.ndarray, e2: np.ndarray) -> None:
        """Start (or restart, at a switch) at the current errors: Sigma = 0, u~ = 0."""
        pieces.ism_start(self.manifold.m, np.ascontiguousarray(e1, dtype=float), np.ascontiguousarray(e2, dtype=float),
                         state.phi, state.filter_state, state.nominal_state, state.w)

    def step(self, state: IsmState, e1: np.ndarray, e2: np.ndarray) -> np.ndarray:
        """Control v at the current sample, then advance phi and u~ over the hold interval.

        Returns
        -------
        numpy.ndarray
            v, shape (n,) (a view of ``state.outputs``).
        """
        K, a, b = self._arrays
        estimator, estimator_parameters = self._filter
        nominal, nominal_parameters = self._nominal
        fail = np.zeros(layout.NFAIL)
        pieces.ism_step_from_python(nominal, nominal_parameters, state.nominal_state, float(layout.C_NOMINAL),
                                    float(self.manifold.m), float(self.estimator.dt), K, a, b, self._law_address,
                                    float(layout.C_LAW),
                                    estimator, estimator_parameters, float(layout.C_FILTER),
                                    np.ascontiguousarray(e1, dtype=float), np.ascontiguousarray(e2, dtype=float),
                                    state.phi, state.filter_state, state.w, state.outputs, fail)
        failures.check(fail, dt=float(self.estimator.dt),
                       functions={layout.C_NOMINAL: self.nominal.function, layout.C_LAW: self.law.function,
                                  layout.C_FILTER: self.estimator.function},
                       names={layout.C_NOMINAL: "the ISM loop's nominal law",
                              layout.C_LAW: "the ISM loop's reaching law",
                              layout.C_FILTER: "the ISM loop's equivalent-control filter"})
        return state.outputs[0]
