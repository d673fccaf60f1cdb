"""Campaigns: many runs over a grid or a random sample of scenario parameters, one table out.

A campaign file (TOML)::

    name = "noise_and_payload"
    strategies = ["sw", "dec", "cen"]
    imports = ["my_laws.py"]      # optional: modules registering strategies (dotted names, or .py
                                  #   files relative to this file), imported here and on every worker
    base = "my_scenario.toml"     # optional, relative to this file; default: the paper's
    horizon_s = 2.0               # optional override of the base scenario's horizon
    sampling = "grid"             # or "random" (then: samples = 50, seed = 0)
    chunk_runs = 32               # runs per chunk: the unit that is written and resumed

    [parameters]                  # dotted scenario keys (ism-robot scenario --dump), and
    seed = [0, 1, 2]              #   reference.speed_factor, mode1.K_scale, mode2.K_scale
    "noise.dq_std" = [1e-5, 1e-4]
    "mismatch.payload_kg" = [0.0, 2.0]
    "reference.speed_factor" = { low = 1.0, high = 3.0 }        # random sampling only
    "switching.a_min" = { choices = [0.03, 0.08, 0.3] }          # random sampling only

Every run is a full, validated :class:`~ism_robot.config.Scenario` before any work starts, so a
bad file (unknown parameter, empty range, wrong type) fails at once with the key's name.

Runs are grouped by chunk; each chunk runs on the batched engine (metrics only) and is written
atomically as ``chunks/chunk-NNNNN.parquet`` under the output folder, so a killed campaign,
rerun with the same file and folder, skips its finished chunks and ends with the same table.
A run that diverges is a row marked so (:data:`DIVERGED_COLUMNS`), the other runs of its batch
are run again without it, and the campaign goes on; a component that raises stops it.
With a Dask scheduler address the chunks run as tasks on the cluster's workers (which must import
ism_robot and the campaign's ``imports``, know its strategies and see the output folder; all is
checked before any chunk is sent).

The folder's ``campaign.json`` holds a fingerprint of everything that decides the table's rows
(every run's strategy and full resolved scenario, its seed among them, the chunking and the
version of ism_robot), so a resume either ends with exactly the table of an uninterrupted run or
is refused, naming what differs. Every chunk file carries the fingerprint too (a column), checked
on resume and on assembly, so a chunk of another campaign is refused by name. A folder belongs
to one sweep at a time: a sweep holds a lock on it (``fcntl.flock`` of :data:`LOCK_NAME`) while
it writes, and a second sweep into the same folder is refused. A folder with chunks but no
``campaign.json`` is refused, since nothing says whose chunks they are. Nothing is written before
the whole campaign is validated, and a campaign that fails before finishing a chunk leaves nothing.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from . import config as config_mod
from ._io import atomic_open, read_toml
from .config import Scenario
from .control.base import import_strategy_modules, strategy_class
from .errors import ComponentError, InputError, SimulationError, shown
from .metrics import JOINT_METRICS, JointMetrics, Metrics

DERIVED = {"reference.speed_factor", "mode1.K_scale", "mode2.K_scale"}
MANIFEST_FORMAT = 3  # 2: the fingerprint covers the chunking; 3: and the code version, and every chunk carries it
FINGERPRINT_COLUMN = "campaign_fingerprint"  # every chunk's and the table's: the campaign its rows belong to
LOCK_NAME = ".sweep.lock"  # in the output folder while a sweep writes it
MAX_RUNS = 200_000  # the run list alone is ~1 KB a run, and every scenario is built once to validate it
MAX_SAMPLES = 1e11  # simulated samples of all runs together: ~5 days on a 2-core machine
SAMPLES_PER_S = 2.5e5  # batched engine, 2-core machine (examples/campaign_robustness.toml): estimates only
SCHEDULER_TIMEOUT_S = 5.0
WORKER_WAIT_S = 10.0  # a scheduler without workers after this long is refused
NO_WORKERS_GRACE_S = 30.0  # a campaign whose every worker is gone for this long stops
TOP_KEYS = {"name", "strategies", "imports", "base", "horizon_s", "sampling", "samples", "seed", "chunk_runs",
            "parameters", "objective"}
OBJECTIVES = ("table_ii",)


@dataclass(frozen=True)
class Run:
    """One run of a campaign: its number, strategy, swept values and full scenario."""

    run_id: int
    strategy: str
    values: dict
    scenario: Scenario


@dataclass
class Campaign:
    """A parsed campaign: every run, already validated."""

    name: str
    strategies: list[str]
    parameter_names: list[str]
    runs: list[Run]
    chunk_runs: int
    source: dict = field(default_factory=dict)
    imports: list[str] = field(default_factory=list)
    """Modules that register the campaign's strategies (file paths absolute), imported by every worker."""

    @cached_property
    def fingerprint(self) -> str:
        """Hash of everything that decides the table's rows: the runs (strategy, swept values and
        full resolved scenario, whose seed is among them), the chunking and the code version.

        The chunking is in because a chunk is the unit that is skipped on resume: the same runs
        cut differently would skip the wrong runs or repeat some. The version is in because
        another version may compute other rows from the same runs.
        """
        from . import __version__

        text = json.dumps({"format": MANIFEST_FORMAT, "version": __version__, "chunk_runs": self.chunk_runs,
                           "runs": [[r.run_id, r.strategy, r.values, config_mod.to_dict(r.scenario)]
                                    for r in self.runs]}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def manifest(self) -> dict:
        """What ``campaign.json`` holds: the fingerprint and the facts a refusal names."""
        from . import __version__

        return {"format": MANIFEST_FORMAT, "name": self.name, "fingerprint": self.fingerprint,
                "version": __version__, "runs": len(self.runs), "chunk_runs": self.chunk_runs, "chunks": len(self.chunks()),
                "source": self.source}

    def check(self) -> None:
        """Build every distinct scenario of the campaign (robot files, per-joint sizes, reference)
        and every run's strategy on it, with the program the compiled engine would run (the
        registered names of its rule and filters, its components' signatures and shapes).

        Raises
        ------
        InputError
            Naming the first run whose scenario or strategy does not build, and its values.
        """
        from .control.compiled import runs_compiled
        from .control.factory import make
        from .engine.plan import program
        from .setup import build

        setups, checked = {}, set()
        for run in self.runs:
            try:
                setup = setups.get(id(run.scenario))
                if setup is None:  # the strategies of one combination share its scenario
                    setup = setups[id(run.scenario)] = build(run.scenario)
                if (id(run.scenario), run.strategy) in checked:
                    continue
                checked.add((id(run.scenario), run.strategy))
                strategy = make(run.strategy, setup)
                if runs_compiled(strategy) is None:  # its components compile for their signatures, too
                    program(setup, strategy).addresses()
            except InputError as exc:
                raise InputError(f"campaign run {run.run_id} (values {run.values}): {exc}") from exc

    def chunks(self) -> list[list[Run]]:
        """The runs cut into chunks of ``chunk_runs``."""
        return [self.runs[i : i + self.chunk_runs] for i in range(0, len(self.runs), self.chunk_runs)]


def _scalar_keys() -> dict[str, type]:
    """Dotted scenario keys and their types."""
    import dataclasses
    import typing

    keys = {}

    def walk(cls, prefix):
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            hint = hints[f.name]
            if dataclasses.is_dataclass(hint):
                walk(hint, f"{prefix}{f.name}.")
            else:
                keys[f"{prefix}{f.name}"] = hint

    walk(Scenario, "")
    return keys


def _apply(base: Scenario, values: dict) -> Scenario:
    """The base scenario with swept values applied (dotted keys and derived factors)."""
    table = config_mod.to_dict(base)
    for key, value in values.items():
        if key == "reference.speed_factor":
            from .scenarios import with_speed_factor

            try:
                if isinstance(value, (bool, str)):
                    raise TypeError(value)
                factor = float(value)
            except (TypeError, ValueError) as exc:
                raise InputError(f"campaign parameter 'reference.speed_factor' must be a number, got {value!r}") from exc
            table = config_mod.to_dict(with_speed_factor(config_mod.from_dict(table, base=Scenario()), factor))
        elif key in ("mode1.K_scale", "mode2.K_scale"):
            mode = key.split(".")[0]
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise InputError(f"campaign parameter '{key}' must be a positive number (it multiplies "
                                 f"{mode}.K), got {value!r}")
            table[mode]["K"] = [float(value) * x for x in table[mode]["K"]]
        else:
            node = table
            *path, leaf = key.split(".")
            for part in path:
                node = node[part]
            node[leaf] = value
    return config_mod.from_dict(table, base=Scenario())


def _grid_values(key: str, spec) -> list:
    if not isinstance(spec, list):
        raise InputError(f"campaign parameter '{key}': a grid takes a list of values, got {spec!r}")
    if not spec:
        raise InputError(f"campaign parameter '{key}': empty list of values")
    return spec


def _random_values(key: str, spec, rng: np.random.Generator, count: int) -> list:
    if isinstance(spec, list):
        spec = {"choices": spec}
    if not isinstance(spec, dict):
        raise InputError(f"campaign parameter '{key}': give a list, {{choices = [...]}} or {{low, high}}, got {spec!r}")
    unknown = sorted(set(spec) - {"choices", "low", "high", "log", "integer"})
    if unknown:
        raise InputError(f"campaign parameter '{key}': unknown field(s) {unknown}")
    if "choices" in spec:
        choices = spec["choices"]
        if not isinstance(choices, list) or not choices:
            raise InputError(f"campaign parameter '{key}': empty choices")
        return [choices[i] for i in rng.integers(0, len(choices), size=count)]
    try:
        low, high = float(spec["low"]), float(spec["high"])
    except KeyError as exc:
        raise InputError(f"campaign parameter '{key}': a range needs low and high") from exc
    except (TypeError, ValueError) as exc:
        raise InputError(f"campaign parameter '{key}': low and high must be numbers") from exc
    if not (math.isfinite(low) and math.isfinite(high)):
        raise InputError(f"campaign parameter '{key}': low and high must be finite, got [{low}, {high}]")
    if not low < high:
        raise InputError(f"campaign parameter '{key}': empty range [{low}, {high}]")
    if spec.get("log"):
        if low <= 0:
            raise InputError(f"campaign parameter '{key}': a log range needs low > 0")
        draws = np.exp(rng.uniform(math.log(low), math.log(high), size=count))
    else:
        draws = rng.uniform(low, high, size=count)
    if spec.get("integer"):
        return [int(round(x)) for x in draws]
    return [float(x) for x in draws]


def _check_shape(table: dict) -> None:
    """Check what a campaign table says without running anything: its keys, their types and
    values, the swept keys' names (not their values, which may name components that the
    campaign's ``imports`` register).

    Raises
    ------
    InputError
        Naming the first key that is unknown or of the wrong type or value.
    """
    unknown = sorted(set(table) - TOP_KEYS)
    if unknown:
        raise InputError(f"unknown campaign key(s) {unknown}; known: {sorted(TOP_KEYS)}")
    imports = table.get("imports", [])
    if not isinstance(imports, list) or not all(isinstance(m, str) and m.strip() for m in imports):
        raise InputError(f"campaign key 'imports' must be a list of module names or .py file paths, got {imports!r}")
    strategies = table.get("strategies", ["sw", "dec", "cen"])
    if not isinstance(strategies, list) or not strategies:
        raise InputError("campaign key 'strategies' must be a non-empty list of strategy names")
    if "base" in table and not isinstance(table["base"], str):
        raise InputError(f"campaign key 'base' must be a scenario file path, got {table['base']!r}")
    parameters = table.get("parameters", {})
    if not isinstance(parameters, dict):
        raise InputError("campaign key 'parameters' must be a table")
    known = _scalar_keys()
    for key in parameters:
        if key not in known and key not in DERIVED:
            raise InputError(f"unknown campaign parameter '{key}'; use a dotted scenario key "
                             f"(ism-robot scenario --dump) or one of {sorted(DERIVED)}")
    sampling = table.get("sampling", "grid")
    if sampling == "grid":
        for key, spec in parameters.items():
            _grid_values(key, spec)
    elif sampling == "random":
        count = table.get("samples")
        if not isinstance(count, int) or isinstance(count, bool) or count < 1:
            raise InputError("campaign key 'samples' must be a positive integer for random sampling")
        seed = table.get("seed", 0)
        if not isinstance(seed, int) or isinstance(seed, bool):
            raise InputError("campaign key 'seed' must be an integer")
        if not 0 <= seed < 2**63:  # numpy's generator takes no negative seed; 2**63 and up overflow elsewhere
            raise InputError(f"campaign key 'seed' must be in [0, 2**63), got {seed}")
    else:
        raise InputError(f"campaign key 'sampling' must be 'grid' or 'random', got {sampling!r}")
    chunk_runs = table.get("chunk_runs", 32)
    if not isinstance(chunk_runs, int) or isinstance(chunk_runs, bool) or chunk_runs < 1:
        raise InputError("campaign key 'chunk_runs' must be a positive integer")
    objective = table.get("objective")
    if objective is not None:
        if objective not in OBJECTIVES:
            raise InputError(f"campaign key 'objective' must be one of {list(OBJECTIVES)}, got {objective!r}")
        if not {"sw", "dec", "cen"} <= {str(s).lower() for s in strategies}:
            raise InputError("campaign key 'objective' = 'table_ii' needs the strategies sw, dec and cen")


def parse(table: dict, *, folder: Path | None = None, check: bool = True) -> Campaign:
    """Build and validate a campaign from its parsed TOML table.

    Parameters
    ----------
    table
        The parsed campaign file.
    folder
        Folder that a relative ``base``, or a relative file path of ``imports``, is relative to.
    check
        Also build every distinct scenario (:meth:`Campaign.check`), so that a per-joint size
        that does not fit the robot fails here rather than in a chunk.

    Raises
    ------
    InputError
        On an unknown parameter, an empty range, a wrong type, a module of ``imports`` that does not
        import, a campaign too large (its size is computed before its runs are made), or any run
        whose scenario is invalid, naming the key.
    """
    _check_shape(table)
    # Only now, the file's shape valid: these modules are code, and they register strategies and
    # components that the rest of the checks look up.
    imports = import_strategy_modules(table.get("imports", []), option="campaign key 'imports'", folder=folder)
    strategies = [str(s).lower() for s in table.get("strategies", ["sw", "dec", "cen"])]
    for name in strategies:
        strategy_class(name)
    base = Scenario()
    if "base" in table:
        path = Path(table["base"])
        base = config_mod.load(path if path.is_absolute() or folder is None else folder / path)
    if "horizon_s" in table:
        base = config_mod.from_dict({"horizon_s": table["horizon_s"]}, base=base)
    parameters = table.get("parameters", {})
    names = list(parameters)
    if table.get("sampling", "grid") == "grid":
        axes = [_grid_values(k, parameters[k]) for k in names]
        _check_size(math.prod(len(a) for a in axes) * len(strategies), base,
                    " x ".join(f"{len(a)} {k}" for k, a in zip(names, axes)) or "1 scenario", len(strategies))
        combos = [dict(zip(names, values)) for values in itertools.product(*axes)] if names else [{}]
    else:
        count = table["samples"]
        _check_size(count * len(strategies), base, f"{count} samples", len(strategies))
        rng = np.random.default_rng(table.get("seed", 0))
        columns = {k: _random_values(k, parameters[k], rng, count) for k in names}
        combos = [{k: columns[k][i] for k in names} for i in range(count)]
    chunk_runs = table.get("chunk_runs", 32)
    from .engine.batched import check_batch_memory

    check_batch_memory(min(chunk_runs, len(combos) * len(strategies)), len(base.initial.q),
                       what=f"campaign key 'chunk_runs' = {chunk_runs}: a chunk of")
    runs = []
    for values in combos:
        try:
            scenario = _apply(base, values)
        except InputError as exc:
            raise InputError(f"campaign values {shown(values, 300)}: {exc}") from exc
        for strategy in strategies:
            runs.append(Run(len(runs), strategy, values, scenario))
    samples = sum(_samples(run.scenario) for run in runs)
    if samples > MAX_SAMPLES:  # a swept horizon or sample time can make the runs long as well as many
        raise InputError(f"campaign asks for {samples:.3g} simulated samples ({_duration(samples)} at "
                         f"~{SAMPLES_PER_S:.2g} samples/s); at most {MAX_SAMPLES:.0e}: shorten the horizon "
                         "or split the campaign")
    campaign = Campaign(str(table.get("name", "campaign")), strategies, names, runs, chunk_runs, source=table,
                        imports=imports)
    if check:
        campaign.check()
    return campaign


def _samples(scenario: Scenario) -> int:
    return config_mod.sample_count(scenario.horizon_s, scenario.sample_time_s)


def _duration(samples: float) -> str:
    seconds = samples / SAMPLES_PER_S
    for unit, size in (("days", 86400), ("h", 3600), ("min", 60)):
        if seconds >= size:
            return f"~{seconds / size:.3g} {unit}"
    return f"~{seconds:.2g} s"


def _check_size(n_runs: int, base: Scenario, what: str, n_strategies: int) -> None:
    """Refuse an absurd campaign from its run count, before its runs are materialized."""
    samples = n_runs * _samples(base)
    if n_runs > MAX_RUNS or samples > MAX_SAMPLES:
        raise InputError(f"campaign has {n_runs:.4g} runs ({what} x {n_strategies} strategies): "
                         f"~{n_runs * 1e3 / 2**30:.3g} GiB for the run list alone and {samples:.3g} simulated "
                         f"samples ({_duration(samples)} at ~{SAMPLES_PER_S:.2g} samples/s); at most "
                         f"{MAX_RUNS:,} runs and {MAX_SAMPLES:.0e} samples: split the campaign")


def load(path: str | Path, *, check: bool = True) -> Campaign:
    """Read and validate a campaign file (see the module docstring); see :func:`parse`."""
    path = Path(path)
    table = read_toml(path, "campaign file")
    if not table:  # more likely the wrong file than the wish for one default run per strategy
        raise InputError(f"campaign file {path} is empty: a campaign names its [parameters], its strategies "
                         "or its base scenario (see `ism-robot sweep --help`)")
    return parse(table, folder=path.parent, check=check)


DIVERGED_COLUMNS = ("diverged", "diverged_at_s", "diverged_because")
"""The columns that mark a run whose state left the finite numbers (every row has them)."""


def _identity(run: Run) -> dict:
    """The columns that say which run a row is: its id, strategy, seed and swept values."""
    row = {"run_id": run.run_id, "strategy": run.strategy, "seed": run.scenario.seed}
    for key, value in run.values.items():
        row[key] = value if not isinstance(value, list) else json.dumps(value)
    return row


def _flatten(run: Run, metrics: Metrics) -> dict:
    """The row of a run: its identity, its metrics (:meth:`~ism_robot.metrics.Metrics.to_row`),
    its checks (``toggles``, ``admissible``, ``inadmissible_because``) and not diverged."""
    from .checks import inadmissible, judge

    row = {**_identity(run), **metrics.to_row()}
    switch_times = row.pop("switch_times_s")  # (the table's column after the checks')
    judged = judge(metrics, config_mod.to_dict(run.scenario))
    reasons = inadmissible(judged)
    row.update(toggles=judged.toggles, admissible=not reasons, inadmissible_because="; ".join(reasons),
               switch_times_s=switch_times)
    row.update(zip(DIVERGED_COLUMNS, (False, math.nan, "")))
    return row


def _diverged_row(run: Run, exc: SimulationError) -> dict:
    """The row of a run that diverged: its id, strategy, seed and values, when and why it
    stopped (``diverged_at_s``: the error's ``time_s``; NaN if it has none), no metrics, and not
    admissible."""
    text = str(_in_run(exc, run))
    at = getattr(exc, "time_s", None)
    row = _identity(run)
    row.update(zip(DIVERGED_COLUMNS, (True, math.nan if at is None else float(at), text[:2000])))
    row.update(admissible=False, inadmissible_because=f"diverged: {text[:2000]}")
    return row


def _batch_rows(members: list[Run], setups: dict, strategy: str, threads) -> dict:
    """The rows of one batch of runs (one strategy and model); a run that diverges gets its
    :func:`_diverged_row` and the others are run again without it (a batch stops at its first failure).

    Raises
    ------
    ComponentError
        A component (a plug-in's law, filter, ...) raised in a run: a defect, not a result, which
        stops the chunk, naming the run.
    SimulationError
        A run diverged in a batch that does not say which (never so with the batched engine).
    """
    from .engine.batched import run_batch
    from .engine.plan import FastPathUnavailable
    from .metrics import summarize
    from .simulate import simulate

    rows = {}
    left = list(members)
    while left:
        try:
            metrics = run_batch([setups[r.run_id] for r in left], strategy, threads=threads)["metrics"]
        except FastPathUnavailable:
            for r in left:  # one by one, on the reference engine
                try:
                    rows[r.run_id] = _flatten(r, summarize(simulate(setups[r.run_id], strategy)))
                except SimulationError as exc:
                    rows[r.run_id] = _diverged_row(r, exc)
                except ComponentError as exc:
                    raise _in_run(exc, r) from exc
            return rows
        except (ComponentError, SimulationError) as exc:
            b = getattr(exc, "scenario", None)  # the failed scenario's index in the batch
            if b is None and len(left) == 1:
                b = 0
            if b is None or b >= len(left):
                raise type(exc)(f"campaign runs {', '.join(str(r.run_id) for r in left)}: {exc}") from exc
            if isinstance(exc, ComponentError):
                raise _in_run(exc, left[b]) from exc
            rows[left[b].run_id] = _diverged_row(left[b], exc)
            del left[b]
            continue
        for run, m in zip(left, metrics):
            rows[run.run_id] = _flatten(run, m)
        break
    return rows


def run_chunk(runs: list[Run], *, threads: int | None = None) -> list[dict]:
    """Metrics rows of a chunk of runs: batched engine per (strategy, model) group.

    A run that diverges is a row too, marked (:data:`DIVERGED_COLUMNS`, see :func:`_diverged_row`);
    a component that raises stops the chunk (:func:`_batch_rows`).
    """
    from .engine.batched import _model_key
    from .setup import build

    setups = {run.run_id: build(run.scenario) for run in runs}
    groups: dict = {}
    for run in runs:
        # One batch runs one compiled law, filter, index and rule per mode: group by their names too.
        groups.setdefault((run.strategy, _model_key(setups[run.run_id]), _component_names(run.scenario)),
                          []).append(run)
    rows = {}
    for (strategy, _, _), members in groups.items():
        rows.update(_batch_rows(members, setups, strategy, threads))
    return [rows[r.run_id] for r in runs]


def _component_names(scenario: Scenario) -> tuple:
    """The registered components a scenario names (rule, filters, indices)."""
    sw = scenario.switching
    return sw.rule, sw.mode1_index, sw.mode2_index, scenario.mode1.filter, scenario.mode2.filter


def _in_run(exc: Exception, run: Run) -> Exception:
    """``exc`` (a run's failure) with the campaign run it happened in, id and values, in front
    (in place of its index in the batch, which means nothing to the campaign's user)."""
    text = str(exc)
    b = getattr(exc, "scenario", None)
    if b is not None:
        text = text.replace(f"scenario {b} of the batch, ", "", 1)
    named = type(exc)(f"campaign run {run.run_id} (values {run.values}): {text}")
    named.time_s = getattr(exc, "time_s", None)
    return named


def _chunk_path(out_dir: Path, index: int) -> Path:
    return out_dir / "chunks" / f"chunk-{index:05d}.parquet"


def _write_chunk(rows: list[dict], path: Path, fingerprint: str) -> Path:
    """Write a chunk's rows, each stamped with the campaign's ``fingerprint``."""
    import pandas as pd

    frame = pd.DataFrame(rows)
    frame.insert(0, FINGERPRINT_COLUMN, fingerprint)
    # Atomic (temporary file, then rename) and idempotent: when Dask reruns the task of a lost
    # worker, or two workers finish the same chunk, each rename replaces whole files of equal rows.
    with atomic_open(path, "wb") as handle:
        frame.to_parquet(handle, index=False)
    return path


def _check_owner(out: Path, fingerprint: str) -> None:
    """Refuse to write into ``out`` unless its ``campaign.json`` is the campaign's ``fingerprint``'s.

    Raises
    ------
    InputError
        If the folder has no manifest (not shared with this process, or removed) or the manifest
        is another campaign's (the folder was taken over while the chunk ran).
    """
    manifest = out / "campaign.json"
    if not manifest.is_file():
        raise InputError(f"the worker does not see the campaign's output folder {out} (not a shared path?)")
    owner = _read_manifest(manifest)["fingerprint"]
    if owner != fingerprint:
        raise InputError(f"{out} now belongs to another campaign (fingerprint {owner}, this chunk's {fingerprint}); "
                         "the chunk was not written")


def compute_chunk(runs: list[Run], out_dir: str, index: int, fingerprint: str, threads: int | None = None,
                  imports: Sequence[str] = ()) -> str:
    """Run one chunk and write it as chunk ``index`` of ``out_dir`` (the task a Dask worker runs).

    The runs travel with the task, so a worker needs neither the campaign file nor its base
    scenario, and computes exactly the runs the client fingerprinted. A worker is a process of
    its own: it imports ``imports`` (the modules registering the strategies) itself. The chunk
    is written only if the folder still belongs to the campaign of ``fingerprint``.
    """
    out = Path(out_dir)
    _check_owner(out, fingerprint)
    import_strategy_modules(imports, option="the campaign's imports")
    rows = run_chunk(runs, threads=threads)
    _check_owner(out, fingerprint)
    path = _chunk_path(out, index)
    _write_chunk(rows, path, fingerprint)
    return str(path)


def worker_check(out_dir: str, imports: Sequence[str] = (), strategies: Sequence[str] = ()) -> bool:
    """Whether this process sees ``out_dir``'s ``campaign.json`` (run on every Dask worker first).

    Being a function of ism_robot, it also proves the worker imports ism_robot: a worker that
    cannot unpickle it fails the check instead of crashing on the first chunk. So does a worker
    that cannot import ``imports`` or resolve ``strategies`` (an installed plug-in missing there).

    Raises
    ------
    InputError
        Naming the module that does not import, or the strategy that is unknown, on this worker.
    """
    import_strategy_modules(imports, option="the campaign's imports")
    for name in strategies:
        strategy_class(name)
    return (Path(out_dir) / "campaign.json").is_file()


def _read_manifest(manifest: Path) -> dict:
    try:
        old = json.loads(manifest.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{manifest} is not readable JSON ({exc}); it is not a campaign folder of "
                         "ism-robot, or was damaged: use another output folder") from exc
    if not isinstance(old, dict) or not isinstance(old.get("fingerprint"), str):
        raise InputError(f"{manifest} is not a campaign manifest of ism-robot (no fingerprint); "
                         "use another output folder")
    return old


def _orphans(out_dir: Path) -> str:
    """What results a folder holds, described for a refusal ('' if none)."""
    chunks = sorted((out_dir / "chunks").glob("chunk-*.parquet")) if (out_dir / "chunks").is_dir() else []
    found = [f"{len(chunks)} chunk file(s)"] if chunks else []
    found += [name for name in ("results.parquet",) if (out_dir / name).exists()]
    return " and ".join(found)


def _finished(campaign: Campaign, out_dir: Path) -> list[int]:
    return [i for i in range(len(campaign.chunks())) if _chunk_path(out_dir, i).exists()]


def _difference(old: dict, campaign: Campaign) -> str:
    """What differs between a folder's manifest and this campaign, for the refusal."""
    if old.get("format") != MANIFEST_FORMAT:
        return f"written by another version of ism-robot (manifest format {old.get('format', 1)})"
    new = campaign.manifest()
    for key in ("chunk_runs", "runs"):
        if old.get(key) != new[key]:
            return f"{key} was {old.get(key)}, is now {new[key]}"
    return "the runs' strategies, values or scenarios differ"


def check_chunk(campaign: Campaign, out_dir: Path, index: int) -> None:
    """Check that a finished chunk file is readable, is this campaign's and holds exactly its
    chunk's runs.

    Raises
    ------
    InputError
        Naming the chunk file and what is wrong with it (damaged, of another campaign, other runs).
    """
    import pyarrow.parquet as pq

    path = _chunk_path(out_dir, index)
    try:
        schema = pq.read_schema(path)
        columns = ["run_id", "strategy"] + ([FINGERPRINT_COLUMN] if FINGERPRINT_COLUMN in schema.names else [])
        table = pq.read_table(path, columns=columns).to_pydict()
    except Exception as exc:  # pyarrow raises ArrowInvalid, OSError or KeyError for a bad file
        raise InputError(f"chunk file {path} is damaged ({type(exc).__name__}: {exc}); "
                         "delete it and rerun to compute it again") from exc
    stamps = sorted(set(table.get(FINGERPRINT_COLUMN, [None])), key=str)
    if stamps != [campaign.fingerprint]:
        named = ", ".join(str(s) for s in stamps) if stamps != [None] else "none"
        raise InputError(f"chunk file {path} belongs to another campaign (fingerprint {named}, this campaign's "
                         f"{campaign.fingerprint}); delete it and rerun to compute it again")
    expected = campaign.chunks()[index]
    if (table["run_id"] != [r.run_id for r in expected] or table["strategy"] != [r.strategy for r in expected]):
        raise InputError(f"chunk file {path} does not hold runs {expected[0].run_id}..{expected[-1].run_id} "
                         "of this campaign; delete it and rerun to compute it again")


def prepare_output(campaign: Campaign, out_dir: Path) -> list[int]:
    """Create the output folder (or check it belongs to this campaign); the chunks still to do.

    A folder whose manifest differs but that holds no finished chunk (a campaign that failed
    before its first chunk) is taken over: there is nothing in it to protect.

    Raises
    ------
    InputError
        If ``out_dir`` is a file, its ``campaign.json`` is damaged, it holds finished chunks of
        another campaign (naming what differs), or a finished chunk is damaged or foreign.
    """
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"output folder {out_dir} is a file, not a folder")
    manifest = out_dir / "campaign.json"
    if not manifest.exists():
        orphans = _orphans(out_dir)
        if orphans:
            raise InputError(f"{out_dir} holds {orphans} but no campaign.json, so nothing says which campaign "
                             "they belong to; use another output folder")
    else:
        old = _read_manifest(manifest)
        done = _finished(campaign, out_dir)
        if old["fingerprint"] != campaign.fingerprint:
            if done or (out_dir / "results.parquet").exists():
                raise InputError(f"{out_dir} holds results of a different campaign ('{old.get('name')}': "
                                 f"{_difference(old, campaign)}); use another output folder")
        else:
            for i in done:
                check_chunk(campaign, out_dir, i)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "chunks").mkdir(exist_ok=True)
    if not manifest.exists() or _read_manifest(manifest)["fingerprint"] != campaign.fingerprint:
        with atomic_open(manifest, "w") as handle:
            json.dump(campaign.manifest(), handle, indent=2, default=str)
    done = set(_finished(campaign, out_dir))
    return [i for i in range(len(campaign.chunks())) if i not in done]


