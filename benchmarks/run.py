"""``python -m benchmarks`` (or ``ism-robot bench`` from a source checkout): speed and memory,
ours side by side with the peers, in one run on this machine.

What is measured (issue 10):

- the whole process as a user types it (``ism-robot run --strategy sw --out sw.npz``, the 10-s
  paper scenario) against the straightforward Pinocchio + numpy peer as a whole process, and the
  in-process full-log run against the straightforward and MuJoCo peers;
- peak memory of a run in a fresh process;
- the batched engine's rate per batch size, and at B = 256 quiet and with one competing busy
  process;
- the controller's cost per step, Mode 1, Mode 2 and the switched block, on the SMART3-S2, UR5
  and Panda: the compiled controller alone (a run's measurements replayed through
  :func:`ism_robot.kernels.driver.control`) beside the Python loop's figure;
- the first `ism-robot compare` after a fresh install (empty caches) against the next one, beside one
  straightforward-loop run of the same scenario.

Measured, never asserted: the machines are noisy, so every figure is a median over repetitions,
every comparison a ratio measured in the same run, and the report gives the load average the
machine had at each part's start.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ism_robot import Scenario, build, simulate
from ism_robot._io import atomic_open
from ism_robot.results import library_versions

ROOT = Path(__file__).resolve().parents[1]

DESCRIPTION = ("Speed and memory of ism_robot side by side with peer implementations of the same switched ISM loop, "
               "in one run on this machine: the whole 'ism-robot run' process against the straightforward peer's, "
               "the in-process full-log run against the straightforward and MuJoCo peers, peak memory, the batched "
               "engine per batch size and under a competing busy process, the compiled controller's cost per step "
               "per robot and mode, and the first run after a fresh install (numba compilation). Figures are "
               "medians over repetitions; nothing is asserted.")

SECTIONS = ("whole", "single", "memory", "batched", "load", "controller", "first_run")

ROBOTS = {"smart3s2": "SMART3-S2", "ur5": "UR5", "panda": "Panda"}

GOALS = {
    "whole_process_ratio": 5.0,  # straightforward peer's process / ours, at least
    "single_ours_s": 0.15,  # in-process full-log paper run, at most (issue 18: warm speeds do not regress)
    "quiet_rate": 2.5e6,  # scenario-steps/s at B = 256, at least
    "fair_share": 0.5,  # the batch's share of the machine with one competing process
    "of_fair_share": 0.8,  # busy rate / (fair share x quiet rate), at least
    "first_run_ratio": 0.5,  # the first compare after a fresh install / one straightforward-loop run, at most
}

# What the ``ism-robot`` console script runs (its entry point), so that the process is the one a
# user starts, with this interpreter and this source tree.
_ENTRY_POINT = "import sys; from ism_robot.cli import main; sys.exit(main())"

_PEER_PROCESS = """
import sys

import numpy as np

from ism_robot import Scenario, build
from benchmarks.peers import straightforward

