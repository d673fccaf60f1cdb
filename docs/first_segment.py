"""Sw's first segment on the paper's scenario: what the estimator reads before the first switch.

    python docs/first_segment.py
"""

import numpy as np

from ism_robot import Scenario, simulate
from ism_robot.metrics import filtered_true_h

r = simulate(Scenario(), "sw", engine="fast")
first = r["t"] < r.facts["switch_times_s"][0]
h_hat, truth = r["h_hat"][first], filtered_true_h(r)[first]
skip = int(0.01 / r.sample_time)  # the filter's first 10 ms
error = np.sqrt(np.sum((h_hat - truth)[skip:] ** 2) / np.sum(truth[skip:] ** 2))
print(f"first switch at {r.facts['switch_times_s'][0]:.3f} s")
print("max |Sigma| in the segment:", np.round(np.abs(r["Sigma"][first]).max(axis=0), 1))
print("h_hat at its end:", np.round(h_hat[-1], 0), " filtered true h:", np.round(truth[-1], 0))
print(f"estimate off the filtered true h over the segment (after 10 ms): {100 * error:.0f} %")