def assemble(campaign: Campaign, out_dir: Path) -> Path:
    """Concatenate the chunks into ``results.parquet`` (sorted by run) and draw the summary.

    Raises
    ------
    InputError
        If a chunk is damaged or the table is not exactly one row per run of the campaign.
    """
    import pandas as pd

    frames = []
    for i in range(len(campaign.chunks())):
        check_chunk(campaign, out_dir, i)
        frames.append(pd.read_parquet(_chunk_path(out_dir, i)))
    table = pd.concat(frames, ignore_index=True).sort_values("run_id", ignore_index=True)
    if list(table["run_id"]) != list(range(len(campaign.runs))):  # guards the resume logic itself
        raise InputError(f"the chunks of {out_dir} do not make one row per run of the campaign")
    path = out_dir / "results.parquet"
    with atomic_open(path, "wb") as handle:
        table.to_parquet(handle, index=False)
    summary_figure(table, campaign, out_dir / "summary.png")
    if campaign.source.get("objective") == "table_ii":
        ranking = rank_against_table_ii(table, campaign)
        with atomic_open(out_dir / "ranking.csv", "w") as handle:
            ranking.to_csv(handle, index=False)
    for stale in (out_dir / "chunks").glob(".chunk-*.tmp"):  # left by a killed process or worker
        stale.unlink(missing_ok=True)
    return path


