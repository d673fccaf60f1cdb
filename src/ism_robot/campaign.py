"""Campaigns: many runs over a grid or a random sample of scenario parameters, one table out.

A campaign file (TOML)::

    name = "noise_and_payload"
    strategies = ["sw", "dec", "cen"]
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
With a Dask scheduler address the chunks run as tasks on the cluster's workers (which must see
the output folder).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import config as config_mod
from ._io import atomic_open, read_toml
from .config import Scenario
from .control import strategy_class
from .errors import InputError

DERIVED = {"reference.speed_factor", "mode1.K_scale", "mode2.K_scale"}
TOP_KEYS = {"name", "strategies", "base", "horizon_s", "sampling", "samples", "seed", "chunk_runs", "parameters",
            "objective"}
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

    @property
    def fingerprint(self) -> str:
        """Hash of what defines the results (runs and their scenarios)."""
        text = json.dumps([[r.run_id, r.strategy, config_mod.to_dict(r.scenario)] for r in self.runs], sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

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
                factor = float(value)
            except (TypeError, ValueError) as exc:
                raise InputError(f"campaign parameter 'reference.speed_factor' must be a number, got {value!r}") from exc
            table = config_mod.to_dict(with_speed_factor(config_mod.from_dict(table, base=Scenario()), factor))
        elif key in ("mode1.K_scale", "mode2.K_scale"):
            mode = key.split(".")[0]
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


def parse(table: dict, *, folder: Path | None = None) -> Campaign:
    """Build and validate a campaign from its parsed TOML table.

    Raises
    ------
    InputError
        On an unknown parameter, an empty range, a wrong type, or any run whose scenario is
        invalid, naming the key.
    """
    unknown = sorted(set(table) - TOP_KEYS)
    if unknown:
        raise InputError(f"unknown campaign key(s) {unknown}; known: {sorted(TOP_KEYS)}")
    strategies = table.get("strategies", ["sw", "dec", "cen"])
    if not isinstance(strategies, list) or not strategies:
        raise InputError("campaign key 'strategies' must be a non-empty list of strategy names")
    strategies = [str(s).lower() for s in strategies]
    for name in strategies:
        strategy_class(name)
    base = Scenario()
    if "base" in table:
        path = Path(table["base"])
        base = config_mod.load(path if path.is_absolute() or folder is None else folder / path)
    if "horizon_s" in table:
        base = config_mod.from_dict({"horizon_s": table["horizon_s"]}, base=base)
    parameters = table.get("parameters", {})
    if not isinstance(parameters, dict):
        raise InputError("campaign key 'parameters' must be a table")
    known = _scalar_keys()
    for key in parameters:
        if key not in known and key not in DERIVED:
            raise InputError(f"unknown campaign parameter '{key}'; use a dotted scenario key "
                             f"(ism-robot scenario --dump) or one of {sorted(DERIVED)}")
    sampling = table.get("sampling", "grid")
    names = list(parameters)
    if sampling == "grid":
        axes = [_grid_values(k, parameters[k]) for k in names]
        combos = [dict(zip(names, values)) for values in itertools.product(*axes)] if names else [{}]
    elif sampling == "random":
        count = table.get("samples")
        if not isinstance(count, int) or isinstance(count, bool) or count < 1:
            raise InputError("campaign key 'samples' must be a positive integer for random sampling")
        seed = table.get("seed", 0)
        if not isinstance(seed, int) or isinstance(seed, bool):
            raise InputError("campaign key 'seed' must be an integer")
        rng = np.random.default_rng(seed)
        columns = {k: _random_values(k, parameters[k], rng, count) for k in names}
        combos = [{k: columns[k][i] for k in names} for i in range(count)]
    else:
        raise InputError(f"campaign key 'sampling' must be 'grid' or 'random', got {sampling!r}")
    chunk_runs = table.get("chunk_runs", 32)
    if not isinstance(chunk_runs, int) or isinstance(chunk_runs, bool) or chunk_runs < 1:
        raise InputError("campaign key 'chunk_runs' must be a positive integer")
    runs = []
    for values in combos:
        try:
            scenario = _apply(base, values)
        except InputError as exc:
            raise InputError(f"campaign values {values}: {exc}") from exc
        for strategy in strategies:
            runs.append(Run(len(runs), strategy, values, scenario))
    objective = table.get("objective")
    if objective is not None:
        if objective not in OBJECTIVES:
            raise InputError(f"campaign key 'objective' must be one of {list(OBJECTIVES)}, got {objective!r}")
        if not {"sw", "dec", "cen"} <= set(strategies):
            raise InputError("campaign key 'objective' = 'table_ii' needs the strategies sw, dec and cen")
    return Campaign(str(table.get("name", "campaign")), strategies, names, runs, chunk_runs, source=table)


def load(path: str | Path) -> Campaign:
    """Read and validate a campaign file (see the module docstring)."""
    path = Path(path)
    return parse(read_toml(path, "campaign file"), folder=path.parent)


def _flatten(run: Run, metrics: dict) -> dict:
    from .checks import assess, inadmissible

    row = {"run_id": run.run_id, "strategy": run.strategy, "seed": run.scenario.seed}
    for key, value in run.values.items():
        row[key] = value if not isinstance(value, list) else json.dumps(value)
    for j, joint in enumerate(metrics["joints"], start=1):
        for key, value in joint.items():
            row[f"{key}_j{j}"] = value
    for key in ("n_switches", "mode1_share", "wall_s"):
        row[key] = metrics.get(key)
    for key in ("peak_abs_tau", "max_abs_sigma_int", "tau_total_variation_per_s", "share_over_torque_limit"):
        for j, value in enumerate(metrics[key], start=1):
            row[f"{key}_j{j}"] = value
    for key in ("estimator_rel_error", "estimator_rel_error_raw"):
        for mode, value in metrics[key].items():
            row[f"{key}_{mode}"] = value
    row["estimator_rel_error_reaching"] = metrics["estimator_rel_error_reaching"]
    for key in ("sigma_band_ratio", "sup_abs_filtered_h"):
        for mode, values in metrics[key].items():
            for j, value in enumerate(values or [None] * len(metrics["joints"]), start=1):
                row[f"{key}_{mode}_j{j}"] = value
    assessment = assess(metrics, config_mod.to_dict(run.scenario))
    row["toggles"] = assessment["toggles"]
    reasons = inadmissible(metrics, assessment)
    row["admissible"] = not reasons
    row["inadmissible_because"] = "; ".join(reasons)
    row["switch_times_s"] = json.dumps(metrics["switch_times_s"])
    return row


def run_chunk(runs: list[Run], *, threads: int | None = None) -> list[dict]:
    """Metrics rows of a chunk of runs: batched engine per (strategy, model) group."""
    from .engine.batched import _model_key, run_batch
    from .engine.fast import FastPathUnavailable
    from .metrics import summarize
    from .simulate import build, simulate

    setups = {run.run_id: build(run.scenario) for run in runs}
    groups: dict = {}
    for run in runs:
        groups.setdefault((run.strategy, _model_key(setups[run.run_id])), []).append(run)
    rows = {}
    for (strategy, _), members in groups.items():
        try:
            out = run_batch([setups[r.run_id] for r in members], strategy, threads=threads)
            metrics = out["metrics"]
        except FastPathUnavailable:
            metrics = [summarize(simulate(setups[r.run_id], strategy)) for r in members]
        for run, m in zip(members, metrics):
            rows[run.run_id] = _flatten(run, m)
    return [rows[r.run_id] for r in runs]


def _chunk_path(out_dir: Path, index: int) -> Path:
    return out_dir / "chunks" / f"chunk-{index:05d}.parquet"


def _write_chunk(rows: list[dict], path: Path) -> Path:
    import pandas as pd

    with atomic_open(path, "wb") as handle:
        pd.DataFrame(rows).to_parquet(handle, index=False)
    return path


def compute_chunk(campaign_file: str, out_dir: str, index: int, threads: int | None = None) -> str:
    """Run chunk ``index`` of a campaign file and write it (the task a Dask worker runs)."""
    campaign = load(campaign_file)
    path = _chunk_path(Path(out_dir), index)
    _write_chunk(run_chunk(campaign.chunks()[index], threads=threads), path)
    return str(path)


def prepare_output(campaign: Campaign, out_dir: Path) -> list[int]:
    """Create the output folder (or check it belongs to this campaign); the chunks still to do."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "chunks").mkdir(exist_ok=True)
    manifest = out_dir / "campaign.json"
    info = {"name": campaign.name, "fingerprint": campaign.fingerprint, "runs": len(campaign.runs),
            "chunks": len(campaign.chunks()), "source": campaign.source}
    if manifest.exists():
        old = json.loads(manifest.read_text())
        if old.get("fingerprint") != campaign.fingerprint:
            raise InputError(f"{out_dir} holds results of a different campaign ({old.get('name')}); "
                             "use another output folder")
    else:
        with atomic_open(manifest, "w") as handle:
            json.dump(info, handle, indent=2, default=str)
    return [i for i in range(len(campaign.chunks())) if not _chunk_path(out_dir, i).exists()]


