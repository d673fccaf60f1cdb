"""``python -m benchmarks.aba``: time per call of the generated ``aba`` and ``rnea``
(:mod:`ism_robot.kernels.dynamics`) against Pinocchio's ``aba``, and the time to generate and
compile them with an empty cache.

Measured, never asserted: every figure is a median over repetitions, each repetition timing
``--calls`` calls at distinct random states. Ours run in a compiled loop, called through their
addresses (the way the drivers call them); ``pin.aba`` once per Python call (the way the
reference engine calls it), and, to separate Pinocchio's own work from the call overhead, over
the same states in one ``abaInParallel`` call on one thread.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from unittest import mock

import numba
import numpy as np
import pinocchio as pin

from ism_robot import load_robot
from ism_robot.kernels.dynamics import call_dynamics, for_model

ROBOTS = ("smart3s2", "ur5", "panda")


@numba.njit
def _loop(function, P, qs, vs, xs, out):
    checksum = 0.0  # uses every result, so the calls cannot be optimized away
    for k in range(qs.shape[0]):
        call_dynamics(function, P, qs[k], vs[k], xs[k], out)
        checksum += out[0]
    return checksum


def _ns_per_call(runs: dict, calls: int, repetitions: int) -> dict:
    """Median, min and max ns per call of each of ``runs``, taken in turn within every
    repetition so that a burst of load from elsewhere falls on all of them alike."""
    times: dict = {name: [] for name in runs}
    for _ in range(repetitions):
        for name, run in runs.items():
            start = time.perf_counter()
            run()
            times[name].append((time.perf_counter() - start) / calls * 1e9)
    return {name: {"median": statistics.median(t), "min": min(t), "max": max(t)} for name, t in times.items()}


def measure(name: str, calls: int, repetitions: int) -> dict:
    """ns per call of each implementation for robot ``name``, and the seconds to generate and
    compile its dynamics into an empty cache folder (this process's first use of the robot)."""
    model = load_robot(name).model
    with tempfile.TemporaryDirectory() as empty, mock.patch.dict(os.environ, ISM_ROBOT_CACHE_DIR=empty):
        start = time.perf_counter()
        aba, rnea, P = for_model(model).arguments()
        cold = time.perf_counter() - start
    data = model.createData()
    n = model.nv
    rng = np.random.default_rng(0)
    qs, vs, taus = rng.uniform(-np.pi, np.pi, (calls, n)), rng.uniform(-5, 5, (calls, n)), rng.uniform(-50, 50, (calls, n))
    out = np.empty(n)
    pool = pin.ModelPool(model, 1)
    q_cols, v_cols, tau_cols = (np.asfortranarray(x.T) for x in (qs, vs, taus))
    ddq_cols = np.zeros_like(q_cols, order="F")

    def pinocchio_python():
        for q, v, tau in zip(qs, vs, taus):
            pin.aba(model, data, q, v, tau)

    def pinocchio_batch():
        pin.abaInParallel(1, pool, q_cols, v_cols, tau_cols, ddq_cols)

    runs = {"aba": lambda: _loop(aba, P, qs, vs, taus, out), "rnea": lambda: _loop(rnea, P, qs, vs, taus, out),
            "pin.aba": pinocchio_python, "pin.abaInParallel(1)": pinocchio_batch}
    for label in ("aba", "rnea", "pin.abaInParallel(1)"):  # compile and warm outside the clock
        runs[label]()
    return {"n": n, "calls": calls, "repetitions": repetitions, "generate_and_compile_s": cold,
            **_ns_per_call(runs, calls, repetitions)}


def format_table(rows: dict) -> str:
    columns = ("aba", "rnea", "pin.aba", "pin.abaInParallel(1)")
    first = next(iter(rows.values()))
    lines = [(f"Forward dynamics, ns per call: median over {first['repetitions']} x {first['calls']} calls, "
              "[min], (median / aba's median)"),
             f"{'robot':10}{'n':>3}" + "".join(f"{c:>25}" for c in columns) + f"{'generate+compile':>18}"]
    for name, row in rows.items():
        base = row["aba"]["median"]
        cells = "".join(f"{row[c]['median']:>9.0f} [{row[c]['min']:>5.0f}] ({row[c]['median'] / base:4.1f}x)"
                        for c in columns)
        lines.append(f"{name:10}{row['n']:>3}{cells}{row['generate_and_compile_s']:>16.1f} s")
    lines += ["", "aba, rnea: ours (generated), a compiled loop calling them through their addresses.",
              "pin.aba: one Python call each.",
              "pin.abaInParallel(1): Pinocchio's aba over all the states in one call, one thread.",
              "generate+compile: ours, both functions, into an empty cache folder (later runs load them)."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.aba", description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=100_000, help="calls per repetition")
    parser.add_argument("--repetitions", type=int, default=5)
    parser.add_argument("--robots", default=",".join(ROBOTS), help="comma-separated robot names")
    args = parser.parse_args(argv)
    rows = {name: measure(name, args.calls, args.repetitions) for name in args.robots.split(",") if name.strip()}
    print(format_table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