def diverged_runs(table) -> list[str]:
    """One line per run of the campaign's ``table`` that diverged: its id, strategy, values and when."""
    if "diverged" not in table.columns:
        return []
    lines = []
    for _, row in table[table["diverged"].fillna(False).astype(bool)].iterrows():
        at = f"at t = {row['diverged_at_s']:.6g} s" if np.isfinite(row["diverged_at_s"]) else "(time not known)"
        lines.append(f"run {row['run_id']} ({row['strategy']}) {at}: {row['diverged_because']}")
    return lines


def rank_against_table_ii(table, campaign: Campaign):
    """One row per swept point (Sw, Dec and Cen together): the distance to the paper's Table II
    (:func:`ism_robot.fit.distance`), the entries within 2x and 3x, and whether every run of the
    point is admissible (:func:`ism_robot.checks.inadmissible`); sorted admissible first, then
    by distance."""
    import pandas as pd

    from . import fit
    from .comparison import labels

    names = list(campaign.parameter_names)
    by_label = labels(["sw", "dec", "cen"])
    rows = []
    groups = table.groupby(names, sort=False, dropna=False) if names else [((), table)]
    for key, members in groups:
        key = key if isinstance(key, tuple) else (key,)
        joints, reasons = {}, []
        # Table II read as the point's scenario says ([table_ii]: which metric each column is).
        keys = fit.metric_keys(campaign.runs[int(members["run_id"].iloc[0])].scenario.table_ii)
        for _, run in members.iterrows():
            if run["strategy"] not in by_label:
                continue
            n = sum(1 for c in run.index if c.startswith("e_rms_j"))
            joints[by_label[run["strategy"]]] = [
                JointMetrics(**{c: (None if pd.isna(run.get(f"{c}_j{j}")) else float(run[f"{c}_j{j}"]))
                                for c in JOINT_METRICS})
                for j in range(1, n + 1)]
            if not run["admissible"]:
                reasons.append(f"{by_label[run['strategy']]}: {run['inadmissible_because']}")
        entries = fit.entries(joints, keys)
        counts = fit.counts(entries)
        rows.append({**dict(zip(names, key)), "distance": fit.distance(entries), "within_2x": counts["within_2x"],
                     "within_3x": counts["within_3x"], "admissible": not reasons,
                     "inadmissible_because": "; ".join(reasons)})
    ranking = pd.DataFrame(rows)
    return ranking.sort_values(["admissible", "distance"], ascending=[False, True], ignore_index=True)


