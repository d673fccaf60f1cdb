"""The reaching phase from a full result's series, in numpy: the oracle of the streaming
accumulators (:func:`ism_robot.metrics.from_accumulators`), which compute it sample by sample."""

import numpy as np

from ism_robot.analysis.model import reaching_samples


def band_ratio_series(result) -> np.ndarray:
    """|Sigma_j| over the band of the sample's mode, per sample and joint (shape (N, n))."""
    band = np.asarray(result.facts["sliding_band"], dtype=float)
    active = np.where(result["mode_flag"][:, None] == 1, band[0], band[1])
    return np.abs(result["Sigma"]) / active


def reaching_phase(result, reaching_s: float) -> tuple[dict, dict]:
    """The reaching phase of a run as its own figure, per joint, and sliding judged from t0.

    Returns
    -------
    phase : dict
        Per joint, the time at which the last excursion of |Sigma_j| beyond the band that starts
        before ``reaching_s`` ends (0 if there is none: sliding from t0), and max |Sigma_j| /
        band over ``[t0, reaching_s)``.
    from_t0 : dict
        Per mode, max |Sigma_j| / band over all of its samples (``None`` for a mode never used).
        The band is the active mode's at each sample.
    """
    ratio = band_ratio_series(result)
    dt, flag = result.sample_time, result["mode_flag"]
    k_reach = min(reaching_samples(reaching_s, dt), ratio.shape[0])
    head = ratio[:k_reach]
    phase = {"duration_s": [], "peak_band_ratio": []}
    for j in range(ratio.shape[1]):
        outside = np.flatnonzero(ratio[:, j] > 1.0)
        before = outside[outside < k_reach]
        if before.size == 0:
            phase["duration_s"].append(0.0)
        else:
            # The excursion that contains the last outside sample before reaching_s, to its end.
            k = int(before[-1])
            while k + 1 < ratio.shape[0] and ratio[k + 1, j] > 1.0:
                k += 1
            phase["duration_s"].append(float((k + 1) * dt))
        phase["peak_band_ratio"].append(float(head[:, j].max()) if head.shape[0] else None)
    from_t0 = {mode: (ratio[flag == f].max(axis=0).tolist() if (flag == f).any() else None)
               for f, mode in ((1, "mode1"), (-1, "mode2"))}
    return phase, from_t0


