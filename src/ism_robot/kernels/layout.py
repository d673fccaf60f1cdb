"""The layouts of the compiled driver's arrays, declared once.

The driver (:mod:`ism_robot.kernels.driver`) takes a scenario's parameters, state, work space
and outputs as a few arrays with a leading batch axis (B scenarios; B = 1 for a single run).
Their rows and columns are named here and nowhere else, each axis declared once as the ordered
names and widths of its blocks (:class:`~.declare.Blocks`), from which the offsets are derived:
no row number is typed by hand, and no two names share a row. :mod:`ism_robot.engine.plan` fills
the parameters from the strategy objects, the drivers read the outputs by these names.

Modes are numbered 1 (decentralized) and 2 (centralized) everywhere; arrays that hold a value
per mode keep mode ``r + 1`` at offset ``r``.
"""

from __future__ import annotations

import numpy as np

from .declare import Blocks

RULE_SLOTS = 8  # parameters a switching rule may declare
FILTER_SLOTS = 8  # parameters an equivalent-control filter may declare
FILTER_STATES = 4  # state values per joint a filter may declare
INDEX_ROWS = 2  # per-joint parameter rows a switching index may declare
NOMINAL_SLOTS = 4  # parameters a nominal law may declare
NOMINAL_STATES = 2  # state values per joint a nominal law may declare
ACTUATOR_SLOTS = 4  # parameters an actuator may declare
ACTUATOR_STATES = 2  # state values per joint an actuator may declare

# --- P (B, NP): scalar parameters per scenario (per-mode pairs: mode r + 1 at +r) ---
P_AXIS = Blocks(
    "P",
    "dt",  # sample time T
    ("nominal", 2 * NOMINAL_SLOTS),  # each mode's nominal law's parameters: mode r + 1's at + r NOMINAL_SLOTS
    ("m", 2),  # the manifold slope, per mode
    "fixed_mode",  # 1 or 2 for a single-mode strategy, 0 for the switched one
    "smoothing", "every", "initial_mode",  # the switching block
    ("index_gravity", 2),  # per mode: 1 if its index takes the controller model's gravity g_hat(q)
    "coulomb_velocity",  # Coulomb smoothing velocity v_s (plant and controller model)
    "substeps",  # plant integration substeps per sample
    "payload_from",  # the plant carries its payload from this time on (0: from the start)
    ("rule", RULE_SLOTS),  # the switching rule's parameters, in the order the rule declares them
    ("filter", 2 * FILTER_SLOTS),  # each mode's filter's parameters: mode r + 1's at + r FILTER_SLOTS
    "gravity_feedforward",  # 1 if Mode 1's torque adds the controller model's g_hat(q)
    ("actuator", ACTUATOR_SLOTS),  # the actuator's parameters, in the order it declares them
    "anti_windup",  # 1: the ISM integral is fed the control the actuator applied
    "both_loops",  # 1: both ISM loops run at every sample, the inactive one fed the applied control (Fig. 1)
)
(P_DT, P_NOMINAL, P_M, P_FIXED_MODE, P_SMOOTHING, P_EVERY, P_INITIAL_MODE, P_INDEX_GRAVITY, P_VS,
 P_SUBSTEPS, P_PAYLOAD_FROM, P_RULE, P_FILTER, P_GRAVITY_FEEDFORWARD, P_ACTUATOR, P_ANTI_WINDUP, P_BOTH_LOOPS) = P_AXIS(
    "dt", "nominal", "m", "fixed_mode", "smoothing", "every", "initial_mode", "index_gravity",
    "coulomb_velocity", "substeps", "payload_from", "rule", "filter", "gravity_feedforward", "actuator",
    "anti_windup", "both_loops")
NP = P_AXIS.size

# --- PJ (B, NPJ, n): per-joint parameters per scenario ---
PJ_AXIS = Blocks(
    "PJ",
    ("K", 2), ("law_a", 2), ("law_b", 2),  # the reaching law's gain and two parameters, per mode
    "gear",  # Kr (Mode 1's error scale)
    "torque_per_v",  # -B-bar / Kr (Mode 1's torque)
    "fv_hat", "fs_hat",  # the controller's friction model (Mode 2)
    ("index", 2 * INDEX_ROWS),  # each mode's switching index's rows: mode r + 1's at + r INDEX_ROWS
    # The metrics' bounds, in accumulate's order (B_LIMIT, B_BAND_M1, B_BAND_M2):
    "limit", ("band", 2),  # the actuator's torque limit (inf: none); the discrete sliding band per mode
    "fv", "fs",  # the plant's true friction
)
(J_K, J_LAW_A, J_LAW_B, J_GEAR, J_TORQUE_PER_V, J_FV_HAT, J_FS_HAT, J_INDEX, J_LIMIT, J_BAND, J_FV,
 J_FS) = PJ_AXIS("K", "law_a", "law_b", "gear", "torque_per_v", "fv_hat", "fs_hat", "index", "limit", "band",
                 "fv", "fs")
