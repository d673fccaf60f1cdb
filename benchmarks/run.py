"""``python -m benchmarks`` (or ``ism-robot bench`` from a source checkout): speed and memory,
ours side by side with the peers, in one run on this machine.

Measured, never asserted: the machines are noisy, so every figure is a median over repetitions
and every comparison a ratio measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path


from ism_robot import Scenario, build, simulate
from ism_robot._io import atomic_open
from ism_robot.results import library_versions

ROOT = Path(__file__).resolve().parents[1]


def _times(fn, repetitions: int) -> list[float]:
    out = []
    for _ in range(repetitions):
        out.append(fn())
    return out


def _stats(values: list[float]) -> dict:
    return {"median": statistics.median(values), "min": min(values), "max": max(values), "n": len(values)}


def single_run(horizon: float, repetitions: int, peer_repetitions: int) -> dict:
    """One switched paper run with its full log: ours (fast engine) against the peers."""
    from benchmarks.peers import mujoco_loop, straightforward

    setup = build(Scenario().replace(horizon_s=horizon))
    simulate(build(Scenario().replace(horizon_s=0.01)), "sw", engine="fast")  # compile outside the clock

    def ours():
        start = time.perf_counter()
        simulate(setup, "sw", engine="fast")
        return time.perf_counter() - start

    def reference():
        start = time.perf_counter()
        simulate(setup, "sw")
        return time.perf_counter() - start

    rows = {
        "ours": _stats(_times(ours, repetitions)),
        "straightforward": _stats(_times(lambda: straightforward.run(setup)["wall_s"], peer_repetitions)),
        "mujoco": _stats(_times(lambda: mujoco_loop.run(setup)["wall_s"], peer_repetitions)),
        "ours_reference_engine": _stats(_times(reference, peer_repetitions)),
    }
    steps = setup.n_steps
    for row in rows.values():
        row["us_per_step"] = row["median"] / steps * 1e6
        row["real_time_factor"] = horizon / row["median"]
    return {"horizon_s": horizon, "steps": steps, "rows": rows}


_MEMORY_PROBE = """
import sys
from ism_robot import Scenario, build, simulate
from ism_robot.engine.fast import run_metrics


def status(key):
    for line in open("/proc/self/status"):
        if line.startswith(key):
            return int(line.split()[1])


mode, horizon = sys.argv[1], float(sys.argv[2])
setup = build(Scenario().replace(horizon_s=horizon))
simulate(build(Scenario().replace(horizon_s=0.01)), "sw", engine="fast")  # load the compiled kernels
with open("/proc/self/clear_refs", "w") as handle:
    handle.write("5")  # reset the peak (VmHWM) to the current resident size
base = status("VmRSS")
if mode == "full":
    simulate(setup, "sw", engine="fast")
else:
    run_metrics(setup, "sw")