horizon, out = float(sys.argv[1]), sys.argv[2]
log = straightforward.run(build(Scenario().replace(horizon_s=horizon)))
np.save(out, np.stack([log["q"], log["tau"]]))
"""

QUICK = {"horizon": 0.02, "repetitions": 1, "peer_repetitions": 1, "process_repetitions": 1, "batch_sizes": "1,2",
         "batch_horizon": 0.02, "batch_repetitions": 1, "load_batch": 2, "load_repetitions": 1,
         "controller_horizon": 0.02, "controller_target": 0.005, "controller_rounds": 1, "first_run_horizon": 0.02,
         "skip": "first_run"}
FULL = {"horizon": 10.0, "repetitions": 5, "peer_repetitions": 3, "process_repetitions": 3,
        "batch_sizes": "1,64,256,1024", "batch_horizon": 1.0, "batch_repetitions": 3, "load_batch": 256,
        "load_repetitions": 2, "controller_horizon": 1.0, "controller_target": 0.2, "controller_rounds": 5,
        "first_run_horizon": 10.0, "skip": ""}


def _times(fn, repetitions: int) -> list[float]:
    return [fn() for _ in range(repetitions)]


def _stats(values: list[float]) -> dict:
    return {"median": statistics.median(values), "min": min(values), "max": max(values), "n": len(values)}


def _load() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:  # pragma: no cover
        return None


def _env(**extra) -> dict:
    """The environment of a child process: this source tree's ism_robot and benchmarks first."""
    import ism_robot

    package_root = Path(ism_robot.__file__).resolve().parents[1]
    env = dict(os.environ)
    paths = [str(package_root), str(ROOT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    env["PYTHONPATH"] = os.pathsep.join(dict.fromkeys(paths))
    env.update(extra)
    return env


def _wall(cmd: list[str], env: dict, cwd: Path) -> float:
    """Wall time of a child process, start to exit; raises if it fails."""
    start = time.perf_counter()
    proc = subprocess.run(cmd, check=False, env=env, cwd=cwd, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd[:3])} ... exited with {proc.returncode}:\n{proc.stderr[-3000:]}")
    return wall


def _run_args(horizon: float, out: str) -> list[str]:
    """``ism-robot run`` as typed: default flags, the paper's horizon unless another is asked for."""
    args = ["run", "--strategy", "sw", "--out", out]
    if horizon != Scenario().horizon_s:
        args += ["--horizon", f"{horizon:g}"]
    return args


def whole_process(horizon: float, repetitions: int) -> dict:
    """Wall time of ``ism-robot run --strategy sw --out sw.npz`` as a process (start, imports, the
    compiled kernels from the cache, the run, the result file written), against the
    straightforward peer as a process (start, imports, its loop, its log written with
    ``np.save``); the two alternate, ``repetitions`` times each."""
    env = _env()
    args = _run_args(horizon, "sw.npz")
    ours, peer = [], []
    with tempfile.TemporaryDirectory(prefix="ism-bench-") as tmp:
        cwd = Path(tmp)
        for _ in range(repetitions):
            ours.append(_wall([sys.executable, "-c", _ENTRY_POINT, *args], env, cwd))
            peer.append(_wall([sys.executable, "-c", _PEER_PROCESS, str(horizon), "straightforward.npy"], env, cwd))
        with np.load(cwd / "sw.npz", allow_pickle=False) as data:
            q_ours = data["q"]
        q_peer = np.load(cwd / "straightforward.npy")[0]
    ours_s, peer_s = _stats(ours), _stats(peer)
    return {"command": "ism-robot " + " ".join(args), "horizon_s": horizon, "ours": ours_s, "straightforward": peer_s,
            "ratio": peer_s["median"] / ours_s["median"], "goal_ratio": GOALS["whole_process_ratio"],
            "max_abs_q_difference": float(np.max(np.abs(q_peer - q_ours))) if q_peer.shape == q_ours.shape else None}


def single_run(horizon: float, repetitions: int, peer_repetitions: int) -> dict:
    """One switched paper run with its full log, in this process: ours (fast engine, compiled
    outside the clock) against the peers and our reference engine."""
    from benchmarks.peers import mujoco_loop, straightforward

    setup = build(Scenario().replace(horizon_s=horizon))
    simulate(build(Scenario().replace(horizon_s=0.01)), "sw", engine="fast")  # compile outside the clock

    def ours():
        start = time.perf_counter()
        simulate(setup, "sw", engine="fast")
        return time.perf_counter() - start

    def reference():
        start = time.perf_counter()
        simulate(setup, "sw", engine="reference")
        return time.perf_counter() - start

    rows = {
        "ours": _stats(_times(ours, repetitions)),
        "straightforward": _stats(_times(lambda: straightforward.run(setup)["wall_s"], peer_repetitions)),
        "mujoco": _stats(_times(lambda: mujoco_loop.run(setup)["wall_s"], peer_repetitions)),
        "ours_reference_engine": _stats(_times(reference, peer_repetitions)),
    }
    hog = subprocess.Popen([sys.executable, "-c", BUSY])  # what a user gets beside another busy process
    try:
        time.sleep(0.2)
        rows["ours_beside_one_busy_process"] = _stats(_times(ours, repetitions))
    finally:
        hog.kill()
        hog.wait()
    rows |= _driver_side_by_side(ours, repetitions)
    steps = setup.n_steps
    for row in rows.values():
        row["us_per_step"] = row["median"] / steps * 1e6
        row["real_time_factor"] = horizon / row["median"]
    return {"horizon_s": horizon, "steps": steps, "rows": rows, "goal_ours_s": GOALS["single_ours_s"]}


def _driver_side_by_side(ours, repetitions: int) -> dict:
    """``ours`` with the driver compiled with the package and with numba's own (compiled on first
    use, outside the clock), alternating: the row ``ours_driver_compiled_on_first_use``, if
    this installation has the first (:data:`ism_robot.kernels.driver.AHEAD_OF_TIME`)."""
    from ism_robot.engine import drive
    from ism_robot.kernels import driver

    if not driver.AHEAD_OF_TIME:
        return {}
    numba_own = driver.CompiledOnFirstCall(driver._run_chunk, driver.DRIVER_SIGNATURE, nogil=True)
    ahead = drive.run_chunk_single
    times = {"ours_driver_compiled_with_the_package": [], "ours_driver_compiled_on_first_use": []}
    try:
        drive.run_chunk_single = numba_own
        ours()  # compiled (or loaded from numba's cache) outside the clock
        for _ in range(repetitions):
            for key, function in zip(times, (ahead, numba_own)):
                drive.run_chunk_single = function
                times[key].append(ours())
    finally:
        drive.run_chunk_single = ahead
    return {key: _stats(values) for key, values in times.items()}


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
                              check=True, env=_env())
        base, peak = (int(x) / 1024 for x in proc.stdout.split())
        out[f"{mode}_{h:g}s"] = {"peak_rss_mb": peak, "baseline_rss_mb": base, "run_mb": peak - base}
    return out


