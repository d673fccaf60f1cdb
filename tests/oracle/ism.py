"""Test oracle (the readable numpy implementation the compiled pieces replaced): The pieces of an integral sliding mode (ISM) loop, per joint (Section IV of the paper).

On the error model  de1/dt = e2,  de2/dt = v + h  (one entry per joint):

- :class:`NominalPD`:  u = -KP e1 - KD e2, the nominal controller;
- :class:`IntegralManifold`:  Sigma = sigma + phi with sigma = m e1 + e2 and
  dphi/dt = -(m e2 + u), phi(t0) = -sigma(t0), eq. (18)-(19), so Sigma(t0) = 0 and
  dSigma/dt = u_ISM + h;
- :class:`SignLaw`:  u_ISM = -K sgn(Sigma), eq. (20): sliding (Sigma = 0) exists while K > |h|;
  or :class:`BoundaryLayerLaw` (saturated sign) or :class:`SuperTwistingLaw` (second order);
- :class:`EquivalentControlFilter`:  mu du~/dt = u_ISM - u~, u~(t0) = 0, eq. (21): in sliding
  u~ follows the equivalent control -h, so h_hat = -u~ estimates the perturbation.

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


@dataclass(frozen=True)
class NominalPD:
    """Nominal controller u = -KP e1 - KD e2 (scalars or one entry per joint)."""

    kp: float | np.ndarray
    kd: float | np.ndarray

    def __call__(self, e1: np.ndarray, e2: np.ndarray, state: "IsmState | None" = None) -> np.ndarray:
        return -self.kp * e1 - self.kd * e2


@dataclass(frozen=True)
class NominalPID:
    """u = -KP e1 - KD e2 - KI z, z the rectangle-rule integral of e1 since the (re)start."""

    kp: float
    kd: float
    ki: float
    dt: float

    def __call__(self, e1: np.ndarray, e2: np.ndarray, state: "IsmState") -> np.ndarray:
        u = -self.kp * e1 - self.kd * e2 - self.ki * state.z
        state.z = state.z + self.dt * e1
        return u


@dataclass(frozen=True)
class IntegralManifold:
    """Integral sliding manifold Sigma = m e1 + e2 + phi, eq. (18)-(19)."""

    m: float = 1.0

    def sigma(self, e1: np.ndarray, e2: np.ndarray) -> np.ndarray:
        """Conventional sliding variable sigma = m e1 + e2."""
        return self.m * e1 + e2

    def phi_start(self, e1: np.ndarray, e2: np.ndarray) -> np.ndarray:
        """phi(t0) = -sigma(t0), so that Sigma(t0) = 0."""
        return -self.sigma(e1, e2)

    def phi_rate(self, e2: np.ndarray, u: np.ndarray) -> np.ndarray:
        """dphi/dt = -(m e2 + u)."""
        return -(self.m * e2 + u)


@dataclass(frozen=True)
class SignLaw:
    """Discontinuous law u_ISM = -K sgn(Sigma), eq. (20)."""

    K: np.ndarray

    def __call__(self, Sigma: np.ndarray, state: "IsmState | None" = None) -> np.ndarray:
        return -self.K * np.sign(Sigma)


@dataclass(frozen=True)
class BoundaryLayerLaw:
    """Saturated sign: u_ISM = -K sat(Sigma / width), continuous inside a boundary layer.

    It trades the ideal sliding Sigma = 0 for |Sigma| <= width (practical sliding, Slotine) and
    removes the chattering at the sample rate.
    """

    K: np.ndarray
    width: float

    def __call__(self, Sigma: np.ndarray, state: "IsmState | None" = None) -> np.ndarray:
        return -self.K * np.clip(Sigma / self.width, -1.0, 1.0)


@dataclass(frozen=True)
class SuperTwistingLaw:
    """Super-twisting (second-order) law: u_ISM = -alpha |Sigma|^(1/2) sgn(Sigma) + w,
    dw/dt = -beta sgn(Sigma) (Levant). u_ISM is continuous; w integrates the switching.

    With the usual choice alpha = 1.5 sqrt(L), beta = 1.1 L it reaches Sigma = dSigma/dt = 0 in
    finite time when |dh/dt| <= L. Here L is the mode's K.
    """

    alpha: np.ndarray
    beta: np.ndarray
    dt: float

    @property
    def K(self) -> np.ndarray:
        """The bound L the gains were made from."""
        return self.beta / 1.1

    @classmethod
    def from_bound(cls, L: np.ndarray, dt: float) -> "SuperTwistingLaw":
        L = np.asarray(L, dtype=float)
        return cls(alpha=1.5 * np.sqrt(L), beta=1.1 * L, dt=dt)

    def __call__(self, Sigma: np.ndarray, state: "IsmState") -> np.ndarray:
        u = -self.alpha * np.sqrt(np.abs(Sigma)) * np.sign(Sigma) + state.w
        state.w = state.w - self.dt * self.beta * np.sign(Sigma)
        return u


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

    @cached_property
    def gain(self) -> float:
        """alpha = 1 - exp(-T / mu): u~[k+1] = u~[k] + alpha (u_ISM[k] - u~[k])."""
        return -np.expm1(-self.dt / self.mu)

    def update(self, filtered: np.ndarray, u_ism: np.ndarray) -> np.ndarray:
        """The filter output one hold interval later."""
        return filtered + self.gain * (u_ism - filtered)


@dataclass
class IsmState:
    """Memory of one ISM loop and the diagnostics of its last step (shape (n,) each)."""

    phi: np.ndarray
    u_filtered: np.ndarray
    sigma: np.ndarray
    Sigma: np.ndarray
    u: np.ndarray
    u_ism: np.ndarray
    h_hat: np.ndarray  # -u~ at the last computed sample: the perturbation estimate
    w: np.ndarray  # integral state of the super-twisting law (unused by the others)
    z: np.ndarray  # the PID nominal's integral of e1 (unused by the PD)


@dataclass(frozen=True)
class IntegralSlidingMode:
    """One ISM loop v = u + u_ISM on the error coordinates (e1, e2) of its mode.

    Parameters
    ----------
    nominal, manifold, law, estimator
        The pieces; see the module docstring.
    """

    nominal: NominalPD
    manifold: IntegralManifold
    law: SignLaw | BoundaryLayerLaw | SuperTwistingLaw
    estimator: EquivalentControlFilter

    @classmethod
    def from_gains(cls, *, kp, kd, K, m: float, mu: float, dt: float, law: str = "sign",
                   width: float = 0.01, ki: float | None = None) -> "IntegralSlidingMode":
        """Build the loop from gains (K one entry per joint).

        ``law`` is ``"sign"`` (eq. 20), ``"boundary_layer"`` (layer ``width`` in Sigma's units) or
        ``"super_twisting"`` (gains from K).
        """
        K = np.asarray(K, dtype=float)
        laws = {
            "sign": lambda: SignLaw(K),
            "boundary_layer": lambda: BoundaryLayerLaw(K, width),
            "super_twisting": lambda: SuperTwistingLaw.from_bound(K, dt),
        }
        if law not in laws:
            from ism_robot.errors import InputError

            raise InputError(f"unknown sliding law '{law}'; available: {', '.join(laws)}")
        nominal = NominalPD(kp, kd) if ki is None else NominalPID(kp, kd, ki, dt)
        return cls(nominal, IntegralManifold(m), laws[law](), EquivalentControlFilter(mu, dt))

    @property
    def n(self) -> int:
        """Number of joints."""
        return np.shape(self.law.K)[0]

    def new_state(self) -> IsmState:
        """Fresh memory (call :meth:`start` before the first step)."""
        zeros = [np.zeros(self.n) for _ in range(9)]
        return IsmState(*zeros)

    def start(self, state: IsmState, e1: np.ndarray, e2: np.ndarray) -> None:
        """Start (or restart, at a switch) at the current errors: Sigma = 0, u~ = 0."""
        state.phi[:] = self.manifold.phi_start(e1, e2)
        state.u_filtered[:] = 0.0
        state.w = np.zeros(self.n)
        state.z = np.zeros(self.n)
        if hasattr(self.estimator, "reset"):  # a stateful oracle filter of a plug-in (tests/test_plugin_filter.py)
            self.estimator.reset(state)

    def step(self, state: IsmState, e1: np.ndarray, e2: np.ndarray) -> np.ndarray:
        """Control v at the current sample, then advance phi and u~ over the hold interval.

        Returns
        -------
        numpy.ndarray
            v, shape (n,).
        """
        u = self.nominal(e1, e2, state)
        sigma = self.manifold.sigma(e1, e2)
        Sigma = sigma + state.phi
        u_ism = self.law(Sigma, state)
        state.u, state.sigma, state.Sigma, state.u_ism = u, sigma, Sigma, u_ism
        state.phi += self.estimator.dt * self.manifold.phi_rate(e2, u)
        if hasattr(self.estimator, "output"):  # y for u_ism, its memory advanced: h_hat = -y
            state.h_hat = -self.estimator.output(state, u_ism)
            return u + u_ism
        # The estimate reported for this sample is the filter output before this update.
        state.h_hat = -state.u_filtered
        state.u_filtered = self.estimator.update(state.u_filtered, u_ism)
        return u + u_ism
