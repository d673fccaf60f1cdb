"""One result type for every run: labelled time series, the scenario, the seed and versions.

Array convention: time is the first axis; per-joint series have shape (N, n).
Saved as ``.npz`` (``allow_pickle=False``) with the metadata as a JSON string inside, its members
stored without compression unless asked (``benchmarks/save.py``: a 10-s paper run is 72 MB stored
in 0.2 s, 48 MB deflated in 2 s, since most of its series are float noise). Loading reads both
kinds, and trusts nothing in the file: every member's npy header (shape, dtype) is read and checked against
the metadata before any array data is, so a damaged or crafted file is an ``InputError`` naming
it, never a huge allocation.
"""

from __future__ import annotations

import json
import math
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._io import atomic_open, regular_file
from .config import sample_count
from .errors import InputError, shown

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
    "h_hat_dec": "Mode 1's perturbation estimate at every sample, both ISM loops running (switching.estimators)",
    "h_hat_cen": "Mode 2's perturbation estimate at every sample, both ISM loops running (switching.estimators)",
}
BOTH_LOOPS_SERIES = ("h_hat_dec", "h_hat_cen")
"""The series only a run with both ISM loops running has (``switching.estimators = "both"``):
both or neither."""


# Shape of each series: "t" for (N,), "n" for (N, joints), an int for a fixed second axis.
SHAPES: dict[str, object] = {name: "n" for name in SERIES}
SHAPES.update({"t": "t", "p_sw": "t", "threshold": "t", "mode_flag": "t", "controller_ns": "t", "tool_xz": 2})
INTEGER_SERIES = {"mode_flag", "controller_ns"}
# NaN is how p_sw and threshold say "no switching block"; the estimator series may carry it too.
MAY_BE_NAN = {"p_sw", "threshold", "sigma", "Sigma", "h_hat", "h_true", *BOTH_LOOPS_SERIES}
MAX_LOAD_BYTES = 2 * 2**30  # what one result file may make us allocate: ~100 s of a 12-joint run at 20 kHz
MAX_METADATA_CHARS = 2**24
MAX_NAME_CHARS = 200  # a strategy's name, or a fact's string: anything longer is not a name
MAX_NPY_HEADER = 10_000  # numpy's own default bound
MODE_FLAGS = (1, -1)  # mode_flag's values: Mode 1, Mode 2
# The run facts simulate() writes, and what each must be when present (n: the joints).
FACTS: dict[str, str] = {
    "wall_s": "number", "engine": "name", "engine_note": "text", "robot": "name", "urdf": "text",
    "switch_times_s": "numbers", "joint_names": "n names", "nominal_inertia": "n numbers",
    "gear_ratio": "n numbers", "torque_limit": "n limits", "sliding_band": "2 x n limits",
    "sliding_band_noise": "2 x n limits", "stopped_at_s": "number", "stopped_because": "text",
}
REQUIRED_FACTS = ("engine", "robot", "joint_names", "switch_times_s", "gear_ratio", "torque_limit", "sliding_band")
"""The facts every saved result carries (:func:`ism_robot.simulate.run_facts` writes them, and
the metrics and the figures read them): a result without one is refused by save and load."""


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