NPJ = PJ_AXIS.size

# --- IP (B, NIP) int64: integer parameters of the metrics ---
IP_AXIS = Blocks(
    "IP",
    ("starts", 2),  # first sample of tau_rms_after_10ms, first after the reaching phase (accumulate.S_*)
    ("settle", 2),  # samples skipped after a segment start, per mode
)
I_STARTS, I_SETTLE = IP_AXIS("starts", "settle")
NIP = IP_AXIS.size

# --- S (B, NS): the switching block's memory ---
S_AXIS = Blocks("S", "mode", "last_switch", "index", "to_index", "pending", "started", "threshold")
S_MODE, S_LAST_SWITCH, S_INDEX, S_TO_INDEX, S_PENDING, S_STARTED, S_THRESHOLD = S_AXIS(
    "mode", "last_switch", "index", "to_index", "pending", "started", "threshold")
NS = S_AXIS.size

# --- X (B, NX, n): the plant's state and the loops' memory ---
X_AXIS = Blocks(
    "X",
    "q", "dq",
    ("phi", 2), ("w", 2),  # per mode: integral term, law state
    ("filter", 2 * FILTER_STATES),  # each mode's filter state: mode r + 1's at + r FILTER_STATES
    ("nominal", 2 * NOMINAL_STATES),  # each mode's nominal law's state: mode r + 1's at + r NOMINAL_STATES
    ("actuator", ACTUATOR_STATES),  # the actuator's state (zero at t0; kept across switches)
)
X_Q, X_DQ, X_PHI, X_W, X_FILTER, X_NOMINAL, X_ACTUATOR = X_AXIS("q", "dq", "phi", "w", "filter", "nominal",
                                                               "actuator")
NX = X_AXIS.size

# --- WK (B, NWK, n): work vectors of one sample ---
ISM_AXIS = Blocks("ISM", "v", "sigma", "Sigma", "h_hat", "u_ism")  # the rows pieces.ism_step writes
ISM_V, ISM_SIGMA, ISM_SIGMA_INTEGRAL, ISM_H_HAT, ISM_U = ISM_AXIS("v", "sigma", "Sigma", "h_hat", "u_ism")
NISM = ISM_AXIS.size
WK_AXIS = Blocks(
    "WK",
    "qm", "dqm", "e1", "e2", "tau", "minus_v", "fric", "ddq", "ddq_substep", "grav", "zero", "ones", "net",
    "commanded", "applied_v",  # the controller's torque before the actuator; the control the applied one realises
    "other_tau",  # with both loops running: the inactive Mode-1 loop's own torque (its applied control's input)
    ("other_ism", NISM),  # with both loops running: the inactive loop's rows (as "ism")
    ("ism", NISM),  # the active loop's rows (last: the driver reads them as wk[W_ISM:])
)
(W_QM, W_DQM, W_E1, W_E2, W_TAU, W_MINUS_V, W_FRIC, W_DDQ, W_DDQ_SUBSTEP, W_GRAV, W_ZERO, W_ONES, W_NET,
 W_COMMANDED, W_APPLIED_V, W_OTHER_TAU, W_OTHER_ISM, W_ISM) = WK_AXIS(
    "qm", "dqm", "e1", "e2", "tau", "minus_v", "fric", "ddq", "ddq_substep", "grav", "zero", "ones", "net",
    "commanded", "applied_v", "other_tau", "other_ism", "ism")
NWK = WK_AXIS.size

# --- The compiled components called through an address (the driver's ``components`` table) ---
COMPONENT_AXIS = Blocks(
    "components",
    "none",  # code 0: no failure
    ("nominal", 2),  # Mode r + 1's nominal law is component C_NOMINAL + r
    ("law", 2),  # Mode r + 1's reaching law is component C_LAW + r
    "rule",  # the switching rule
    ("filter", 2),  # Mode r + 1's equivalent-control filter is component C_FILTER + r
    ("index", 2),  # Mode r + 1's switching index is component C_INDEX + r
    "actuator",  # the actuator between the controller's torque and the plant
    "state",  # not a component: the plant's state left the finite numbers (its code in FAIL)
)
C_NOMINAL, C_LAW, C_RULE, C_FILTER, C_INDEX, C_ACTUATOR, C_STATE = COMPONENT_AXIS(
    "nominal", "law", "rule", "filter", "index", "actuator", "state")
