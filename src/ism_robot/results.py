"""One result type for every run: labelled time series, the scenario, the seed and versions.

Array convention: time is the first axis; per-joint series have shape (N, n).
Saved as ``.npz`` (``allow_pickle=False``) with the metadata as a JSON string inside.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._io import atomic_open
from .errors import InputError

FORMAT_VERSION = 1

SERIES: dict[str, str] = {
    "t": "time, s",
    "q": "joint position, rad",
    "dq": "joint velocity, rad/s",
    "ddq": "joint acceleration, rad/s^2",
    "q_ref": "reference position, rad",
    "dq_ref": "reference velocity, rad/s",
    "ddq_ref": "reference acceleration, rad/s^2",
    "e": "position error q_ref - q, rad (joint side)",
    "de": "velocity error dq_ref - dq, rad/s (joint side)",
    "tau": "joint torque applied, N m",
    "sigma": "sliding variable m e1 + e2 of the active mode (Mode 1: motor side)",
    "Sigma": "integral sliding variable sigma + phi of the active mode",
    "h_hat": "perturbation estimate -u~ of the active mode",
    "h_true": "true perturbation of the active mode, from the plant",
    "p_sw": "switching index (NaN without a switching block)",
    "threshold": "threshold the index is compared with (NaN without a switching block)",
    "mode_flag": "+1 in Mode 1 (decentralized), -1 in Mode 2 (centralized), as in Fig. 2",
    "tool_xz": "tool-point position in the plane of motion (x, z), m",
    "controller_ns": "controller compute time of the sample, ns (-1: not measured, fast engine)",
}


def library_versions() -> dict[str, str]:
    """Versions of ism_robot and the libraries that shape its numbers."""
    import importlib.metadata as md

    import numpy
    import pinocchio

    try:
        ours = md.version("ism_robot")
    except md.PackageNotFoundError:  # running from a source tree without installation
        ours = "unknown"
    return {"ism_robot": ours, "pinocchio": pinocchio.__version__, "numpy": numpy.__version__}


@dataclass
class Result:
    """A run: time series (see :data:`SERIES`), scenario, seed, versions and run facts.

    Attributes
    ----------
    strategy
        Registry name of the strategy.
    series
        Name -> array, time first.
    scenario
        The full scenario as a plain table (:func:`ism_robot.config.to_dict`).
    seed
        The run's seed.
    versions
        Library versions (:func:`library_versions`).
    facts
        Run facts that are not time series: ``wall_s``, ``switch_times_s``, ``joint_names``.
    """

    strategy: str
    series: dict[str, np.ndarray]
    scenario: dict
    seed: int
    versions: dict = field(default_factory=library_versions)
    facts: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        unknown = sorted(set(self.series) - set(SERIES))
        if unknown:
            raise InputError(f"result: unknown series {unknown}")
        missing = sorted(set(SERIES) - set(self.series))
        if missing:
            raise InputError(f"result: missing series {missing}")
        n_samples = self.series["t"].shape[0]
        for name, value in self.series.items():
            if value.shape[:1] != (n_samples,):
                raise InputError(f"result: series '{name}' has {value.shape[:1]} samples, 't' has {n_samples}")

    def __getitem__(self, name: str) -> np.ndarray:
        return self.series[name]

    @property
    def n_samples(self) -> int:
        """Number of samples N."""
        return self.series["t"].shape[0]

    @property
    def sample_time(self) -> float:
        """Sample time T, s."""
        return float(self.scenario["sample_time_s"])

    def metadata(self) -> dict:
        """Everything but the arrays, JSON-ready."""
        return {
            "format_version": FORMAT_VERSION,
            "strategy": self.strategy,
            "scenario": self.scenario,
            "seed": self.seed,
            "versions": self.versions,
            "facts": self.facts,
        }

    def save(self, path: str | Path) -> Path:
        """Write the result to ``path`` (``.npz``) atomically.

        Returns
        -------
        pathlib.Path
            The path written.
        """
        path = Path(path)
        if path.suffix != ".npz":
            raise InputError(f"result file must end in .npz: {path}")
        meta = np.array(json.dumps(self.metadata()))
        with atomic_open(path, "wb") as handle:
            np.savez_compressed(handle, __metadata__=meta, **self.series)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "Result":
        """Read a result written by :meth:`save`.

        Raises
        ------
        InputError
            If the file does not exist or is not a result file.
        """
        path = Path(path)
        if not path.is_file():
            raise InputError(f"result file does not exist: {path}")
        try:
            with np.load(path, allow_pickle=False) as archive:
                arrays = {k: archive[k] for k in archive.files}
        except (ValueError, OSError) as exc:
            raise InputError(f"{path} is not a result file: {exc}") from exc
        if "__metadata__" not in arrays:
            raise InputError(f"{path} is not a result file (no metadata)")
        meta = json.loads(str(arrays.pop("__metadata__")))
        if meta.get("format_version") != FORMAT_VERSION:
            raise InputError(f"{path}: unsupported result format {meta.get('format_version')}")
        return cls(
            strategy=meta["strategy"],
            series=arrays,
            scenario=meta["scenario"],
            seed=meta["seed"],
            versions=meta["versions"],
            facts=meta["facts"],
        )

    def to_pandas(self):
        """The time series as a ``pandas.DataFrame`` indexed by time (needs pandas)."""
        import pandas as pd

        columns = {}
        for name, value in self.series.items():
            if name == "t":
                continue
            if value.ndim == 1:
                columns[name] = value
            else:
                for j in range(value.shape[1]):
                    columns[f"{name}[{j}]"] = value[:, j]
        return pd.DataFrame(columns, index=pd.Index(self.series["t"], name="t"))