print(base, status("VmHWM"))
"""


def memory(horizon: float) -> dict:
    """Peak resident memory of a run in a fresh process (Linux), above what the process held
    before it (imports and compiled kernels): a full log, and metrics only at two horizons."""
    out = {}
    for mode, h in (("full", horizon), ("metrics", horizon), ("metrics", horizon / 10)):
        proc = subprocess.run([sys.executable, "-c", _MEMORY_PROBE, mode, str(h)], capture_output=True, text=True,
                              check=True)
        base, peak = (int(x) / 1024 for x in proc.stdout.split())
        out[f"{mode}_{h:g}s"] = {"peak_rss_mb": peak, "baseline_rss_mb": base, "run_mb": peak - base}
    return out


def batched(sizes: list[int], horizon: float, repetitions: int) -> tuple[dict, dict | None]:
    """Scenario-steps per second of the batched engine (switched strategy, seeds 0..B-1): the
    median of ``repetitions`` runs per batch size, and at B = 256 (or the largest size below it)
    both places of the centralized loop's inverse dynamics side by side."""
    from ism_robot.engine.batched import INVERSE_DYNAMICS, run_batch

    # Compile outside the clock, through both modes (the switch to Mode 2 comes at 50 ms).
    for inverse_dynamics in INVERSE_DYNAMICS:
        run_batch([build(Scenario().replace(horizon_s=0.06))] * 2, "sw", inverse_dynamics=inverse_dynamics)

    def measure(size, inverse_dynamics):
        setups = [build(Scenario().replace(horizon_s=horizon, seed=seed)) for seed in range(size)]
        rates = []
        for _ in range(repetitions):
            start = time.perf_counter()
            run_batch(setups, "sw", inverse_dynamics=inverse_dynamics)
            rates.append(size * setups[0].n_steps / (time.perf_counter() - start))
        return {"scenario_steps_per_s": statistics.median(rates), "min": min(rates), "max": max(rates),
                "repetitions": repetitions, "horizon_s": horizon, "inverse_dynamics": inverse_dynamics}

    out = {str(size): measure(size, "kernel") for size in sizes}
    side = max([s for s in sizes if s <= 256], default=None)
    both = None
    if side is not None:
        both = {"B": side, "kernel": out[str(side)], "pinocchio": measure(side, "pinocchio"),
                "pinocchio_alone": pinocchio_ceiling(side)}
    return out, both


def pinocchio_ceiling(size: int, calls: int = 4000) -> dict:
    """Scenario-steps per second of Pinocchio's parallel calls alone (nothing else per sample),
    the ceiling of a batched engine built on them: ``abaInParallel`` (the plant), and with
    ``rneaInParallel`` (a centralized controller's inverse dynamics)."""
    import numpy as np
    import pinocchio as pin

    setup = build(Scenario())
    threads = os.cpu_count() or 1
    plant = pin.ModelPool(setup.new_plant().model, threads)
    ctrl = pin.ModelPool(setup.controller_model, threads)
    rng = np.random.default_rng(0)
    q, v, tau = (np.asfortranarray(rng.uniform(-1, 1, (setup.robot.nv, size))) for _ in range(3))
    a, out = np.zeros_like(q, order="F"), np.zeros_like(q, order="F")

    def rate(both):
        for _ in range(100):  # warm the thread pool
            pin.abaInParallel(threads, plant, q, v, tau, a)
        start = time.perf_counter()
        for _ in range(calls):
            if both:
                pin.rneaInParallel(threads, ctrl, q, v, tau, out)
            pin.abaInParallel(threads, plant, q, v, tau, a)
        return size * calls / (time.perf_counter() - start)

    return {"aba": rate(False), "aba_and_rnea": rate(True)}


def controller_cost(horizon: float) -> dict:
    """Median controller compute time per step in each mode, from the reference engine's clock
    (the Python strategy objects), on the decentralized and the centralized run."""
    from ism_robot import summarize

    setup = build(Scenario().replace(horizon_s=horizon))
    dec = summarize(simulate(setup, "dec"))["controller_us_per_step"]["mode1"]
    cen = summarize(simulate(setup, "cen"))["controller_us_per_step"]["mode2"]
    return {"mode1": dec, "mode2": cen, "source": "reference engine, Dec and Cen runs, median per step"}


def machine() -> dict:
    info = {"platform": platform.platform(), "python": platform.python_version(), "cpu_count": os.cpu_count(),
            "processor": platform.processor() or platform.machine()}
    info.update(library_versions())
    try:
        import mujoco

        info["mujoco"] = mujoco.__version__
    except ImportError:  # pragma: no cover
        pass
    return info