NCOMPONENTS = COMPONENT_AXIS.size
COMPONENTS = {C_NOMINAL: "Mode 1's nominal law", C_NOMINAL + 1: "Mode 2's nominal law",
              C_LAW: "Mode 1's reaching law", C_LAW + 1: "Mode 2's reaching law", C_RULE: "the switching rule",
              C_FILTER: "Mode 1's equivalent-control filter", C_FILTER + 1: "Mode 2's equivalent-control filter",
              C_INDEX: "Mode 1's switching index", C_INDEX + 1: "Mode 2's switching index",
              C_ACTUATOR: "the actuator", C_STATE: "the plant's state"}
"""Each component's name in messages, by its code (its entry in the address table)."""

# --- FAIL (B, NFAIL): the first failure of a compiled component in the scenario (all zero: none) ---
FAIL_AXIS = Blocks(
    "FAIL",
    "component", "sample", "joint",  # which component (its code), at which sample and joint
    "returned",  # what it returned if that was not a number it may return (NaN, or inf); 0 if it raised
    # The failing call's arguments, to call it again from Python for its message; room for the
    # widest call: a law's 6 scalars, the rule's 3 and its parameters, a filter's 2, its
    # parameters and its state, a nominal law's or the actuator's 3, its parameters and its state.
    ("args", max(6, 3 + RULE_SLOTS, 2 + FILTER_SLOTS + FILTER_STATES,
                 3 + max(ACTUATOR_SLOTS, NOMINAL_SLOTS) + max(ACTUATOR_STATES, NOMINAL_STATES))),
)
F_COMPONENT, F_SAMPLE, F_JOINT, F_RETURNED, F_ARGS = FAIL_AXIS("component", "sample", "joint", "returned", "args")
NFAIL = FAIL_AXIS.size
# Within "args": a law's 6 scalars from 0; the rule's mode, index, elapsed from 0, its parameters
# from A_RULE_PARAMETERS; a filter's input and dt from 0, its parameters and state from
# A_FILTER_PARAMETERS, A_FILTER_STATE; an index's h_hat from 0 and gravity from A_INDEX_GRAVITY
# (the first joints that fit); a nominal law's (e1, e2, dt) and the actuator's (tau, limit, dt)
# from 0, their parameters and state from A_PARAMETERS, A_STATE. pieces writes them, failures
# reads them.
A_RULE_PARAMETERS = 3
A_FILTER_PARAMETERS = 2
A_FILTER_STATE = A_FILTER_PARAMETERS + FILTER_SLOTS
A_PARAMETERS = 3
A_STATE = A_PARAMETERS + max(ACTUATOR_SLOTS, NOMINAL_SLOTS)
A_INDEX_GRAVITY = FAIL_AXIS.widths["args"] // 2

# --- LOG (B, NLOG, slots, n) and LOGS (B, NLOGS, slots): outputs per sample, series first ---
LOG_AXIS = Blocks("LOG", "q", "dq", "ddq", "tau", "sigma", "Sigma", "h_hat", "h_true", "e",
                  "h_hat_dec", "h_hat_cen")  # the last two written only with both loops running
O_Q, O_DQ, O_DDQ, O_TAU, O_SIGMA, O_SIGMA_INTEGRAL, O_H_HAT, O_H_TRUE, O_E, O_H_HAT_DEC, O_H_HAT_CEN = LOG_AXIS(
    "q", "dq", "ddq", "tau", "sigma", "Sigma", "h_hat", "h_true", "e", "h_hat_dec", "h_hat_cen")
NLOG = LOG_AXIS.size
LOGS_AXIS = Blocks("LOGS", "p_sw", "threshold", "mode")
L_P_SW, L_THRESHOLD, L_MODE = LOGS_AXIS("p_sw", "threshold", "mode")
NLOGS = LOGS_AXIS.size

BOTH_LOOPS_SERIES = {"h_hat_dec": O_H_HAT_DEC, "h_hat_cen": O_H_HAT_CEN}
"""The rows a run with both loops running adds (``P_BOTH_LOOPS``): each loop's estimate at every
sample, whichever is active (:data:`ism_robot.results.BOTH_LOOPS_SERIES`)."""
SERIES = {name: offset for name, offset, _ in LOG_AXIS.rows() if name != "e" and name not in BOTH_LOOPS_SERIES}
"""The result series each vector output row holds in every run (keys of
:class:`ism_robot.results.Result`: the row names)."""


def mode_flag(modes: np.ndarray) -> np.ndarray:
    """The paper's Fig. 2 flag (+1 in Mode 1, -1 in Mode 2) from modes numbered 1 and 2."""
    return np.where(np.asarray(modes) == 1, 1, -1).astype(np.int8)
