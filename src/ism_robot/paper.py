"""The paper's published numbers, for side-by-side comparison.

Source: A. Ferrara, G. P. Incremona, B. Sangiovanni, "Integral Sliding Mode Based Switched
Structure Control Scheme for Robot Manipulators", Table I (ISM gains) and Table II (RMS values
per joint), Section V. "-" in the paper (a mode the strategy never uses) is ``None`` here.
"""

from __future__ import annotations

SOURCE = (
    "Ferrara, Incremona, Sangiovanni, Integral Sliding Mode Based Switched Structure Control Scheme "
    "for Robot Manipulators, Section V, Tables I and II"
)

# Table II: strategy -> one row per joint.
TABLE_II: dict[str, list[dict[str, float | None]]] = {
    "Sw": [
        {"e_rms": 0.0462, "tau_rms": 302.78, "h_dec_rms": 214.272, "h_cen_rms": 0.927},
        {"e_rms": 0.00077, "tau_rms": 103.51, "h_dec_rms": 55.274, "h_cen_rms": 0.328},
        {"e_rms": 0.001, "tau_rms": 10.397, "h_dec_rms": 34.339, "h_cen_rms": 0.580},
    ],
    "Dec": [
        {"e_rms": 0.034, "tau_rms": 253.266, "h_dec_rms": 104.294, "h_cen_rms": None},
        {"e_rms": 0.00051, "tau_rms": 98.079, "h_dec_rms": 90.550, "h_cen_rms": None},
        {"e_rms": 0.00005, "tau_rms": 10.853, "h_dec_rms": 9.804, "h_cen_rms": None},
    ],
    "Cen": [
        {"e_rms": 0.0468, "tau_rms": 156.105, "h_dec_rms": None, "h_cen_rms": 0.476},
        {"e_rms": 0.00027, "tau_rms": 94.436, "h_dec_rms": None, "h_cen_rms": 0.317},
        {"e_rms": 0.00043, "tau_rms": 10.164, "h_dec_rms": None, "h_cen_rms": 0.541},
    ],
}

# Table I: ISM gains K per joint and mode; Section V: PD gains, m, thresholds, sample time.
TABLE_I_K = {"mode1": [1000.0, 500.0, 500.0], "mode2": [2.0, 2.0, 2.0]}
SECTION_V = {
    "kp_dec": 2.5e4,
    "kd_dec": 5e3,
    "kp_cen": 200.0,
    "kd_cen": 100.0,
    "m": 1.0,
    "t_max": 150.0,
    "a_min": 0.08,
    "sample_time_s": 5e-5,
}

# Strategy labels of the paper and the registry names that implement them.
LABELS = {"Sw": "sw", "Dec": "dec", "Cen": "cen"}