def _parameter_label(key: str) -> str:
    """A swept parameter's axis label with its unit, where the key tells it."""
    leaf = key.rsplit(".", 1)[-1]
    if leaf == "seed":
        return "seed"
    units = {"q_std": "rad", "dq_std": "rad/s", "kp": "1/s²", "kd": "1/s", "K": "rad/s²", "t_max": "rad/s²",
             "a_min": "rad/s²", "K_scale": "–", "speed_factor": "–", "friction_scale": "–", "mass_scale": "–"}
    unit = units.get(leaf)
    if unit is None and leaf.endswith("_s"):
        unit = "s"
    elif unit is None and leaf.endswith("_kg"):
        unit = "kg"
    return f"{key} [{unit}]" if unit else key


def _worst(table, columns: list[str]):
    """Per run, the largest of the columns (NaN where every one is missing: a mode not used, a
    metric the horizon cannot have), None coerced to NaN."""
    import pandas as pd

    if not columns:
        return pd.Series(np.nan, index=table.index)
    return pd.concat([pd.to_numeric(table[c], errors="coerce") for c in columns], axis=1).max(axis=1, skipna=True)


def _joint_columns(table, prefix: str) -> list[str]:
    pattern = re.compile(rf"{re.escape(prefix)}_j\d+$")
    return [c for c in table.columns if pattern.match(c)]