@dataclass(repr=False)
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
        missing = sorted(set(expected_series(self.series)) - set(self.series))
        if missing:
            raise InputError(f"result: missing series {missing}")
        n_samples = self.series["t"].shape[0]
        for name, value in self.series.items():
            if value.shape[:1] != (n_samples,):
                raise InputError(f"result: series '{name}' has {value.shape[:1]} samples, 't' has {n_samples}")

    def __getitem__(self, name: str) -> np.ndarray:
        return self.series[name]

    def _headline(self) -> str:
        horizon = self.scenario.get("horizon_s")
        horizon = f"{horizon:g} s" if isinstance(horizon, (int, float)) else "unknown"
        engine = self.facts.get("engine", "unknown")
        # From the mode flag, not the facts: a result built by hand may carry no facts.
        switches = int(np.count_nonzero(np.diff(self.series["mode_flag"])))
        return (f"Result '{self.strategy}': {self.n_samples} samples, horizon {horizon}, engine {engine}, "
                f"seed {self.seed}, {switches} switch{'es' if switches != 1 else ''}")

    def __repr__(self) -> str:
        # The dataclass's repr would print every array; this says what the run is in one line.
        return f"<{self._headline()}, {len(self.series)} series>"

    def __str__(self) -> str:
        """The headline, then the series' names grouped by shape."""
        by_shape: dict[tuple, list[str]] = {}
        for name in expected_series(self.series):  # in the documented order, however the dict was built
            by_shape.setdefault(self.series[name].shape, []).append(name)
        lines = [self._headline()]
        lines += [f"  series {shape}: {', '.join(names)}" for shape, names in by_shape.items()]
        return "\n".join(lines)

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

    def save(self, path: str | Path, *, compress: bool = False) -> Path:
        """Write the result to ``path`` (``.npz``) atomically (temporary file, then rename).

        Parameters
        ----------
        path
            File to write; must end in ``.npz``.
        compress
            Deflate each member (zlib level 1). About a third smaller for the paper's runs, and
            about ten times slower to write (``python -m benchmarks.save``); the default stores
            the members as they are in memory.

        Returns
        -------
        pathlib.Path
            The path written.

        Notes
        -----
        Either way the file is a plain npz that ``np.load(path, allow_pickle=False)`` reads.
        """
        path = Path(path)
        if path.suffix != ".npz":
            raise InputError(f"result file must end in .npz: {path}")
        where = f"result not saved to {path}"
        text = json.dumps(self.metadata())
        if len(text) > MAX_METADATA_CHARS:
            raise InputError(f"{where}: its metadata takes {len(text):,} characters; at most {MAX_METADATA_CHARS:,}")
        meta = json.loads(text)  # what load will read: JSON's types, not Python's
        layout = {name: (value.shape, value.dtype) for name, value in self.series.items()}
        check_size(layout, where)
        n_samples, n_joints = check_metadata(meta, where)
        check_layout(layout, n_samples, n_joints, where)
        check_values(self.series, where)
        members = {"__metadata__": np.array(text), **self.series}
        with atomic_open(path, "wb") as handle:
            _write_npz(handle, members, compress=compress)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "Result":
        """Read a result written by :meth:`save`, checking everything in it.

        Members may be stored or deflated, so files written with ``compress=True`` and those of
        earlier versions (``np.savez_compressed``) load as well.

        Each member's npy header is read first, and its shape and dtype compared with what the
        metadata implies (N samples of the scenario, its joints) and the total with
        :data:`MAX_LOAD_BYTES`, so that a crafted file (a decompression bomb, a header declaring
        a terabyte) is refused before anything is allocated.

        Raises
        ------
        InputError
            Naming the file and the problem: missing, empty, not an npz archive, truncated or
            damaged (bad CRC), metadata that is not the JSON :meth:`save` writes, a missing or
            unknown series, a series of the wrong shape, dtype or length, non-finite values.
        """
        path = regular_file(path, "result file")
        if path.stat().st_size == 0:
            raise InputError(f"result file {path} is empty")
        try:
            with zipfile.ZipFile(path) as archive:
                return cls._from_archive(path, archive)
        except zipfile.BadZipFile as exc:  # not a zip, truncated, or a member's CRC does not match
            raise InputError(f"result file {path} is not a readable .npz archive ({exc})") from exc
        except (OSError, EOFError, zlib.error) as exc:
            raise InputError(f"result file {path} is damaged ({type(exc).__name__}: {exc})") from exc
        except (RuntimeError, NotImplementedError) as exc:  # zipfile's for an encrypted member, an unknown method
            raise InputError(f"result file {path} has a member this reader cannot open ({exc}); save() writes "
                             "plain stored or deflated members") from exc

    @classmethod
    def _from_archive(cls, path: Path, archive: zipfile.ZipFile) -> "Result":
        members = {}
        for info in archive.infolist():
            name = info.filename.removesuffix(".npy")
            if name == info.filename or name in members:
                raise InputError(f"result file {path}: unexpected member '{info.filename}'")
            members[name] = info
        if "__metadata__" not in members:
            raise InputError(f"{path} is not a result file (no metadata)")
        headers = {name: _npy_header(path, archive, info) for name, info in members.items()}
        where = f"result file {path}"
        meta = _metadata(path, archive, members["__metadata__"], headers["__metadata__"])
        del members["__metadata__"]
        check_size({name: headers[name][:2] for name in members}, where)  # first: a bomb is named as one
        n_samples, n_joints = check_metadata(meta, where)
        check_layout({name: headers[name][:2] for name in members}, n_samples, n_joints, where)
        series = {name: _read_member(path, archive, members[name]) for name in expected_series(members)}
        check_values(series, where)
        return cls(strategy=meta["strategy"], series=series, scenario=meta["scenario"], seed=meta["seed"],
                   versions=meta["versions"], facts=meta["facts"])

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