def _batch_setups(size: int, horizon: float) -> tuple[list, float]:
    """B paper scenarios (seeds 0..B-1), and the seconds per scenario of their first plan: the
    per-scenario analysis (sliding bands) that the setups then keep, paid once, outside the clock."""
    from ism_robot.control import make
    from ism_robot.engine import plan

    setups = [build(Scenario().replace(horizon_s=horizon, seed=seed)) for seed in range(size)]
    start = time.perf_counter()
    plan.batch(setups, [make("sw", s) for s in setups])
    return setups, (time.perf_counter() - start) / size


def _rates(setups: list, repetitions: int) -> list[tuple[float, float]]:
    """(call, loop) scenario-steps per second of ``repetitions`` batched runs: the call's wall
    time (plan, noise, references, the compiled loop, metrics) and the engine's loop alone."""
    from ism_robot.engine.batched import run_batch

    steps = len(setups) * setups[0].n_steps
    out = []
    for _ in range(repetitions):
        start = time.perf_counter()
        done = run_batch(setups, "sw")
        out.append((steps / (time.perf_counter() - start), steps / done["wall_s"]))
    return out


def _rate_row(rates: list[tuple[float, float]], horizon: float) -> dict:
    call = [r[0] for r in rates]
    return {"scenario_steps_per_s": statistics.median(call), "min": min(call), "max": max(call),
            "loop_scenario_steps_per_s": statistics.median(r[1] for r in rates), "repetitions": len(rates),
            "horizon_s": horizon}


def _warm_batched() -> None:
    from ism_robot.engine.batched import run_batch

    # Compile outside the clock, through both modes (the switch to Mode 2 comes at 50 ms).
    run_batch([build(Scenario().replace(horizon_s=0.06))] * 2, "sw")


def batched(sizes: list[int], horizon: float, repetitions: int) -> dict:
    """Scenario-steps per second of the batched engine (switched strategy, seeds 0..B-1, metrics
    only, every core): the median of ``repetitions`` runs per batch size."""
    _warm_batched()
    out = {}
    for size in sizes:
        setups, prepare = _batch_setups(size, horizon)
        out[str(size)] = _rate_row(_rates(setups, repetitions), horizon) | {"prepare_s_per_scenario": prepare}
    return out


BUSY = "while True: pass"


