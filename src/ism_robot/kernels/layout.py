"""The layouts of the compiled driver's arrays, declared once.

The driver (:mod:`ism_robot.kernels.driver`) takes a scenario's parameters, state, work space
and outputs as a few arrays with a leading batch axis (B scenarios; B = 1 for a single run).
Their rows and columns are named here and nowhere else; :mod:`ism_robot.engine.plan` fills the
parameters from the strategy objects, the drivers read the outputs by these names.

Modes are numbered 1 (decentralized) and 2 (centralized) everywhere; arrays that hold a value
per mode keep mode ``r + 1`` at offset ``r``.
"""

from __future__ import annotations

import numpy as np

# --- P (B, NP): scalar parameters per scenario (per-mode pairs at +0 / +1) ---
P_DT = 0  # sample time T
P_KP, P_KD, P_M, P_ALPHA = 1, 3, 5, 7  # nominal PD, manifold slope, filter gain, per mode
P_FIXED_MODE = 9  # 1 or 2 for a single-mode strategy, 0 for the switched one
P_SMOOTHING, P_EVERY, P_INITIAL_MODE, P_GRAVITY_INDEX = range(10, 14)
P_VS = 14  # Coulomb smoothing velocity v_s (plant and controller model)
P_SUBSTEPS = 15  # plant integration substeps per sample
P_PAYLOAD_FROM = 16  # the plant carries its payload from this time on (0: from the start)
P_RULE = 17  # RULE_SLOTS: the switching rule's parameters, in the order the rule declares them
RULE_SLOTS = 8
NP = P_RULE + RULE_SLOTS

# --- PJ (B, NPJ, n): per-joint parameters per scenario ---
J_K, J_LAW_A, J_LAW_B = 0, 2, 4  # the reaching law's gain and two parameters, per mode
J_GEAR = 6  # Kr (Mode 1's error scale)
J_TORQUE_PER_V = 7  # -B-bar / Kr (Mode 1's torque)
J_FV_HAT, J_FS_HAT = 8, 9  # the controller's friction model (Mode 2)
J_GRAVITY_TO_H = 10  # Kr / B-bar (Mode 1's gravity index)
# J_LIMIT, J_BAND, J_BAND + 1 are the metrics' bounds (accumulate.B_LIMIT, B_BAND_M1, B_BAND_M2).
J_LIMIT, J_BAND = 11, 12  # torque limit; the discrete sliding band per mode
J_FV, J_FS = 14, 15  # the plant's true friction
NPJ = 16

# --- IP (B, NIP) int64: integer parameters of the metrics ---
I_STARTS = 0  # 2: first sample of tau_rms_after_10ms, first after the reaching phase (accumulate.S_*)
I_SETTLE = 2  # 2: samples skipped after a segment start, per mode
NIP = 4

# --- S (B, NS): the switching block's memory ---
S_MODE, S_LAST_SWITCH, S_INDEX, S_TO_INDEX, S_PENDING, S_STARTED, S_THRESHOLD = range(7)
NS = 7

# --- X (B, NX, n): the plant's state and the loops' memory ---
X_Q, X_DQ = 0, 1
X_PHI, X_U_FILTERED, X_W = 2, 4, 6  # per mode: integral term, equivalent-control filter, law state
NX = 8

# --- WK (B, NWK, n): work vectors of one sample ---
(W_QM, W_DQM, W_E1, W_E2, W_TAU, W_MINUS_V, W_FRIC, W_DDQ, W_DDQ_SUBSTEP, W_GRAV, W_ZERO, W_ONES,
 W_NET) = range(13)
W_ISM = 13  # 5 rows written by pieces.ism_step: v, sigma, Sigma, h_hat, u_ism
ISM_V, ISM_SIGMA, ISM_SIGMA_INTEGRAL, ISM_H_HAT, ISM_U = range(5)
NWK = 18

# --- The compiled components called through an address (the driver's ``components`` table) ---
C_LAW = 1  # Mode r + 1's reaching law is component C_LAW + r
C_RULE = 3  # the switching rule
NCOMPONENTS = 4  # the table's size (entry 0 unused: code 0 means no failure)
COMPONENTS = {C_LAW: "Mode 1's reaching law", C_LAW + 1: "Mode 2's reaching law", C_RULE: "the switching rule"}
"""Each component's name in messages, by its code (its entry in the address table)."""

# --- FAIL (B, NFAIL): the first failure of a compiled component in the scenario (all zero: none) ---
F_COMPONENT, F_SAMPLE, F_JOINT = 0, 1, 2  # which component (its code), at which sample and joint
F_ARGS = 3  # the failing call's scalar arguments, to call it again from Python for its message
NFAIL = F_ARGS + 3 + RULE_SLOTS  # room for the widest call: the rule's 3 scalars and its parameters

# --- LOG (B, NLOG, slots, n) and LOGS (B, NLOGS, slots): outputs per sample, series first ---
O_Q, O_DQ, O_DDQ, O_TAU, O_SIGMA, O_SIGMA_INTEGRAL, O_H_HAT, O_H_TRUE, O_E = range(9)
NLOG = 9
L_P_SW, L_THRESHOLD, L_MODE = range(3)
NLOGS = 3

SERIES = {"q": O_Q, "dq": O_DQ, "ddq": O_DDQ, "tau": O_TAU, "sigma": O_SIGMA, "Sigma": O_SIGMA_INTEGRAL,
          "h_hat": O_H_HAT, "h_true": O_H_TRUE}
"""The result series each vector output row holds (keys of :class:`ism_robot.results.Result`)."""


def mode_flag(modes: np.ndarray) -> np.ndarray:
    """The paper's Fig. 2 flag (+1 in Mode 1, -1 in Mode 2) from modes numbered 1 and 2."""
    return np.where(np.asarray(modes) == 1, 1, -1).astype(np.int8)