def _write_npz(handle, members: dict[str, np.ndarray], *, compress: bool) -> None:
    """Write ``members`` to the open binary ``handle`` as an npz archive, as ``np.savez`` does.

    Written here rather than by ``np.savez``/``np.savez_compressed`` to choose the zlib level:
    level 1 gives the default level 6's size on these series (float noise, the rest smooth) in
    about half the time.
    """
    from numpy.lib import format as npy

    compression = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(handle, "w", compression=compression, compresslevel=1 if compress else None) as archive:
        for name, value in members.items():
            # force_zip64 as numpy does: a member's size is not known before it is written.
            with archive.open(f"{name}.npy", "w", force_zip64=True) as member:
                npy.write_array(member, np.asanyarray(value), allow_pickle=False)


def _npy_header(path: Path, archive: zipfile.ZipFile, info: zipfile.ZipInfo) -> tuple:
    """Shape, dtype and header length of an npz member, read without its data; checked sizes."""
    from numpy.lib import format as npy

    try:
        with archive.open(info) as handle:
            version = npy.read_magic(handle)
            if version == (1, 0):
                shape, fortran, dtype = npy.read_array_header_1_0(handle, max_header_size=MAX_NPY_HEADER)
            elif version == (2, 0):
                shape, fortran, dtype = npy.read_array_header_2_0(handle, max_header_size=MAX_NPY_HEADER)
            else:
                raise ValueError(f"npy format version {version}")
            offset = handle.tell()
    except (ValueError, EOFError) as exc:
        raise InputError(f"result file {path}: member '{info.filename}' is not an npy array ({exc})") from exc
    if dtype.hasobject:
        raise InputError(f"result file {path}: member '{info.filename}' has dtype {dtype}")
    declared = math.prod(shape) * dtype.itemsize
    # The zip's own record of the member's size must agree with the header: a bomb that lies in
    # one of them is caught here, and reading can never produce more than file_size bytes.
    if info.file_size != offset + declared:
        raise InputError(f"result file {path}: member '{info.filename}' declares {shape} of {dtype} "
                         f"({declared} bytes) but holds {info.file_size - offset}")
    return shape, dtype, offset


def _read_member(path: Path, archive: zipfile.ZipFile, info: zipfile.ZipInfo) -> np.ndarray:
    from numpy.lib import format as npy

    with archive.open(info) as handle:
        try:
            value = npy.read_array(handle, allow_pickle=False, max_header_size=MAX_NPY_HEADER)
        except ValueError as exc:  # numpy's "EOF: reading array data" for a short member
            raise InputError(f"result file {path}: member '{info.filename}' is truncated ({exc})") from exc
        handle.read(1)  # reach the member's end, where zipfile checks its CRC
    return value


def _metadata(path: Path, archive: zipfile.ZipFile, info: zipfile.ZipInfo, header: tuple) -> dict:
    """The metadata member, parsed and checked to be the table :meth:`Result.metadata` writes."""
    shape, dtype = header[:2]
    if shape != () or dtype.kind != "U" or dtype.itemsize > 4 * MAX_METADATA_CHARS:
        raise InputError(f"result file {path}: metadata has shape {shape} and dtype {dtype}, "
                         "expected one JSON string")
    try:
        meta = json.loads(str(_read_member(path, archive, info)))
    except json.JSONDecodeError as exc:
        raise InputError(f"result file {path}: metadata is not JSON ({exc})") from exc
    except RecursionError as exc:
        raise InputError(f"result file {path}: metadata is JSON nested too deeply to be a result's") from exc
    if not isinstance(meta, dict):
        raise InputError(f"result file {path}: metadata is not a JSON table")
    if meta.get("format_version") != FORMAT_VERSION:
        raise InputError(f"{path}: unsupported result format {meta.get('format_version')}")
    return meta