def under_load(size: int, horizon: float, repetitions: int) -> dict:
    """The batched rate at B = ``size`` quiet and with one competing busy process
    (``python -c 'while True: pass'``, started before and killed after each busy run), the two
    alternating ``repetitions`` times."""
    _warm_batched()
    setups, _ = _batch_setups(size, horizon)
    quiet, busy = [], []
    for _ in range(repetitions):
        quiet += _rates(setups, 1)
        hog = subprocess.Popen([sys.executable, "-c", BUSY])
        try:
            time.sleep(0.2)  # let it start spinning
            busy += _rates(setups, 1)
        finally:
            hog.kill()
            hog.wait()
    q, b = _rate_row(quiet, horizon), _rate_row(busy, horizon)
    ratio = b["scenario_steps_per_s"] / q["scenario_steps_per_s"]
    return {"B": size, "horizon_s": horizon, "threads": os.cpu_count(), "competitor": f"python -c '{BUSY}'",
            "quiet": q, "busy": b, "busy_over_quiet": ratio, "fair_share": GOALS["fair_share"],
            "of_fair_share": ratio / GOALS["fair_share"], "goal_of_fair_share": GOALS["of_fair_share"],
            "goal_quiet_scenario_steps_per_s": GOALS["quiet_rate"]}


def _robot_scenario(key: str) -> Scenario:
    if key == "smart3s2":
        return Scenario()
    from ism_robot import scenarios

    return scenarios.for_robot(key)


def controller_cost(robots: list[str], horizon: float, target_s: float, rounds: int) -> dict:
    """The controller's cost per step, per robot, of Mode 1 (``dec``), Mode 2 (``cen``) and the
    switched block (``sw``).

    Compiled: the measurements of a recorded run of the strategy (the reference engine's, which
    also gives the Python figure) are replayed through the compiled controller alone
    (:func:`benchmarks.replay.replay`, :func:`ism_robot.kernels.driver.control` per sample):
    enough repetitions per call for about ``target_s`` seconds, the median of ``rounds`` calls.
    Python: the strategy object's ``compute`` per step in the reference engine's loop (its
    clock, median over the run's steps; by mode, :func:`ism_robot.metrics.summarize`). The
    replayed torques are compared with the run's (the same loop, so the difference is 0).
    """
    from benchmarks import replay
    from ism_robot import summarize

    out = {}
    for key in robots:
        scenario = _robot_scenario(key)
        setup = build(scenario.replace(horizon_s=min(horizon, scenario.horizon_s)))
        N = setup.n_steps
        row = {"robot": key, "n": setup.robot.nv, "steps": N, "horizon_s": setup.scenario.horizon_s}
        for name in ("dec", "cen", "sw"):
            result = simulate(setup, name, engine="reference")
            args = replay.prepare(setup, name, result)
            start = time.perf_counter()
            replay.call(args, 1)
            once = time.perf_counter() - start
            difference = float(np.max(np.abs(args["tau_out"] - result["tau"])))
            reps = max(1, math.ceil(target_s / max(once, 1e-9)))
            per_step = []
            for _ in range(rounds):
                start = time.perf_counter()
                replay.call(args, reps)
                per_step.append((time.perf_counter() - start) / (reps * N) * 1e9)
            ns = result["controller_ns"]
            row[name] = {"compiled_ns_per_step": statistics.median(per_step), "compiled_min_ns": min(per_step),
                         "compiled_max_ns": max(per_step), "repetitions_per_call": reps, "rounds": rounds,
                         "python_us_per_step": float(np.median(ns[ns >= 0])) / 1e3,
                         "python_us_per_step_by_mode": summarize(result).controller_us_per_step,
                         "replay_max_abs_tau_difference": difference}
        row["mode2_over_mode1"] = {
            "compiled": row["cen"]["compiled_ns_per_step"] / row["dec"]["compiled_ns_per_step"],
            "python": row["cen"]["python_us_per_step"] / row["dec"]["python_us_per_step"]}
        out[ROBOTS.get(key, key)] = row
    return {"horizon_s": horizon, "robots": out,
            "source": "compiled: a reference run's measurements replayed through kernels.driver.control; "
                      "python: the strategy object's compute per step in the reference engine, median"}


