"""The trapezoidal velocity profile in NumPy, written apart from :mod:`ism_robot.kernels.profiles`
(every branch evaluated everywhere, then chosen): the oracle its compiled sampling is checked
against."""

import numpy as np


def trapezoid(rel, duration, blend, acceleration, q_start, q_end):
    """q, dq, ddq at the times ``rel`` after each profile's start; the arguments broadcast."""
    tau = np.clip(rel, 0.0, duration)
    in_first = tau < blend
    in_last = tau > duration - blend
    left = duration - tau
    q = np.where(in_first, q_start + 0.5 * acceleration * tau**2,
                 np.where(in_last, q_end - 0.5 * acceleration * left**2,
                          q_start + acceleration * blend * (tau - 0.5 * blend)))
    dq = np.where(in_first, acceleration * tau, np.where(in_last, acceleration * left, acceleration * blend))
    ddq = np.where(in_first, acceleration, np.where(in_last, -acceleration, 0.0))
    ddq = np.where((rel < 0.0) | (rel >= duration), 0.0, ddq)  # still before the start and after the arrival
    return q, dq, ddq