def check_metadata(meta: dict, where: str) -> tuple[int, int]:
    """Check a result's metadata (as JSON reads it back) and return the samples N and joints n
    its scenario implies: what :meth:`Result.save` refuses to write and :meth:`Result.load` to read.

    Raises
    ------
    InputError
        Starting with ``where``, naming the key: a missing key or one of the wrong type, a
        strategy name too long to be a name, a seed outside [0, 2^64), a scenario that is not a
        valid scenario, a fact of :data:`REQUIRED_FACTS` missing, a fact of :data:`FACTS` of the
        wrong kind or size.
    """
    from .config import from_dict

    for key, kind in (("strategy", str), ("scenario", dict), ("seed", int), ("versions", dict), ("facts", dict)):
        if not isinstance(meta.get(key), kind) or isinstance(meta.get(key), bool):
            got = type(meta.get(key)).__name__ if key in meta else "missing"
            raise InputError(f"{where}: metadata key '{key}' is missing or not a {kind.__name__} (it is {got})")
    if not 0 < len(meta["strategy"]) <= MAX_NAME_CHARS:
        raise InputError(f"{where}: the strategy name has {len(meta['strategy']):,} characters; 1 to {MAX_NAME_CHARS}")
    if not 0 <= meta["seed"] < 2**64:
        raise InputError(f"{where}: the seed {shown(meta['seed'])} is outside [0, 2**64)")
    try:
        from_dict(meta["scenario"])
    except InputError as exc:
        raise InputError(f"{where}: metadata's scenario: {exc}") from exc
    except RecursionError as exc:
        raise InputError(f"{where}: metadata's scenario is nested too deeply") from exc
    n_samples, n_joints = _expected_size(where, meta)
    missing = [name for name in REQUIRED_FACTS if name not in meta["facts"]]
    if missing:
        raise InputError(f"{where}: metadata's facts lack {', '.join(repr(m) for m in missing)} (every result of a "
                         "run has them)")
    for name, kind in FACTS.items():
        if name in meta["facts"] and not _is_fact(meta["facts"][name], kind, n_joints):
            raise InputError(f"{where}: fact '{name}' must be {kind.replace('n ', f'{n_joints} ')}, got "
                             f"{shown(meta['facts'][name])}")
    return n_samples, n_joints


def _is_fact(value, kind: str, n: int) -> bool:
    """Whether ``value`` is of the :data:`FACTS` ``kind`` for ``n`` joints."""
    def number(x, finite=True):
        return isinstance(x, (int, float)) and not isinstance(x, bool) and (math.isfinite(x) or not finite)

    def numbers(x, count=None, finite=True):
        return isinstance(x, list) and (count is None or len(x) == count) and all(number(v, finite) for v in x)

    return {
        "number": lambda: number(value),
        "name": lambda: isinstance(value, str) and len(value) <= MAX_NAME_CHARS,
        "text": lambda: isinstance(value, str) and len(value) <= 100 * MAX_NAME_CHARS,
        "numbers": lambda: numbers(value),
        "n names": lambda: isinstance(value, list) and len(value) == n
        and all(isinstance(v, str) and len(v) <= MAX_NAME_CHARS for v in value),
        "n numbers": lambda: numbers(value, n),
        "n limits": lambda: numbers(value, n, finite=False) and all(not math.isnan(v) for v in value),
        "2 x n limits": lambda: isinstance(value, list) and len(value) == 2
        and all(numbers(row, n, finite=False) and all(not math.isnan(v) for v in row) for row in value),
    }[kind]()