def first_run(horizon: float, warm_repetitions: int) -> dict:
    """``ism-robot compare`` (the README's first command: Sw, Dec and Cen on the paper's
    scenario) in a fresh process with empty caches (``NUMBA_CACHE_DIR`` and
    ``ISM_ROBOT_CACHE_DIR``, the generated dynamics' folder, new temporary folders: what the
    first run after an installation compiles), then again with the caches that run left; beside
    them one run of the straightforward peer's loop on the same scenario, in this process. The
    driver compiled with the package (``ism_robot.kernels.aot``) is what a first run after
    ``pip install .`` takes; the same first run with it refused (``ISM_ROBOT_AOT=0``: the driver
    compiled by numba on first use, as an editable checkout whose kernels changed) is measured too."""
    from benchmarks.peers import straightforward
    from ism_robot.kernels import driver

    args = ["compare", "--no-progress"]
    if horizon != Scenario().horizon_s:
        args += ["--horizon", f"{horizon:g}"]
    with tempfile.TemporaryDirectory(prefix="ism-bench-cache-") as tmp:
        caches = [Path(tmp) / "numba", Path(tmp) / "generated"]
        for cache in caches:
            cache.mkdir()
        env = _env(NUMBA_CACHE_DIR=str(caches[0]), ISM_ROBOT_CACHE_DIR=str(caches[1]))
        cmd = [sys.executable, "-c", _ENTRY_POINT, *args]
        cold = _wall(cmd, env, Path(tmp))
        cache_mb = sum(f.stat().st_size for cache in caches for f in cache.rglob("*") if f.is_file()) / 2**20
        warm = _stats([_wall(cmd, env, Path(tmp)) for _ in range(warm_repetitions)])
    with tempfile.TemporaryDirectory(prefix="ism-bench-cache-") as tmp:
        env = _env(NUMBA_CACHE_DIR=str(Path(tmp) / "numba"), ISM_ROBOT_CACHE_DIR=str(Path(tmp) / "generated"),
                   ISM_ROBOT_AOT="0")
        cold_on_first_use = _wall(cmd, env, Path(tmp))
    peer_s = straightforward.run(build(Scenario().replace(horizon_s=horizon)))["wall_s"]
    return {"command": "NUMBA_CACHE_DIR=<empty> ISM_ROBOT_CACHE_DIR=<empty> ism-robot " + " ".join(args),
            "horizon_s": horizon, "driver": "compiled with the package" if driver.AHEAD_OF_TIME else
            f"compiled on first use ({driver.NOT_AHEAD_OF_TIME_BECAUSE})", "cold_s": cold, "warm": warm, "cache_mb": cache_mb,
            "cold_driver_compiled_on_first_use_s": cold_on_first_use, "straightforward_run_s": peer_s,
            "cold_over_straightforward": cold / peer_s,
            "cold_on_first_use_over_straightforward": cold_on_first_use / peer_s}


def machine() -> dict:
    info = {"platform": platform.platform(), "python": platform.python_version(), "cpu_count": os.cpu_count(),
            "processor": platform.processor() or platform.machine()}
    info.update(library_versions())
    try:
        import numba

        info["numba"] = numba.__version__
    except ImportError:  # pragma: no cover
        pass
    try:
        import mujoco

        info["mujoco"] = mujoco.__version__
    except ImportError:  # pragma: no cover
        pass
    return info


def goals(r: dict) -> list[dict]:
    """The issue's goals beside this run's figures (``met`` is a reading, not a test)."""
    out = []
    w, s, u, f = r.get("whole_process"), r.get("single"), r.get("under_load"), r.get("first_run")
    if w:
        out.append({"goal": f"whole process: straightforward peer / ours >= {GOALS['whole_process_ratio']:g}", "measured": w["ratio"],
                    "met": w["ratio"] >= GOALS["whole_process_ratio"]})
    if s:
        ours = s["rows"]["ours"]["median"]
        out.append({"goal": f"in-process full-log run ({s['horizon_s']:g} s) <= {GOALS['single_ours_s']:g} s",
                    "measured": ours,
                    "met": ours <= GOALS["single_ours_s"]})
    if u:
        quiet = u["quiet"]["scenario_steps_per_s"]
        out.append({"goal": f"batched B = {u['B']}, quiet >= {GOALS['quiet_rate'] / 1e6:g} M scenario-steps/s",
                    "measured": quiet,
                    "met": quiet >= GOALS["quiet_rate"]})
        out.append({"goal": (f"batched under one busy process >= {GOALS['of_fair_share']:g} x fair share "
                             f"({GOALS['fair_share']:g}) of quiet"),
                    "measured": u["of_fair_share"], "met": u["of_fair_share"] >= GOALS["of_fair_share"]})
    if f:
        out.append({"goal": (f"first compare after a fresh install <= {GOALS['first_run_ratio']:g} x one "
                             "straightforward-loop run"),
                    "measured": f["cold_over_straightforward"],
                    "met": f["cold_over_straightforward"] <= GOALS["first_run_ratio"]})
    return out