def assemble(campaign: Campaign, out_dir: Path) -> Path:
    """Concatenate the chunks into ``results.parquet`` (sorted by run) and draw the summary."""
    import pandas as pd

    frames = [pd.read_parquet(_chunk_path(out_dir, i)) for i in range(len(campaign.chunks()))]
    table = pd.concat(frames, ignore_index=True).sort_values("run_id", ignore_index=True)
    path = out_dir / "results.parquet"
    with atomic_open(path, "wb") as handle:
        table.to_parquet(handle, index=False)
    summary_figure(table, campaign, out_dir / "summary.png")
    if campaign.source.get("objective") == "table_ii":
        ranking = rank_against_table_ii(table, campaign)
        with atomic_open(out_dir / "ranking.csv", "w") as handle:
            ranking.to_csv(handle, index=False)
    return path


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
        for _, run in members.iterrows():
            if run["strategy"] not in by_label:
                continue
            n = sum(1 for c in run.index if c.startswith("e_rms_j"))
            joints[by_label[run["strategy"]]] = [
                {c: (None if pd.isna(run[f"{c}_j{j}"]) else float(run[f"{c}_j{j}"])) for c in fit.COLUMNS}
                for j in range(1, n + 1)]
            if not run["admissible"]:
                reasons.append(f"{by_label[run['strategy']]}: {run['inadmissible_because']}")
        entries = fit.entries(joints)
        counts = fit.counts(entries)
        rows.append({**dict(zip(names, key)), "distance": fit.distance(entries), "within_2x": counts["within_2x"],
                     "within_3x": counts["within_3x"], "admissible": not reasons,
                     "inadmissible_because": "; ".join(reasons)})
    ranking = pd.DataFrame(rows)
    return ranking.sort_values(["admissible", "distance"], ascending=[False, True], ignore_index=True)