def check_size(layout: dict[str, tuple], where: str) -> None:
    """Refuse series (name -> (shape, dtype)) that together take more than :data:`MAX_LOAD_BYTES`.

    Raises
    ------
    InputError
        Starting with ``where``, with the size.
    """
    total = sum(math.prod(shape) * dtype.itemsize for shape, dtype in layout.values())
    if total > MAX_LOAD_BYTES:
        raise InputError(f"{where} would take {total / 2**30:.3g} GiB of memory; at most "
                         f"{MAX_LOAD_BYTES / 2**30:.3g} GiB")


def expected_series(names) -> list[str]:
    """The series a result holding ``names`` must have: every one of :data:`SERIES`, but
    :data:`BOTH_LOOPS_SERIES` only if it has one of them."""
    both = any(name in names for name in BOTH_LOOPS_SERIES)
    return [name for name in SERIES if both or name not in BOTH_LOOPS_SERIES]


def check_layout(layout: dict[str, tuple], n_samples: int, n_joints: int, where: str) -> None:
    """Check a result's series by name -> (shape, dtype) against N samples of n joints.

    Raises
    ------
    InputError
        Starting with ``where``: a missing or unknown series, one of the wrong shape or dtype
        (float64 for float series, an integer of at most 64 bits for the others).
    """
    unknown = sorted(set(layout) - set(SERIES))
    missing = sorted(set(expected_series(layout)) - set(layout))
    if unknown or missing:
        raise InputError(f"{where}: " + "; ".join(
            part for part in (f"missing series {missing}" if missing else "",
                              f"unknown series {unknown}" if unknown else "") if part))
    for name in expected_series(layout):
        shape, dtype = layout[name]
        second = {"t": (), "n": (n_joints,)}.get(SHAPES[name], (SHAPES[name],))
        if tuple(shape) != (n_samples, *second):
            raise InputError(f"{where}: series '{name}' has shape {tuple(shape)}, expected "
                             f"{(n_samples, *second)} ({n_samples} samples of the scenario)")
        integer = name in INTEGER_SERIES
        if dtype.kind != ("i" if integer else "f") or dtype.itemsize > 8 or (not integer and dtype.itemsize != 8):
            raise InputError(f"{where}: series '{name}' has dtype {dtype}, expected "
                             + ("an integer" if integer else "float64"))


def check_values(series: dict[str, np.ndarray], where: str) -> None:
    """Check a result's series' values: finite (but where :data:`MAY_BE_NAN`), time increasing,
    the mode flag +1 or -1.

    Raises
    ------
    InputError
        Starting with ``where``, naming the series.
    """
    for name, value in series.items():
        if name not in MAY_BE_NAN and value.dtype.kind == "f" and not np.isfinite(value).all():
            raise InputError(f"{where}: series '{name}' has non-finite values")
    if not (np.diff(series["t"]) > 0).all():
        raise InputError(f"{where}: time 't' is not increasing")
    flags = series["mode_flag"]
    if not np.isin(flags, MODE_FLAGS).all():
        raise InputError(f"{where}: series 'mode_flag' has values {sorted(set(np.unique(flags).tolist()) - set(MODE_FLAGS))[:5]}; "
                         "only +1 (Mode 1) and -1 (Mode 2)")


def _expected_size(where: str, meta: dict) -> tuple[int, int]:
    """Samples N and joints n the metadata's scenario implies (what the arrays must match)."""
    scenario = meta["scenario"]
    try:
        horizon, dt = float(scenario["horizon_s"]), float(scenario["sample_time_s"])
        n_joints = len(scenario["initial"]["q"])
        n_samples = sample_count(horizon, dt)
    except (KeyError, TypeError, ValueError, ZeroDivisionError, OverflowError) as exc:
        raise InputError(f"{where}: metadata's scenario lacks horizon_s, sample_time_s or "
                         f"initial.q ({type(exc).__name__}: {exc})") from exc
    if not (horizon > 0 and dt > 0 and n_samples >= 1 and n_joints >= 1):
        raise InputError(f"{where}: metadata's scenario has horizon_s {horizon}, sample_time_s {dt}, "
                         f"{n_joints} joints")
    return n_samples, n_joints