def _skipped(name: str) -> str:
    return f"{name}: skipped"


def format_report(r: dict) -> str:
    lines = []
    w = r.get("whole_process")
    if w:
        o, p = w["ours"], w["straightforward"]
        same = w["max_abs_q_difference"]
        lines += [(f"Whole process, as typed: {w['command']} ({w['horizon_s']:g} s paper scenario; wall time start "
                  f"to exit, median [min, max] of {o['n']})"),
                  f"  ours               {o['median']:8.3f} s [{o['min']:.3f}, {o['max']:.3f}]",
                  (f"  straightforward    {p['median']:8.3f} s [{p['min']:.3f}, {p['max']:.3f}]   (its loop in a "
                  f"fresh process, log written with np.save)"),
                  f"  straightforward / ours = {w['ratio']:.1f}x (goal >= {w['goal_ratio']:g}x); same trajectory: "
                  + (f"max |q_peer - q_ours| = {same:.2g} rad" if same is not None else "no (the logs differ in shape)")]
    else:
        lines.append(_skipped("Whole process"))
    s = r.get("single")
    lines.append("")
    if s:
        rows = s["rows"]
        ours = rows["ours"]["median"]
        lines += [(f"In process: one switched paper run, full log, {s['horizon_s']:g} s = {s['steps']} steps "
                  f"(median over repetitions; ratios = peer / ours; goal: ours <= {s['goal_ours_s']:g} s)"),
                  (f"{'engine':40}{'median s':>10}{'min s':>9}{'max s':>9}{'us/step':>9}{'x real time':>12}"
                  f"{'ratio':>8}")]
        for name, row in rows.items():
            lines.append(f"{name:40}{row['median']:10.3f}{row['min']:9.3f}{row['max']:9.3f}{row['us_per_step']:9.2f}"
                         f"{row['real_time_factor']:12.1f}{row['median'] / ours:8.1f}")
    else:
        lines.append(_skipped("In-process single run"))
    lines.append("")
    if r.get("memory"):
        lines.append("Peak memory (fresh process; run = peak minus what imports and compiled kernels held before)")
        for name, m in r["memory"].items():
            lines.append(f"  {name:16} peak {m['peak_rss_mb']:7.1f} MB   baseline {m['baseline_rss_mb']:7.1f} MB   "
                         f"run {m['run_mb']:6.1f} MB")
    else:
        lines.append(_skipped("Peak memory"))

    def rate(b):
        return f"{b['scenario_steps_per_s'] / 1e6:6.3f} [{b['min'] / 1e6:.3f}, {b['max'] / 1e6:.3f}]"

    lines.append("")
    if r.get("batched"):
        lines.append("Batched engine (switched strategy, metrics only, every core; million scenario-steps/s of the "
                     "call, median [min, max]; loop = the compiled loop alone; first plan = per-scenario analysis "
                     "before the clock)")
        for size, b in r["batched"].items():
            lines.append(f"  B = {size:>5}: {rate(b)}   loop {b['loop_scenario_steps_per_s'] / 1e6:6.3f}   "
                         f"({b['horizon_s']:g} s each, {b['repetitions']} runs; first plan "
                         f"{b['prepare_s_per_scenario'] * 1e3:.0f} ms per scenario)")
    else:
        lines.append(_skipped("Batched engine"))
    u = r.get("under_load")
    lines.append("")
    if u:
        lines += [(f"Batched under load, B = {u['B']}, {u['horizon_s']:g} s each, {u['threads']} threads "
                  f"(quiet and busy alternate; million scenario-steps/s, median [min, max] of "
                  f"{u['quiet']['repetitions']})"),
                  (f"  quiet:                          {rate(u['quiet'])}   (goal >= "
                  f"{u['goal_quiet_scenario_steps_per_s'] / 1e6:g})"),
                  f"  one busy process ({u['competitor']}): {rate(u['busy'])}",
                  (f"  busy / quiet = {u['busy_over_quiet']:.2f} = {u['of_fair_share']:.2f} x the fair share "
                  f"{u['fair_share']:g} (goal >= {u['goal_of_fair_share']:g} x)")]
    else:
        lines.append(_skipped("Batched under load"))
    c = r.get("controller")
    lines.append("")
    if c:
        lines += [("Controller cost per step: compiled = the controller alone, a run's measurements replayed through "
                  "kernels.driver.control (ns);"),
                  (f"  Python = the strategy object's compute per step in the reference engine's loop (us); "
                  f"{c['horizon_s']:g}-s runs, medians"),
                  (f"  {'robot':10}{'n':>3}{'Mode 1':>10}{'Mode 2':>10}{'switched':>10}{'M2/M1':>7}   |"
                  f"{'Mode 1':>9}{'Mode 2':>9}{'switched':>10}{'M2/M1':>7}"),
                  f"  {'':13}{'compiled, ns per step':^37}   |{'Python loop, us per step':^35}"]
        for label, row in c["robots"].items():
            ratio = row["mode2_over_mode1"]
            lines.append(f"  {label:10}{row['n']:3}{row['dec']['compiled_ns_per_step']:10.0f}"
                         f"{row['cen']['compiled_ns_per_step']:10.0f}{row['sw']['compiled_ns_per_step']:10.0f}"
                         f"{ratio['compiled']:7.2f}   |{row['dec']['python_us_per_step']:9.2f}"
                         f"{row['cen']['python_us_per_step']:9.2f}{row['sw']['python_us_per_step']:10.2f}"
                         f"{ratio['python']:7.2f}")
        worst = max(row[m]["replay_max_abs_tau_difference"] for row in c["robots"].values() for m in ("dec", "cen", "sw"))
        lines.append(f"  (replayed torques against the runs': max |difference| = {worst:.2g} N m)")
    else:
        lines.append(_skipped("Controller cost"))
    f = r.get("first_run")
    lines.append("")
    if f:
        lines += [f"First run after a fresh install: {f['command']}   (driver {f['driver']})",
                  (f"  cold (empty caches): {f['cold_s']:.1f} s   warm (their caches): {f['warm']['median']:.1f} s "
                  f"[{f['warm']['min']:.1f}, {f['warm']['max']:.1f}]   cache {f['cache_mb']:.1f} MB"),
                  (f"  cold with the driver compiled on first use instead (ISM_ROBOT_AOT=0): "
                   f"{f['cold_driver_compiled_on_first_use_s']:.1f} s"),
                  (f"  one straightforward-loop run of the same scenario: {f['straightforward_run_s']:.1f} s; "
                   f"cold / that = {f['cold_over_straightforward']:.2f} (goal <= {GOALS['first_run_ratio']:g}); "
                   f"compiled on first use / that = {f['cold_on_first_use_over_straightforward']:.2f}")]
    else:
        lines.append(_skipped("First run after a fresh install"))
    if r.get("goals"):
        lines += ["", "Against the goals (readings of this run, not tests):"]
        for g in r["goals"]:
            value = g["measured"]
            shown = f"{value / 1e6:.3f} M" if value > 1e5 else f"{value:.3g}"
            lines.append(f"  [{'met' if g['met'] else 'NOT met'}] {g['goal']}: {shown}")
    loads = r.get("load_average", {})
    if loads:
        lines += ["", "Load average (1, 5, 15 min) at each part's start, on "
                      f"{r['machine']['cpu_count']} cores: "
                      + "; ".join(f"{k} {' '.join(f'{x:.2f}' for x in v)}" for k, v in loads.items() if v)]
    return "\n".join(lines)


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=DESCRIPTION)
    parser.add_argument("--quick", action="store_true",
                        help="tiny horizons and one repetition everywhere, the first-run part skipped: checks that "
                             "the benchmark runs (a minute), measures nothing worth reading")
    parser.add_argument("--skip", metavar="PARTS",
                        help=f"comma-separated parts to leave out: {', '.join(SECTIONS)} (default: none; "
                             "--quick: first_run)")
    parser.add_argument("--horizon", type=float, help="horizon of the single and whole-process runs, s (paper: 10)")
    parser.add_argument("--repetitions", type=int, help="repetitions of our in-process run (default 5)")
    parser.add_argument("--peer-repetitions", type=int, help="repetitions of each in-process peer (default 3)")
    parser.add_argument("--process-repetitions", type=int,
                        help="whole-process runs of ours and of the straightforward peer, alternating (default 3)")
    parser.add_argument("--batch-sizes", help="comma-separated batch sizes B of the batched engine's table "
                                              "(default 1,64,256,1024)")
    parser.add_argument("--batch-horizon", type=float, help="horizon of each batched scenario, s (default 1)")
    parser.add_argument("--batch-repetitions", type=int, help="runs per batch size (default 3)")
    parser.add_argument("--load-batch", type=int, help="B of the quiet-against-busy comparison (default 256)")
    parser.add_argument("--load-repetitions", type=int, help="quiet and busy runs each, alternating (default 2)")
    parser.add_argument("--controller-horizon", type=float,
                        help="horizon of the runs whose measurements the controller cost replays, s (default 1)")
    parser.add_argument("--controller-target", type=float,
                        help="seconds per timed replay call (default 0.2)")
    parser.add_argument("--controller-rounds", type=int, help="timed replay calls, median taken (default 5)")
    parser.add_argument("--robots", default=",".join(ROBOTS),
                        help=f"comma-separated robots of the controller cost (default {','.join(ROBOTS)})")
    parser.add_argument("--first-run-horizon", type=float,
                        help="horizon of the first compare (compilation) and of the straightforward run beside it, s "
                             "(default 10: the paper's scenario)")
    parser.add_argument("--json", metavar="PATH", help="also write the numbers as JSON (atomically)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = make_parser().parse_args(argv)
    for key, value in (QUICK if args.quick else FULL).items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    if args.json and not Path(args.json).parent.is_dir():
        print(f"benchmarks: error: output folder does not exist: {Path(args.json).parent}", file=sys.stderr)
        return 2
    skip = {x.strip() for x in args.skip.split(",") if x.strip()}
    if skip - set(SECTIONS):
        print(f"benchmarks: error: unknown part(s) {', '.join(sorted(skip - set(SECTIONS)))}; "
              f"available: {', '.join(SECTIONS)}", file=sys.stderr)
        return 2
    sizes = [int(x) for x in args.batch_sizes.split(",") if x.strip()]
    robots = [x.strip().lower() for x in args.robots.split(",") if x.strip()]
    parts = {
        "whole_process": ("whole", lambda: whole_process(args.horizon, args.process_repetitions)),
        "single": ("single", lambda: single_run(args.horizon, args.repetitions, args.peer_repetitions)),
        "memory": ("memory", lambda: memory(args.horizon)),
        "batched": ("batched", lambda: batched(sizes, args.batch_horizon, args.batch_repetitions)),
        "under_load": ("load", lambda: under_load(args.load_batch, args.batch_horizon, args.load_repetitions)),
        "controller": ("controller", lambda: controller_cost(robots, args.controller_horizon, args.controller_target,
                                                             args.controller_rounds)),
        "first_run": ("first_run", lambda: first_run(args.first_run_horizon, 2 if not args.quick else 1)),
    }
    report: dict = {"load_average": {}}
    for key, (section, fn) in parts.items():
        if section in skip:
            report[key] = None
            continue
        report["load_average"][section] = _load()
        report[key] = fn()
    report["load_average"]["end"] = _load()
    report["machine"] = machine()
    report["skipped"] = sorted(skip)
    if report["single"]:
        rows = report["single"]["rows"]
        report["single"].update(ours_s=rows["ours"]["median"], straightforward_s=rows["straightforward"]["median"],
                                mujoco_s=rows["mujoco"]["median"])
        if report["memory"]:
            report["single"]["peak_rss_mb"] = report["memory"][f"full_{args.horizon:g}s"]["peak_rss_mb"]
    report["goals"] = goals(report)
    print(format_report(report))
    if args.json:
        with atomic_open(args.json, "w") as handle:
            json.dump(report, handle, indent=2)
        print(f"\nwrote {args.json}")
    return 0