def summary_figure(table, campaign: Campaign, path: Path) -> Path:
    """Tracking error and torque of joint 1 per strategy against the first swept parameter."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4), layout="constrained")
    axes = fig.subplots(1, 2)
    numeric = [k for k in campaign.parameter_names if np.issubdtype(table[k].dtype, np.number)]
    x_key = next((k for k in numeric if k != "seed"), numeric[0] if numeric else "run_id")
    for strategy, rows in table.groupby("strategy"):
        grouped = rows.groupby(x_key)
        for ax, column in zip(axes, ("e_rms_j1", "tau_rms_after_10ms_j1")):
            mean = grouped[column].mean()
            ax.plot(mean.index, mean.values, "o-", label=strategy)
            ax.fill_between(mean.index, grouped[column].min().values, grouped[column].max().values, alpha=0.15)
    axes[0].set(xlabel=x_key, ylabel="e_RMS joint 1 [rad]", yscale="log")
    axes[1].set(xlabel=x_key, ylabel="τ_RMS after 10 ms, joint 1 [N m]")
    axes[0].legend()
    fig.suptitle(f"campaign '{campaign.name}': {len(table)} runs (mean, band = min..max)")
    with atomic_open(path, "wb") as handle:
        fig.savefig(handle, format="png", dpi=100)
    return path


def sweep(campaign_file: str | Path, out_dir: str | Path, *, scheduler: str | None = None,
          threads: int | None = None, progress: bool = True, echo=print) -> Path:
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
        Threads of the batched engine per chunk (local runs).
    """
    from tqdm import tqdm

    campaign_file = Path(campaign_file).resolve()
    campaign = load(campaign_file)  # every run validated before any work
    out_dir = Path(out_dir).resolve()
    pending = prepare_output(campaign, out_dir)
    chunks = campaign.chunks()
    done = len(chunks) - len(pending)
    echo(f"campaign '{campaign.name}': {len(campaign.runs)} runs in {len(chunks)} chunks; "
         f"{done} finished chunk(s) skipped, {len(pending)} to run"
         + (f" on {scheduler}" if scheduler else " locally"))
    bar = tqdm(total=sum(len(chunks[i]) for i in pending), unit="run", desc=campaign.name,
               disable=None if progress else True)
    try:
        if scheduler:
            from distributed import Client, as_completed

            with Client(scheduler, timeout="30s") as client:
                futures = {client.submit(compute_chunk, str(campaign_file), str(out_dir), i, pure=False): i
                           for i in pending}
                for future in as_completed(futures):
                    future.result()  # re-raises a worker's error here
                    bar.update(len(chunks[futures[future]]))
        else:
            for i in pending:
                _write_chunk(run_chunk(chunks[i], threads=threads), _chunk_path(out_dir, i))
                bar.update(len(chunks[i]))
    finally:
        bar.close()
    return assemble(campaign, out_dir)