SUMMARY_METRICS = ("e_rms", "tau_rms", "sigma_band", "estimator", "switches", "mode1_share")
"""The rows :func:`summary_metrics` can give, in their order; every one by default."""


def summary_metrics(table, metrics=SUMMARY_METRICS) -> dict:
    """The rows of the summary figure, one value per run each, and which runs failed.

    Parameters
    ----------
    table
        The campaign's table (``results.parquet``).
    metrics
        The rows wanted, among :data:`SUMMARY_METRICS`, in the order given.

    Returns
    -------
    dict
        ``rows``: list of ``(name, axis label, values, scale, reference line or None)``, with
        e_RMS and tau_RMS (after 10 ms, or over the run when no run has a sample after 10 ms) of
        the worst joint, max |Sigma| over the sliding band of the worst joint and mode, the
        estimator error of the worst mode in %, the number of switches and the Mode-1 share in %;
        ``failed``: per run, not admissible (the table's ``admissible``, from
        :func:`ism_robot.checks.inadmissible`: not judged, sliding lost, the rule toggled, an
        estimator off) or diverged.

    Raises
    ------
    InputError
        For a metric not in :data:`SUMMARY_METRICS`, or none.
    """
    from .checks import ESTIMATOR_LIMIT

    unknown = [m for m in metrics if m not in SUMMARY_METRICS]
    if unknown or not metrics:
        raise InputError(f"summary metrics must be among {', '.join(SUMMARY_METRICS)}; got {list(metrics)}")
    tau = _worst(table, _joint_columns(table, "tau_rms_after_10ms"))
    tau_label = "τ_RMS after 10 ms,\nworst joint [N m]"
    if tau.isna().all():  # runs of 10 ms or less have no sample after 10 ms
        tau = _worst(table, _joint_columns(table, "tau_rms"))
        tau_label = "τ_RMS over the run,\nworst joint [N m]"
    band = _worst(table, _joint_columns(table, "sigma_band_ratio_mode1") + _joint_columns(table, "sigma_band_ratio_mode2"))
    estimator = 100 * _worst(table, [c for c in ("estimator_rel_error_mode1", "estimator_rel_error_mode2")
                                     if c in table.columns])
    rows = {
        "e_rms": ("e_rms", "e_RMS, worst joint [rad]", _worst(table, _joint_columns(table, "e_rms")), "log", None),
        "tau_rms": ("tau_rms", tau_label, tau, "linear", None),
        "sigma_band": ("sigma_band", "max |Σ| / sliding band\nafter reaching, worst [–]", band, "log",
                       (1.0, "sliding band")),
        "estimator": ("estimator", "estimator error vs F[h],\nworst mode [%]", estimator, "linear",
                      (100 * ESTIMATOR_LIMIT, f"estimator limit {100 * ESTIMATOR_LIMIT:.0f} %")),
        "switches": ("switches", "switches [–]", _worst(table, ["n_switches"] if "n_switches" in table else []),
                     "linear", None),
        "mode1_share": ("mode1_share", "Mode 1 share [%]",
                        100 * _worst(table, ["mode1_share"] if "mode1_share" in table else []), "linear", None),
    }
    if "admissible" not in table.columns:
        raise InputError("the campaign table has no 'admissible' column, the runs' verdicts: sweep it again")
    return {"rows": [rows[m] for m in metrics], "failed": ~table["admissible"].fillna(False).astype(bool).to_numpy()}


