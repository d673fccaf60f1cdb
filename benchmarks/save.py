"""``python -m benchmarks.save``: what saving and loading one full-log result costs, by container.

One real result (the switched strategy on the paper's scenario, fast engine, full log) is
written and read back in each candidate container; the table gives the file size and the median
save and load times over repetitions. Every save goes through :func:`ism_robot._io.atomic_open`
(temporary file, fsync, rename), as :meth:`ism_robot.Result.save` does, so the figures are what a
user waits for. Loads read a file just written, so from the page cache: the container's cost,
not the disk's.

Candidates:

- npz with each member deflated by ``np.savez_compressed`` (zlib level 6): what
  :meth:`~ism_robot.Result.save` wrote before it stored the members.
- npz with the members stored: :meth:`~ism_robot.Result.save`, the default.
- npz deflated at zlib level 1 (the fastest level; numpy offers no other codec):
  ``Result.save(path, compress=True)``.
- Arrow IPC files, uncompressed and with LZ4 or Zstandard buffers (pyarrow is an optional
  dependency, in the ``campaigns`` extra; skipped without it). Per-joint series are
  fixed-size-list columns, the metadata is the schema's.

For the npz rows, "load" is :meth:`~ism_robot.Result.load` with all its checks (headers, sizes,
finiteness), and "raw load" a plain ``np.load(allow_pickle=False)`` of every member; for the
Arrow rows, which :meth:`~ism_robot.Result.load` does not read, only the raw load (the table,
then a NumPy view of each column) is measured.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ism_robot import Result, Scenario, build, simulate
from ism_robot._io import atomic_open


def _save_savez_compressed(result: Result, path: Path) -> None:
    """The earlier ``Result.save``, atomic like it."""
    with atomic_open(path, "wb") as handle:
        np.savez_compressed(handle, __metadata__=np.array(json.dumps(result.metadata())), **result.series)


def _load_npz_raw(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as archive:
        return {name: archive[name] for name in archive.files}


def _arrow_writer(codec: str | None):
    def write(result: Result, path: Path) -> None:
        import pyarrow as pa

        columns = {}
        for name, value in result.series.items():
            flat = pa.array(np.ascontiguousarray(value).ravel())
            columns[name] = flat if value.ndim == 1 else pa.FixedSizeListArray.from_arrays(flat, value.shape[1])
        table = pa.table(columns).replace_schema_metadata({"ism_robot": json.dumps(result.metadata())})
        options = pa.ipc.IpcWriteOptions(compression=codec)
        with atomic_open(path, "wb") as handle, pa.ipc.new_file(handle, table.schema, options=options) as writer:
            writer.write_table(table)

    return write


def _load_arrow(path: Path) -> dict:
    import pyarrow as pa

    with pa.OSFile(str(path), "rb") as source:  # read into memory, not memory-mapped: like np.load
        table = pa.ipc.open_file(source).read_all()
    out = {"__metadata__": json.loads(table.schema.metadata[b"ism_robot"])}
    for name in table.column_names:
        column = table.column(name).combine_chunks()
        if isinstance(column.type, pa.FixedSizeListType):
            out[name] = column.flatten().to_numpy().reshape(len(column), column.type.list_size)
        else:
            out[name] = column.to_numpy()
    return out


def candidates() -> list[dict]:
    """The containers measured: name, suffix, save, loads; Arrow only where pyarrow is installed."""
    rows = [
        {"name": "npz deflate-6 (savez_compressed)", "suffix": ".npz", "save": _save_savez_compressed,
         "load": Result.load, "raw_load": _load_npz_raw},
        {"name": "npz stored (save, default)", "suffix": ".npz", "save": lambda r, p: r.save(p),
         "load": Result.load, "raw_load": _load_npz_raw},
        {"name": "npz deflate-1 (save compress)", "suffix": ".npz", "save": lambda r, p: r.save(p, compress=True),
         "load": Result.load, "raw_load": _load_npz_raw},
    ]
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        print("pyarrow is not installed (ism_robot[campaigns]): no Arrow IPC rows", file=sys.stderr)
        return rows
    for codec in (None, "lz4", "zstd"):
        rows.append({"name": f"Arrow IPC {codec or 'uncompressed'}", "suffix": ".arrow", "save": _arrow_writer(codec),
                     "load": None, "raw_load": _load_arrow})
    return rows


def _median_time(repetitions: int, fn, *args) -> float:
    times = []
    for _ in range(repetitions):
        start = time.perf_counter()
        fn(*args)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def measure(result: Result, folder: Path, repetitions: int) -> list[dict]:
    """Size, median save time and median load times of ``result`` in each candidate container."""
    out = []
    for row in candidates():
        path = folder / f"run{row['suffix']}"
        row["save"](result, path)  # warm: imports, first-touch of the file system
        save_s = _median_time(repetitions, row["save"], result, path)
        back = row["raw_load"](path)
        for name, value in result.series.items():  # a container that changes a number is no candidate
            np.testing.assert_array_equal(back[name], value, err_msg=f"{row['name']}: {name}")
        out.append({
            "container": row["name"],
            "size_mb": path.stat().st_size / 1e6,
            "save_s": save_s,
            "load_s": _median_time(repetitions, row["load"], path) if row["load"] else None,
            "raw_load_s": _median_time(repetitions, row["raw_load"], path),
        })
        path.unlink()
    return out


def format_table(rows: list[dict], result: Result, horizon: float, repetitions: int) -> str:
    in_memory = sum(v.nbytes for v in result.series.values()) / 1e6
    lines = [(f"One full-log result: switched strategy, paper scenario, {horizon:g} s = {result.n_samples} samples, "
              f"{in_memory:.1f} MB in memory (median of {repetitions} repetitions)"),
             f"{'container':34}{'size MB':>9}{'ratio':>7}{'save s':>8}{'load s':>8}{'raw load s':>12}"]
    for r in rows:
        load = f"{r['load_s']:8.3f}" if r["load_s"] is not None else f"{'-':>8}"
        lines.append(f"{r['container']:34}{r['size_mb']:9.1f}{r['size_mb'] / in_memory:7.3f}{r['save_s']:8.3f}"
                     f"{load}{r['raw_load_s']:12.3f}")
    lines += [("load: Result.load with all its checks (npz only); raw load: the container alone, no checks; "
               "saves atomic (temporary file, fsync, rename)")]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.save", description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=float, default=10.0, help="horizon of the run, s (paper: 10)")
    parser.add_argument("--repetitions", type=int, default=3, help="repetitions of each save and load")
    parser.add_argument("--dir", metavar="FOLDER", help="where to write the files (default: a temporary folder)")
    parser.add_argument("--json", metavar="PATH", help="also write the numbers as JSON")
    args = parser.parse_args(argv)
    for folder in filter(None, (args.dir, args.json and str(Path(args.json).parent))):
        if not Path(folder).is_dir():
            print(f"benchmarks.save: error: folder does not exist: {folder}", file=sys.stderr)
            return 2
    result = simulate(build(Scenario().replace(horizon_s=args.horizon)), "sw", engine="fast")
    with tempfile.TemporaryDirectory(dir=args.dir) as folder:
        rows = measure(result, Path(folder), args.repetitions)
    print(format_table(rows, result, args.horizon, args.repetitions))
    if args.json:
        with atomic_open(args.json, "w") as handle:
            json.dump({"horizon_s": args.horizon, "samples": result.n_samples, "repetitions": args.repetitions,
                       "cpu_count": os.cpu_count(), "rows": rows}, handle, indent=2)
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
