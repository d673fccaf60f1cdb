"""``python -m benchmarks.aba``: time per forward-dynamics call of the compiled chain's O(n)
``aba`` against its ``forward_dynamics`` (mass matrix from n RNEA passes + Cholesky) and
Pinocchio's ``aba``.

Measured, never asserted: every figure is a median over repetitions, each repetition timing
``--calls`` calls at distinct random states. Ours run in a compiled loop (the way the engine
calls them); ``pin.aba`` once per Python call (the way the reference engine calls it), and,
to separate Pinocchio's own work from the call overhead, over the same states in one
``abaInParallel`` call on one thread.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numba
import numpy as np
import pinocchio as pin

from ism_robot import load_robot
from ism_robot.kernels.chain import aba, aba_workspace, compile_model, forward_dynamics, workspace

ROBOTS = ("smart3s2", "ur5", "panda")


@numba.njit
def _loop_aba(chain, qs, vs, taus, ddq, WS):
    parent, rotation, translation, axis, mass, com, inertia, armature, gravity = chain
    checksum = 0.0  # uses every result, so the calls cannot be optimized away
    for k in range(qs.shape[0]):
        aba(parent, rotation, translation, axis, mass, com, inertia, armature, gravity, qs[k], vs[k], taus[k], ddq,
            WS)
        checksum += ddq[0]
    return checksum


@numba.njit
def _loop_forward_dynamics(chain, qs, vs, taus, ddq, E, W, M, L, scratch):
    parent, rotation, translation, axis, mass, com, inertia, armature, gravity = chain
    checksum = 0.0
    for k in range(qs.shape[0]):
        forward_dynamics(parent, rotation, translation, axis, mass, com, inertia, armature, gravity, qs[k], vs[k],
                         taus[k], ddq, E, W, M, L, scratch)
        checksum += ddq[0]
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
    """ns per call of each implementation for robot ``name``."""
    model = load_robot(name).model
    data = model.createData()
    chain = compile_model(model).arrays()
    n = model.nv
    rng = np.random.default_rng(0)
    qs, vs, taus = rng.uniform(-np.pi, np.pi, (calls, n)), rng.uniform(-5, 5, (calls, n)), rng.uniform(-50, 50, (calls, n))
    ddq, WS, (E, W, M, L, scratch) = np.empty(n), aba_workspace(n), workspace(n)
    pool = pin.ModelPool(model, 1)
    q_cols, v_cols, tau_cols = (np.asfortranarray(x.T) for x in (qs, vs, taus))
    ddq_cols = np.zeros_like(q_cols, order="F")

    def pinocchio_python():
        for q, v, tau in zip(qs, vs, taus):
            pin.aba(model, data, q, v, tau)

    def run_ours_aba():
        _loop_aba(chain, qs, vs, taus, ddq, WS)

    def run_forward_dynamics():
        _loop_forward_dynamics(chain, qs, vs, taus, ddq, E, W, M, L, scratch)

    def pinocchio_batch():
        pin.abaInParallel(1, pool, q_cols, v_cols, tau_cols, ddq_cols)

    runs = {"aba": run_ours_aba, "forward_dynamics": run_forward_dynamics, "pin.aba": pinocchio_python,
            "pin.abaInParallel(1)": pinocchio_batch}
    for run in (run_ours_aba, run_forward_dynamics, pinocchio_batch):  # compile and warm outside the clock
        run()
    return {"n": n, "calls": calls, "repetitions": repetitions, **_ns_per_call(runs, calls, repetitions)}


def format_table(rows: dict) -> str:
    columns = ("aba", "forward_dynamics", "pin.aba", "pin.abaInParallel(1)")
    first = next(iter(rows.values()))
    lines = [(f"Forward dynamics, ns per call: median over {first['repetitions']} x {first['calls']} calls, "
              "[min], (median / aba's median)"),
             f"{'robot':10}{'n':>3}" + "".join(f"{c:>25}" for c in columns)]
    for name, row in rows.items():
        base = row["aba"]["median"]
        cells = "".join(f"{row[c]['median']:>9.0f} [{row[c]['min']:>5.0f}] ({row[c]['median'] / base:4.1f}x)"
                        for c in columns)
        lines.append(f"{name:10}{row['n']:>3}{cells}")
    lines += ["", "aba, forward_dynamics: ours, compiled loop.  pin.aba: one Python call each.",
              "pin.abaInParallel(1): Pinocchio's aba over all the states in one call, one thread."]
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