def build_summary_figure(table, campaign: Campaign, metrics=SUMMARY_METRICS, *, style=None):
    """The campaign at a glance (:func:`ism_robot.viz.figures.campaign_summary`): a column per
    swept parameter, a row per metric of ``metrics`` (:func:`summary_metrics`).

    Passes and fails apart: a strategy's line is the mean of its runs that passed; a failed run
    (not admissible, or diverged) is a red x, in every column. Non-numeric parameter values are
    placed in order as categories. Returns the :class:`matplotlib.figure.Figure` (not drawn to a file).
    """
    from .comparison import label
    from .viz.figures import campaign_summary

    keys = list(campaign.parameter_names) or ["run_id"]
    parameters = {_parameter_label(key): table[key].tolist() for key in keys}
    strategies = [label(name) for name in table["strategy"]]
    return campaign_summary(summary_metrics(table, metrics), parameters, strategies, style=style,
                            title=f"campaign '{campaign.name}': {len(table)} runs; a dot per run, a line per strategy "
                                  "(mean over the other parameters of the runs that passed)")


def summary_figure(table, campaign: Campaign, path: Path) -> Path:
    """Write :func:`build_summary_figure` as a PNG at ``path``."""
    fig = build_summary_figure(table, campaign)
    with atomic_open(path, "wb") as handle:
        fig.savefig(handle, format="png", dpi=100)
    return path