def format_report(r: dict) -> str:
    single = r["single"]
    rows = single["rows"]
    ours = rows["ours"]["median"]
    lines = [
        f"One switched paper run, full log, {single['horizon_s']} s = {single['steps']} steps "
        f"(median over repetitions; ratios = peer / ours)",
        f"{'engine':24}{'median s':>10}{'min s':>9}{'max s':>9}{'us/step':>9}{'x real time':>12}{'ratio':>8}",
    ]
    for name, row in rows.items():
        lines.append(f"{name:24}{row['median']:10.3f}{row['min']:9.3f}{row['max']:9.3f}{row['us_per_step']:9.2f}"
                     f"{row['real_time_factor']:12.1f}{row['median'] / ours:8.1f}")
    lines += ["", "Peak memory (fresh process; run = peak minus what imports and compiled kernels held before)"]
    for name, m in r["memory"].items():
        lines.append(f"  {name:16} peak {m['peak_rss_mb']:7.1f} MB   baseline {m['baseline_rss_mb']:7.1f} MB   "
                     f"run {m['run_mb']:6.1f} MB")
    side = r.get("batched_inverse_dynamics")
    lines += ["", "Batched engine (switched strategy, B scenarios in lockstep; million scenario-steps/s, "
                  "median [min, max] over repetitions)"]

    def rate(b):
        return f"{b['scenario_steps_per_s'] / 1e6:6.3f} [{b['min'] / 1e6:.3f}, {b['max'] / 1e6:.3f}]"

    for size, b in r["batched"].items():
        lines.append(f"  B = {size:>5}: {rate(b)}   ({b['horizon_s']} s each, {b['repetitions']} runs)")
    if side:
        alone = side["pinocchio_alone"]
        lines += [f"  B = {side['B']}, Mode 2's inverse dynamics compiled into the controller kernel: {rate(side['kernel'])}",
                  f"  B = {side['B']}, Mode 2's inverse dynamics by Pinocchio's rneaInParallel:   {rate(side['pinocchio'])}",
                  f"  B = {side['B']}, Pinocchio's calls alone, nothing else per sample: abaInParallel "
                  f"{alone['aba'] / 1e6:.3f}, rneaInParallel + abaInParallel {alone['aba_and_rnea'] / 1e6:.3f}"]
    c = r["controller_us_per_step"]
    lines += ["", f"Controller cost per step: Mode 1 {c['mode1']:.2f} us, Mode 2 {c['mode2']:.2f} us "
                  f"(ratio {c['mode2'] / c['mode1']:.2f}; {c['source']})"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=float, default=10.0, help="horizon of the single runs, s (paper: 10)")
    parser.add_argument("--repetitions", type=int, default=5, help="repetitions of our run")
    parser.add_argument("--peer-repetitions", type=int, default=3, help="repetitions of each peer")
    parser.add_argument("--batch-sizes", default="1,64,256,1024")
    parser.add_argument("--batch-horizon", type=float, default=1.0, help="horizon of each batched scenario, s")
    parser.add_argument("--batch-repetitions", type=int, default=3, help="runs per batch size")
    parser.add_argument("--json", metavar="PATH", help="also write the numbers as JSON")
    args = parser.parse_args(argv)
    if args.json and not Path(args.json).parent.is_dir():
        print(f"benchmarks: error: output folder does not exist: {Path(args.json).parent}", file=sys.stderr)
        return 2
    sizes = [int(x) for x in args.batch_sizes.split(",") if x.strip()]
    by_size, inverse_dynamics = batched(sizes, args.batch_horizon, args.batch_repetitions)
    report = {
        "single": single_run(args.horizon, args.repetitions, args.peer_repetitions),
        "memory": memory(args.horizon),
        "batched": by_size,
        "batched_inverse_dynamics": inverse_dynamics,
        "controller_us_per_step": controller_cost(min(args.horizon, 2.0)),
        "machine": machine(),
    }
    rows = report["single"]["rows"]
    report["single"].update(
        ours_s=rows["ours"]["median"],
        straightforward_s=rows["straightforward"]["median"],
        mujoco_s=rows["mujoco"]["median"],
        peak_rss_mb=report["memory"][f"full_{args.horizon:g}s"]["peak_rss_mb"],
    )
    print(format_report(report))
    if args.json:
        with atomic_open(args.json, "w") as handle:
            json.dump(report, handle, indent=2)
        print(f"\nwrote {args.json}")
    return 0