def _probe_tcp(address: str, host: str, port: int, timeout: float) -> None:
    """Refuse quickly what is not a Dask scheduler at ``host:port``.

    A Dask scheduler speaks first: on accept it sends its handshake, an 8-byte little-endian
    length, that many bytes of frame lengths and small frames, then the buffers those declare.
    Reading the whole handshake ourselves, within ``timeout`` in all, avoids a Client that waits
    forever on a server that stops mid-handshake, or allocates whatever a foreign server's bytes
    spell (a Client reads the declared buffers into memory it allocates first).
    """
    import socket
    import struct
    import time

    from distributed.protocol.utils import unpack_frames

    deadline = time.monotonic() + timeout

    def read(sock, count: int) -> bytes:
        data = b""
        while len(data) < count:
            left = deadline - time.monotonic()
            if left <= 0:
                raise socket.timeout
            sock.settimeout(left)
            part = sock.recv(min(count - len(data), 1 << 16))
            if not part:
                break
            data += part
        return data

    limit = 2**20  # a handshake is a few hundred bytes
    try:
        with socket.create_connection((host, port), timeout=timeout) as sock:
            head = read(sock, 8)
            if len(head) < 8 or not 0 < struct.unpack("<Q", head)[0] < limit:
                raise InputError(f"what answers at {address} is not a Dask scheduler")
            body = read(sock, struct.unpack("<Q", head)[0])
            try:
                _, buffers = unpack_frames(body, partial=True)
            except Exception as exc:  # whatever a foreign server's bytes make of the frame lengths
                raise InputError(f"what answers at {address} is not a Dask scheduler") from exc
            if len(body) < struct.unpack("<Q", head)[0] or not 0 <= sum(buffers) < limit:
                raise InputError(f"what answers at {address} is not a Dask scheduler")
            if len(read(sock, sum(buffers))) < sum(buffers):
                raise InputError(f"what answers at {address} is not a Dask scheduler (its handshake ended early)")
    except socket.timeout as exc:
        raise InputError(f"no Dask scheduler answers at {address} (no whole handshake within {timeout:g} s)") from exc
    except OSError as exc:
        raise InputError(f"no Dask scheduler answers at {address} ({exc})") from exc


def connect(address: str, *, timeout: float = SCHEDULER_TIMEOUT_S):
    """A ``distributed.Client`` of the scheduler at ``address``, with at least one worker.

    Raises
    ------
    InputError
        If the address is not a scheduler address, no scheduler answers there within
        ``timeout`` seconds, or the scheduler has no worker within :data:`WORKER_WAIT_S`.
    """
    from distributed import Client
    from distributed.comm.addressing import parse_address, parse_host_port

    try:
        scheme, location = parse_address(address, strict=True)
        host, port = parse_host_port(location)
        if not 0 < port < 65536:
            raise ValueError(f"port {port} out of range")
    except (ValueError, TypeError) as exc:
        raise InputError(f"--scheduler {address!r} is not a Dask scheduler address like tcp://HOST:8786 "
                         f"({exc})") from exc
    if scheme != "tcp":  # tls:// needs certificates we take no options for; ws:// and others are not probed
        raise InputError(f"--scheduler {address!r}: only tcp:// scheduler addresses are supported, not {scheme}://")
    _probe_tcp(address, host, port, timeout)
    made: dict = {}

    def make_client():
        try:
            made["client"] = Client(address, timeout=f"{timeout}s", set_as_default=False)
        except Exception as exc:  # whatever the handshake hits (OSError, TimeoutError, a bad frame)
            made["error"] = exc

    # The probe read one handshake; a server may still stop in the Client's: bound that too.
    maker = threading.Thread(target=make_client, daemon=True, name="ism-robot-connect")
    maker.start()
    maker.join(2 * timeout)
    if maker.is_alive():
        raise InputError(f"the Dask scheduler at {address} did not finish connecting within {2 * timeout:g} s")
    if "error" in made:
        exc = made["error"]
        raise InputError(f"cannot connect to the Dask scheduler at {address} ({type(exc).__name__}: {exc})") from exc
    client = made["client"]
    try:
        client.wait_for_workers(1, timeout=WORKER_WAIT_S)
    except TimeoutError as exc:
        client.close()
        raise InputError(f"the Dask scheduler at {address} has no worker (waited {WORKER_WAIT_S:g} s)") from exc
    return client


def _check_workers(client, address: str, out_dir: Path, imports: Sequence[str] = (),
                   strategies: Sequence[str] = ()) -> None:
    """Every worker imports ism_robot and ``imports``, knows ``strategies`` and sees the output
    folder, or a named error."""
    try:
        seen = client.run(worker_check, str(out_dir), list(imports), list(strategies))
    except InputError as exc:  # raised by worker_check on a worker, re-raised here
        raise InputError(f"a worker of {address} cannot run the campaign's strategies: {exc}") from exc
    except Exception as exc:  # the worker's error, re-raised by client.run as a plain Exception
        raise InputError(f"a worker of {address} cannot run ism_robot ({exc}); every worker needs "
                         "ism_robot (this version) importable") from exc
    blind = sorted(w for w, ok in seen.items() if not ok)
    if blind:
        raise InputError(f"worker(s) {', '.join(blind)} of {address} do not see the output folder {out_dir}: "
                         "it must be on a path that every worker shares")


def _run_on_cluster(client, address: str, chunks: list[list[Run]], pending: list[int], out_dir: Path,
                    fingerprint: str, threads, on_done, imports: Sequence[str] = ()) -> None:
    """Submit the pending chunks and wait for them; a lost worker's chunk is rerun by Dask."""
    import contextlib
    import time

    from distributed import KilledWorker, wait

    futures = {client.submit(compute_chunk, chunks[i], str(out_dir), i, fingerprint, threads, list(imports),
                             pure=False): i
               for i in pending}
    left = set(futures)
    alone_since = None
    while left:
        with client.as_current(), contextlib.suppress(TimeoutError):  # wait() finds our client there
            wait(list(left), timeout=2, return_when="FIRST_COMPLETED")  # raises when nothing finished
        done = {future for future in left if future.done()}
        left -= done
        for future in done:
            try:
                future.result()  # re-raises a worker's error here
            except KilledWorker as exc:
                raise InputError(f"chunk {futures[future]} killed every worker that ran it on {address} "
                                 f"({exc}); is a worker running out of memory?") from exc
            on_done(futures[future])
        if left and not client.scheduler_info(n_workers=-1)["workers"]:
            alone_since = alone_since or time.monotonic()
            if time.monotonic() - alone_since > NO_WORKERS_GRACE_S:
                raise InputError(f"the Dask scheduler at {address} has had no worker for "
                                 f"{NO_WORKERS_GRACE_S:g} s; {len(left)} chunk(s) not done (rerun to resume)")
        else:
            alone_since = None


class FolderLock:
    """An exclusive lock on an output folder for one sweep (``fcntl.flock`` of its :data:`LOCK_NAME`).

    Taking it creates the folder (and its parents) if needed. The lock file names the process
    holding it, for the refusal, and is removed when the lock is released; a process that
    locked a file someone removed meanwhile takes the new one instead.

    Raises
    ------
    InputError
        If another process holds the lock (another sweep is writing the folder), naming the
        folder and that process; or if the folder cannot be created or locked.
    """

    def __init__(self, folder: Path):
        import fcntl
        import os

        self.path = folder / LOCK_NAME
        self._fd = None
        try:
            folder.mkdir(parents=True, exist_ok=True)
            for _ in range(10):  # a lock file removed between our open and our flock: open it again
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o600)
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    holder = os.read(fd, 64).decode(errors="replace").strip() or "unknown"
                    os.close(fd)
                    raise InputError(f"output folder {folder} is being written by another sweep (process {holder}); "
                                     "wait for it to finish or use another output folder") from None
                if os.path.exists(self.path) and os.fstat(fd).st_ino == os.stat(self.path).st_ino:
                    break
                os.close(fd)
            else:
                raise InputError(f"cannot lock output folder {folder}: its lock file keeps being replaced")
            os.ftruncate(fd, 0)
            os.write(fd, str(os.getpid()).encode())
            self._fd = fd
        except OSError as exc:
            raise InputError(f"cannot lock output folder {folder}: {exc.strerror or exc}") from exc

    def release(self) -> None:
        """Remove the lock file and release the lock (once; later calls do nothing)."""
        import contextlib
        import os

        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            os.unlink(self.path)  # while still held: a waiting sweep then finds the file replaced
        os.close(self._fd)
        self._fd = None


def _undo(out_dir: Path, made: list[Path]) -> None:
    """Remove what a failed campaign created, if it finished no chunk (nothing to resume)."""
    chunks = out_dir / "chunks"
    if chunks.is_dir() and any(chunks.glob("chunk-*.parquet")):
        return
    for stale in chunks.glob(".chunk-*.tmp") if chunks.is_dir() else []:
        stale.unlink(missing_ok=True)
    for path in reversed(made):
        try:
            path.rmdir() if path.is_dir() else path.unlink()
        except OSError:  # not empty, or gone: leave what is not ours
            pass


def sweep(campaign_file: str | Path, out_dir: str | Path, *, scheduler: str | None = None,
          threads: int | None = None, progress: bool = True, echo=print, imports: Sequence[str] = ()) -> Path:
    """Run a campaign (resuming in ``out_dir`` if it was started) and return the table's path.

    Parameters
    ----------
    campaign_file
        The campaign TOML.
    out_dir
        Output folder: ``campaign.json``, ``chunks/``, ``results.parquet``, ``summary.png``.
    scheduler
        ``tcp://HOST:PORT`` of a Dask scheduler: the chunks run on its workers.
    threads
        Threads of the batched engine per chunk.
    imports
        Modules registering strategies, besides the file's ``imports`` (``--import``); imported
        here before the file is read, and on every worker.

    Raises
    ------
    InputError
        For a bad campaign, output folder, thread count or scheduler, all checked before the
        folder is touched; and for a cluster that cannot run the chunks. If no chunk finished,
        whatever the call created is removed again.
    """
    from tqdm import tqdm

    from .engine.batched import check_threads

    check_threads(threads, "threads (--threads)")
    campaign_file = Path(campaign_file).resolve()
    imports = import_strategy_modules(imports)  # (absolute paths: the workers run elsewhere)
    campaign = load(campaign_file)  # every run validated and built before any work
    imports = list(dict.fromkeys([*imports, *campaign.imports]))
    out_dir = Path(out_dir).resolve()
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"output folder {out_dir} is a file, not a folder")
    above = next(p for p in out_dir.parents if p.exists())  # the folders below it are made
    if not above.is_dir():
        raise InputError(f"output folder {out_dir} cannot be made: {above} is a file, not a folder")
    client = connect(scheduler) if scheduler else None
    made = [p for p in (*reversed(out_dir.parents), out_dir, out_dir / "chunks", out_dir / "campaign.json")
            if not p.exists()]
    try:
        lock = FolderLock(out_dir)  # refused: nothing of ours to undo, the folder is the other sweep's
    except BaseException:
        if client is not None:
            client.close()
        raise
    try:
        pending = prepare_output(campaign, out_dir)
        if client is not None:
            _check_workers(client, scheduler, out_dir, imports, campaign.strategies)
        chunks = campaign.chunks()
        echo(f"campaign '{campaign.name}': {len(campaign.runs)} runs in {len(chunks)} chunks; "
             f"{len(chunks) - len(pending)} finished chunk(s) skipped, {len(pending)} to run"
             + (f" on {scheduler}" if scheduler else " locally"))
        with tqdm(total=sum(len(chunks[i]) for i in pending), unit="run", desc=campaign.name,
                  disable=None if progress else True) as bar:
            if client is not None:
                _run_on_cluster(client, scheduler, chunks, pending, out_dir, campaign.fingerprint, threads,
                                lambda i: bar.update(len(chunks[i])), imports)
            else:
                for i in pending:
                    compute_chunk(chunks[i], str(out_dir), i, campaign.fingerprint, threads)
                    bar.update(len(chunks[i]))
        return assemble(campaign, out_dir)
    except BaseException:
        lock.release()
        _undo(out_dir, made)
        raise
    finally:
        lock.release()
        if client is not None:
            client.close()
