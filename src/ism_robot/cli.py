"""Command line of ism_robot: the commands below, each with its own `--help`.

Exit codes: 0 success, 1 a simulation that diverged or a design that no closed-loop check
passed, 2 bad input (the message names the culprit; nothing is written), 130 interrupted
(Ctrl-C), 141 standard output closed early (a pipe into ``head``), 143 terminated (SIGTERM,
handled as Ctrl-C is: what was being written is removed, finished campaign chunks are kept).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading
import warnings
from pathlib import Path

from . import config as config_mod
from . import fit
from ._io import _WRITE_ERRNOS as WRITE_ERRNOS
from ._io import (atomic_files, atomic_open, check_writable_file, check_writable_folder, final_output,
                  final_output_placed, strict_json)
from .config import Scenario
from .control.base import PluginWarning, available, import_strategy_modules, strategy_class
from .errors import ComponentError, InputError, SimulationError, counted, shown
from .kernels import compiling
from .checks import judge, warning_lines
from .comparison import format_comparison, label, labels, run_comparison
from .metrics import summarize
from .setup import build
from .simulate import EngineFallbackWarning, check_memory, check_savable, set_memory_limit, simulate

EXIT_DIVERGED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130  # 128 + SIGINT, what a shell reports for a program stopped by Ctrl-C
EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE, what a shell reports for a writer whose reader left
EXIT_TERMINATED = 143  # 128 + SIGTERM


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Python sees the signal: a KeyboardInterrupt, so that every cleanup a
    Ctrl-C runs (temporary files removed, a campaign's unfinished work undone) runs for it too."""


PROGRESS_LOG_EVERY_S = 15.0
"""Off a terminal (a log, CI), a run's progress is one plain line this often, and none for a shorter run."""


class TqdmProgress:
    """Observer: a run's progress, a tqdm bar on a terminal, else a plain line every
    :data:`PROGRESS_LOG_EVERY_S` (so a log shows that a long run is alive; a short one adds nothing)."""

    def __init__(self, *, enabled: bool = True) -> None:
        self.enabled = enabled
        self._bar = None
        self._done = 0
        self._strategy, self._total, self._started, self._said = "", 0, 0.0, 0.0

    def on_start(self, strategy: str, n_steps: int) -> None:
        import time

        from tqdm import tqdm

        self._strategy, self._total = strategy, n_steps
        self._started = self._said = time.monotonic()
        self._bar = None
        if self.enabled and sys.stderr.isatty():
            self._bar = tqdm(total=n_steps, desc=strategy, unit="step", unit_scale=True, leave=False, file=sys.stderr)
        self._done = 0

    def on_progress(self, steps_done: int) -> None:
        if self._bar is not None:
            self._bar.update(steps_done - self._done)
        elif self.enabled:
            import time

            now = time.monotonic()
            if now - self._said >= PROGRESS_LOG_EVERY_S:
                self._said = now
                print(f"ism-robot: {label(self._strategy)}: {100 * steps_done / max(self._total, 1):.0f} % of "
                      f"{self._total} steps after {now - self._started:.0f} s", file=sys.stderr, flush=True)
        self._done = steps_done

    def on_end(self) -> None:
        if self._bar is not None:
            self._bar.close()


def _stage(args):
    """A function that says one step of a long command on stderr (``ism-robot: drawing ...``),
    on a terminal and in a log alike; silent with --no-progress."""
    def say(text: str) -> None:
        if not getattr(args, "no_progress", False):
            print(f"ism-robot: {text}", file=sys.stderr, flush=True)

    return say


def _base_scenario(args) -> Scenario:
    """From --config, --scenario NAME or --robot NAME (in that order), else the paper's."""
    from . import scenarios

    if getattr(args, "config", None):
        return config_mod.load(args.config)
    if getattr(args, "scenario", None):
        return scenarios.named(args.scenario)
    if getattr(args, "robot", None):
        scenario, args.gains_from = scenarios.for_robot_with_gains(args.robot)
        return scenario
    return Scenario()


def _from_config_file(args, exc: InputError) -> str:
    """The error's text, prefixed by the ``--config`` file where it is about a value of the
    scenario that the file's own reading could not judge (``exc.scenario_key``: a per-joint list
    that does not fit the robot, found when the robot is loaded)."""
    text = str(exc)
    path = getattr(args, "config", None)
    if isinstance(path, str) and getattr(exc, "scenario_key", None) and not text.startswith(path):
        return f"{path}: {text}"
    return text


def _scenario_from_args(args) -> Scenario:
    scenario = _base_scenario(args)
    changes = {}
    if args.horizon is not None:
        changes["horizon_s"] = args.horizon
    if args.seed is not None:
        changes["seed"] = args.seed
    if args.sample_time is not None:
        changes["sample_time_s"] = args.sample_time
    return config_mod.from_dict(changes, base=scenario) if changes else scenario


def _check_output(path: str | None, suffix: str) -> Path | None:
    if path is None:
        return None
    out = Path(path)
    if out.suffix != suffix:
        raise InputError(f"output file must end in {suffix}: {out}")
    return check_writable_file(out)


def _strategy_names(text: str, option: str = "--strategies") -> list[str]:
    """Registry names from a comma-separated list; at least one, each registered."""
    names = [s.strip().lower() for s in text.split(",") if s.strip()]
    if not names:
        raise InputError(f"{option}: no strategy given in {text!r}; available: {', '.join(available())}")
    for name in names:
        strategy_class(name)
    return names


def _numbers(text: str, option: str, kind, count: int | None = None) -> list:
    """Comma-separated numbers of an option (``--window 0,1``), ``count`` of them if given."""
    try:
        values = [kind(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"{option} takes comma-separated {'integers' if kind is int else 'numbers'}, "
                         f"got {text!r}") from None
    if not values or (count is not None and len(values) != count):
        raise InputError(f"{option} takes {count or 'some'} comma-separated numbers, got {text!r}")
    return values


def _memory_limit(args) -> int | None:
    """--max-memory GB as bytes (None: the default limit of :func:`ism_robot.simulate.memory_limit`)."""
    value = getattr(args, "max_memory", None)
    if value is None:
        return None
    import math

    if not (math.isfinite(value) and value > 0):
        raise InputError(f"--max-memory must be a positive number of GB, got {value!r}")
    return int(min(value, 2.0**30) * 2**30)  # beyond an exbibyte a limit is no limit (and 1e300 GB no integer)


def design_hint(args, scenario: Scenario) -> str | None:
    """The one line that points a run on another robot whose checks failed to ``ism-robot design``
    (``None`` on the bundled SMART3-S2, whose gains are the paper's)."""
    from .robot import DEFAULT_ROBOT

    if scenario.robot.urdf in ("", DEFAULT_ROBOT):
        return None
    given = next((f"--{option} {getattr(args, option)}" for option in ("config", "scenario", "robot")
                  if getattr(args, option, None)), f"--robot {scenario.robot.urdf}")
    return (f"hint: the checks failed on this robot; 'ism-robot design {given} --out designed.toml' designs gains "
            "for it and checks them in closed loop, then run with --config designed.toml")


def _write_json(path: Path, payload: dict) -> None:
    with atomic_open(path, "w") as handle:
        handle.write(strict_json(payload))


def cmd_compare(args) -> int:
    scenario = _scenario_from_args(args)
    out = _check_output(args.json, ".json")
    names = _strategy_names(args.strategies)
    check_memory(build(scenario), 1, _memory_limit(args))  # one full log at a time
    set_memory_limit(_memory_limit(args))
    report = run_comparison(scenario, names, observers=[TqdmProgress(enabled=not args.no_progress)],
                            engine=args.engine)
    if out is not None:  # before printing: a reader that leaves early (| head) must not cost the file
        _write_json(out, report)
    print(format_comparison(report))
    if getattr(args, "gains_from", None):
        print(f"gains (--robot {args.robot}): {args.gains_from}")
    hint = design_hint(args, scenario)
    if hint and any(entry["checks"]["failed"] for entry in report["strategies"].values()):
        print(hint)
    if out is not None:
        print(f"\nwrote {out}")
    return 0


def _were(n: int) -> str:
    return "was" if n == 1 else "were"


def cmd_run(args) -> int:
    scenario = _scenario_from_args(args)
    strategy_class(args.strategy)
    out = _check_output(args.out, ".npz")
    setup = build(scenario)
    check_memory(setup, limit_bytes=_memory_limit(args))  # the limit first: --max-memory may lift it
    check_savable(setup)
    try:
        result = simulate(setup, args.strategy.lower(), observers=[TqdmProgress(enabled=not args.no_progress)],
                          engine=args.engine, max_memory=_memory_limit(args))
    except SimulationError as exc:
        partial = getattr(exc, "partial", None)
        if partial is None:
            raise
        try:
            kept = partial.save(out.with_name(f"{out.stem}.partial.npz"), compress=args.compress)
        except InputError as refused:  # the samples before it do not make a valid result (too short a horizon, say)
            horizon = partial.scenario["horizon_s"]
            raise type(exc)(f"{exc}; the {counted(partial.n_samples, 'sample')} before it {_were(partial.n_samples)} "
                            "not kept: as a run of "
                            f"{horizon:.3g} s they are not a valid result ({refused})") from exc
        raise type(exc)(f"{exc}; the {counted(partial.n_samples, 'sample')} before it {_were(partial.n_samples)} saved "
                        f"to {kept}") from exc
    # Everything judged before the file is in place: after it only printing is left, so a Ctrl-C
    # that finds the file written finds the command done (the review: 0.5-0.9 s of summary after
    # the save, in which a signal gave exit 130 beside a whole file).
    summary = summarize(result)
    judged = judge(summary, result.scenario)
    hint = design_hint(args, scenario) if judged.failed else None
    with final_output():
        result.save(out, compress=args.compress)
    times = ", ".join(f"{t:.4f}" for t in summary.switch_times_s[:10])
    more = f", ... ({summary.n_switches} in all)" if summary.n_switches > 10 else ""
    shown = label(result.strategy)  # as compare and the figures call it
    print(f"{shown}: {result.n_samples} samples, wall {summary.wall_s:.2f} s, "
          f"{summary.n_switches} switch(es) at [{times or 'none'}{more}] s")
    for warning in warning_lines(judged, result.scenario, label=shown):
        print(f"warning: {warning}")
    if hint:  # (only if a check failed: a run too short to be judged failed nothing)
        print(hint)
    print(f"wrote {out}")
    return 0


def cmd_reproduce(args) -> int:
    from .comparison import PAPER_SCENARIOS
    from .report import check_folder, write_report

    scenario = _scenario_from_args(args)
    if scenario.name not in PAPER_SCENARIOS:
        raise InputError(f"reproduce compares with the paper's Table II: use a paper scenario "
                         f"({', '.join(PAPER_SCENARIOS)}), not '{scenario.name}'")
    out = check_folder(args.out)  # before the runs
    check_writable_folder(out.parent)
    check_memory(build(scenario), 3, _memory_limit(args))  # the report keeps the three runs
    set_memory_limit(_memory_limit(args))
    say = _stage(args)
    say(f"running Sw, Dec and Cen over {scenario.horizon_s:g} s (then the figures and the replay)")
    report = run_comparison(scenario, ("sw", "dec", "cen"), observers=[TqdmProgress(enabled=not args.no_progress)],
                            keep_results=True, engine=args.engine)
    results = report.pop("results")
    args.only = None
    table = _readings_table(args, memory_runs=6)  # (beside the three runs the report keeps)
    page = write_report(report, results, scenario, out, echo=say, readings=table)
    print(f"Table II: {fit.counts_line(report['table_ii_entries'])}")
    print(f"readings: {len(table['readings'])} run, best admissible: {table['best_admissible'] or 'none'}")
    print(f"wrote {page} (self-contained), {out / 'report.md'} and {out / 'report.json'}")
    return 0


def _readings_table(args, *, memory_runs: int = 3):
    """The readings table (:func:`ism_robot.readings.readings_table`) at the command's horizon
    and seed, each reading's runs checked against the memory limit first."""
    from . import readings

    names = None if not getattr(args, "only", None) else [n.strip() for n in args.only.split(",") if n.strip()]
    chosen = readings.select(names)  # unknown names refused before any run
    if not chosen:
        raise InputError(f"--only: no reading given in {args.only!r}; known: {', '.join(readings.BY_NAME)}")
    for r in chosen:
        check_memory(build(readings.scenario_of(r, horizon_s=args.horizon, seed=args.seed)), memory_runs,
                     _memory_limit(args))
    set_memory_limit(_memory_limit(args))
    return readings.readings_table(names, horizon_s=args.horizon, seed=args.seed, engine=args.engine,
                                   observers=[TqdmProgress(enabled=not args.no_progress)], echo=_stage(args))


def cmd_readings(args) -> int:
    from .readings import format_table

    out = _check_output(args.json, ".json")
    table = _readings_table(args)
    if out is not None:
        _write_json(out, table)
    print(format_table(table))
    if out is not None:
        print(f"\nwrote {out}")
    return 0


def cmd_scenario(args) -> int:
    scenario = config_mod.load(args.config) if args.config else Scenario()
    if args.check_gains:
        from .design import check_margin, gain_check

        check_margin(args.margin)

        check = gain_check(build(scenario), margin=args.margin)
        for mode, entry in check.items():
            print(f"{mode}: sup|h| along the reference = {[round(x, 4) for x in entry['sup_abs_h']]}")
            print(f"       K = {entry['K']}  K > sup|h|: {entry['ok']}")
            print(f"       (1 + {args.margin}) sup|h| = {[round(x, 4) for x in entry['K_suggested']]}")
        print("note: this tests the given K against the existence condition alone, along perfect tracking (no initial-"
              "error transient, no noise, no coupling of the joints' switching); 'ism-robot design' proposes K and "
              "verifies it in closed-loop runs: trust its verified design")
        return 0
    sys.stdout.write(config_mod.dumps(scenario))
    return 0


def cmd_replay(args) -> int:
    from .results import Result
    from .viz.browser import BrowserError
    from .viz.replay import VIDEO_FORMATS, ReplayOptions, serve_live, video_times, write_replay_html, write_replay_video

    if not (args.html or args.live or args.video or args.screenshot):
        raise InputError("replay needs --html OUT.html, --screenshot OUT.png, --video OUT.mp4|OUT.gif or --live")
    options = ReplayOptions(speed=args.speed, max_fps=args.fps, loop=args.repetitions)
    out = _check_output(args.html, ".html")
    shot = _check_output(args.screenshot, ".png")
    video = None
    if args.video is not None:
        video = Path(args.video)
        if video.suffix.lower() not in VIDEO_FORMATS:
            raise InputError(f"--video must end in {' or '.join(VIDEO_FORMATS)}: {video}")
        check_writable_file(video)
    result = Result.load(args.run)
    t_end = float(result["t"][-1])
    at = min(1.0, t_end) if args.at is None else args.at
    if not 0.0 <= at <= t_end:
        raise InputError(f"--at {at:g} s is outside the run (0 to {t_end:g} s of simulated time)")
    if video is not None:
        video_times(result, options, args.video_fps)  # its fps and frame count, before anything is written
    dirs = tuple(args.package_dir or ())
    try:
        if out is not None or shot is not None:
            import tempfile

            from .viz.browser import screenshots

            with tempfile.TemporaryDirectory(prefix="ism-replay-") as work:
                page = write_replay_html(result, out if out is not None else Path(work, "replay.html"), options,
                                         package_dirs=dirs)
                if out is not None:
                    print(f"wrote {out}", flush=True)
                if shot is not None:
                    screenshots(page, [at], [shot])
                    print(f"wrote {shot} (t = {at:g} s)")
        if video is not None:
            def progress(done, total):
                if sys.stderr.isatty():
                    sys.stderr.write(f"\r  video frame {done}/{total}")
                    sys.stderr.flush()

            write_replay_video(result, video, options, video_fps=args.video_fps, package_dirs=dirs,
                               on_frame=progress)
            if sys.stderr.isatty():
                sys.stderr.write("\n")
            print(f"wrote {video}")
    except BrowserError as exc:
        print(f"ism-robot: error: {exc}", file=sys.stderr)
        return 1
    if args.live:
        readout = None
        if sys.stdout.isatty():  # the time and mode, rewritten in place on the terminal
            from .viz.replay import MODE_NAMES

            def readout(t, mode):
                sys.stdout.write(f"\r  t = {t:6.2f} s   links: {MODE_NAMES[mode]}   ")
                sys.stdout.flush()

        serve_live(result, options, on_url=lambda line: print(line, flush=True), readout=readout, package_dirs=dirs)
        if readout is not None:
            print()
    return 0


def cmd_figures(args) -> int:
    from .results import Result
    from .viz.figures import check_formats, check_window, joint_indices, windowed, write_all

    formats = [f.strip().lower() for f in args.formats.split(",") if f.strip()]
    check_formats(formats)
    window = _numbers(args.window, "--window", float, 2) if args.window else None
    joints = _numbers(args.joints, "--joints", int) if args.joints else None
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out must be a folder, but it is an existing file: {out}")
    if not out.parent.is_dir():
        raise InputError(f"output folder's parent does not exist: {out.parent}")
    check_writable_folder(out if out.is_dir() else out.parent)
    if args.runs:
        results, files = {}, {}
        for path in args.runs:
            result = Result.load(path)
            shown = label(result.strategy)
            if shown in results:  # the figures key runs by strategy: a second one would replace the first
                raise InputError(f"--runs: {files[shown]} and {path} are both runs of strategy '{result.strategy}'; "
                                 "give one run per strategy")
            results[shown], files[shown] = result, path
    else:
        scenario = _scenario_from_args(args)
        names = _strategy_names(args.strategies)
        setup = build(scenario)
        joint_indices(setup.robot.nv, joints)  # before the runs
        check_window(window, 0.0, scenario.horizon_s)
        check_memory(setup, len(names), _memory_limit(args))  # the figures need every run at once
        _stage(args)(f"running {', '.join(labels(names).values())} over {scenario.horizon_s:g} s (then the figures)")
        results = {
            shown: simulate(setup, name, observers=[TqdmProgress(enabled=not args.no_progress)], engine=args.engine,
                            max_memory=_memory_limit(args))
            for name, shown in labels(names).items()
        }
    for result in results.values():  # a window or joint the runs do not have: refused before drawing
        joint_indices(result["q"].shape[1], joints)
        windowed(result, window)
    created = not out.exists()
    out.mkdir(exist_ok=True)
    try:
        # All the figures or none: written into a temporary folder inside out, moved in at the end.
        with atomic_files(out) as staging:
            written = [out / p.name for p in write_all(results, staging, formats=formats, window=window,
                                                       joints=joints, style=args.style, echo=_stage(args))]
    except BaseException:
        if created:
            with contextlib.suppress(OSError):
                out.rmdir()
        raise
    for path in written:
        print(f"wrote {path}")
    return 0


EXTRAS = {
    # command: (modules it imports, the extra that installs them), for every command the README shows
    "figures": (("matplotlib",), "viz"),
    "reproduce": (("matplotlib", "meshcat"), "viz"),
    "replay": (("meshcat",), "viz"),
    "sweep": (("pandas", "pyarrow", "matplotlib"), "campaigns"),
}
"""What each command needs beyond the core install, checked before any work
(:func:`check_extras`): a missing one would otherwise be a traceback after the simulations."""

OPTION_EXTRAS = {"screenshot": (("playwright",), "browser")}
"""The same for options: ``replay --screenshot`` drives Chromium through playwright."""


def missing_modules(modules) -> list[str]:
    """The modules of ``modules`` that cannot be imported here (without importing them)."""
    import importlib.util

    missing = []
    for name in modules:
        try:
            found = importlib.util.find_spec(name) is not None
        except (ImportError, ValueError):  # a module set to None in sys.modules, a broken package
            found = False
        if not found:
            missing.append(name)
    return missing


def check_extras(args) -> None:
    """Raise ``InputError`` naming the extra to install if the command (or an option it was
    given) needs a module that is not installed."""
    needs = [EXTRAS[args.command]] if args.command in EXTRAS else []
    needs += [need for option, need in OPTION_EXTRAS.items() if getattr(args, option, None)]
    for modules, extra in needs:
        missing = missing_modules(modules)
        if missing:
            raise InputError(f"ism-robot {args.command} needs {', '.join(missing)}: pip install 'ism_robot[{extra}]'")


def cmd_sweep(args) -> int:
    from .campaign import sweep

    out = Path(args.out) if args.out else Path(args.campaign).with_suffix("")
    if out.exists() and not out.is_dir():
        raise InputError(f"sweep output is a file, not a folder: {out}")
    probe = out if out.is_dir() else out.parent
    if probe.is_dir():  # (sweep creates missing parents)
        check_writable_folder(probe)
    path = sweep(args.campaign, out, scheduler=args.scheduler, threads=args.threads, progress=not args.no_progress,
                 echo=lambda line: print(line, flush=True), imports=args.imports)
    import pandas as pd

    from .campaign import diverged_runs

    print(f"wrote {path} and {path.parent / 'summary.png'}")
    ranking = path.parent / "ranking.csv"
    if ranking.is_file():
        top = pd.read_csv(ranking).head(5)
        print(f"\nclosest to the paper's Table II (distance = mean |log10(ours / paper)|), of {ranking}:")
        print(top.to_string(index=False, max_colwidth=60))
    diverged = diverged_runs(pd.read_parquet(path))
    for line in diverged:
        print(f"diverged: {shown(line, 400)}", file=sys.stderr)
    if diverged:
        print(f"ism-robot: {len(diverged)} run(s) of the campaign diverged; their rows in {path} are marked "
              "diverged (no metrics)", file=sys.stderr)
        return EXIT_DIVERGED
    return 0


BENCH_ELSEWHERE = ("the benchmarks live in the source checkout of ism_robot (its benchmarks/ folder), not in the "
                   "installed package: run 'ism-robot bench' or 'python -m benchmarks' from the checkout's root")
BENCH_HELP = f"""usage: ism-robot bench [OPTIONS]

Speed and memory against peer implementations, measured on this machine.

{BENCH_ELSEWHERE}; there, 'ism-robot bench --help' lists the options.
"""


def _benchmarks_main():
    """``benchmarks.run.main`` of a source checkout (the working directory's or this package's),
    or ``None`` when there is none to import."""
    import importlib

    for root in (Path.cwd(), Path(__file__).resolve().parents[2]):
        if (root / "benchmarks" / "run.py").is_file():
            sys.path.insert(0, str(root))
            break
    try:
        return importlib.import_module("benchmarks.run").main
    except ModuleNotFoundError as exc:
        if exc.name in ("benchmarks", "benchmarks.run"):  # no checkout here (or another 'benchmarks')
            return None
        # The checkout is there but a library its benchmarks measure against is not.
        raise InputError(f"the benchmarks need module '{exc.name}', which is not installed ({exc})") from exc


def cmd_bench(args: list[str]) -> int:
    """Delegate to ``benchmarks/`` of a source checkout (the peers are not part of the wheel)."""
    bench = _benchmarks_main()
    if bench is None:
        if "-h" in args or "--help" in args:  # the help works anywhere, and says where the benchmarks are
            sys.stdout.write(BENCH_HELP)
            return 0
        raise InputError(BENCH_ELSEWHERE)
    return bench(args)


def _design_command(args) -> int:
    """``design``'s arguments as elsewhere: --config FILE, --scenario NAME (--scenario FILE: deprecated)."""
    value = args.scenario
    if value is not None and (value.endswith(".toml") or Path(value).is_file()):
        # design's --scenario used to take the file that --config takes everywhere else.
        if args.config:
            raise InputError(f"design: --scenario {value} (a file, the deprecated spelling of --config) and "
                             f"--config {args.config} both name a scenario file; give --config only")
        print(f"ism-robot: warning: design --scenario FILE is deprecated; use --config {value}", file=sys.stderr)
        args.config, args.scenario = value, None
    if args.config and args.scenario:
        raise InputError(f"design: give --config {args.config} or --scenario {args.scenario}, not both")
    return cmd_design(args)


def _gains_to_design(base: Scenario, config: str | None) -> tuple[Scenario, set[str]]:
    """The scenario design starts from, and the modes whose K it designs from nothing.

    A scenario file for another robot that leaves ``modeN.K`` out keeps the paper's three
    gains; design replaces K anyway, so such a K is not the file's error: it becomes a
    placeholder of the robot's size (the joints' count that ``reference.q_start`` has, which
    :func:`~ism_robot.setup.build` checks first). A K the file sets is checked as given."""
    if not config:
        return base, set()
    from ._io import read_toml

    table = read_toml(config, "scenario file")
    n = len(base.reference.q_start)
    unset = {mode for mode in ("mode1", "mode2")
             if "K" not in (table.get(mode) if isinstance(table.get(mode), dict) else {})
             and len(getattr(base, mode).K) != n}
    if unset:
        base = config_mod.from_dict({mode: {"K": [1.0] * n} for mode in unset}, base=base)
    return base, unset


def cmd_design(args) -> int:
    """Propose gains from the model, check them in closed loop, print only a verified design.

    Exit 0 with the verified design (written with --out, its evidence in the file's header);
    exit 1 when no verified design was found (which check failed, joint and mode, is printed;
    nothing is written)."""
    from .design import apply_design, check_margin, verified_design, with_margin

    check_margin(args.margin)  # before the robot is loaded
    if args.config or args.scenario:
        base = _base_scenario(args)
        if args.robot:  # the file's scenario on another robot (its vectors must fit it)
            base = config_mod.from_dict({"robot": {"urdf": args.robot, "data": ""}}, base=base)
    elif args.robot:
        from .scenarios import for_robot

        base = for_robot(args.robot, margin=args.margin)
    else:
        base = Scenario()
    base, unset = _gains_to_design(base, args.config)
    out = _check_output(args.out, ".toml")
    setup = build(base)  # a scenario that does not fit its robot is refused before the message below
    print(f"ism-robot design: the model's proposal, then closed-loop runs of Sw, Dec and Cen over "
          f"{base.horizon_s:g} s (the scenario's horizon) to check it ...", file=sys.stderr, flush=True)
    result = verified_design(setup, margin=args.margin)
    proposed, designed, evidence = result.proposed, result.design, result.evidence

    def show(value):
        if isinstance(value, str):
            return value
        if isinstance(value, (list, tuple)):
            return "[" + ", ".join(f"{x:.4g}" for x in value) + "]"
        return f"{value:.4g}"

    keys = [("Mode-1 KP", "mode1_kp"), ("Mode-1 KD", "mode1_kd"), ("Mode-1 K", "mode1_K"), ("Mode-2 K", "mode2_K"),
            ("mu [s]", "mu_s"), ("dwell [s]", "dwell_s"), ("T_max", "t_max"), ("A_min", "a_min")]
    old = {"mode1_kp": base.mode1.kp, "mode1_kd": base.mode1.kd,
           "mode1_K": "not set" if "mode1" in unset else base.mode1.K,
           "mode2_K": "not set" if "mode2" in unset else base.mode2.K,
           "mu_s": (base.mode1.mu_s, base.mode2.mu_s), "dwell_s": base.switching.dwell_s,
           "t_max": base.switching.t_max, "a_min": base.switching.a_min}

    def by_key(d):  # a design's values of the table's rows
        return {key: getattr(d, key) for _, key in keys}

    columns = [("scenario", old), ("model's proposal", by_key(proposed))]
    if result.verified:
        columns.append(("designed (verified)", by_key(designed)))
    cells = [[show(col[key]) for _, col in columns] for _, key in keys]
    widths = [max(len(title), *(len(row[i]) for row in cells)) for i, (title, _) in enumerate(columns)]
    print(f"{'':12}" + "  ".join(f"{title:>{w}}" for (title, _), w in zip(columns, widths)))
    for (name, _), row in zip(keys, cells):
        print(f"{name:12}" + "  ".join(f"{cell:>{w}}" for cell, w in zip(row, widths)))
    sup = proposed.sup_abs_h
    margin = args.margin
    print(f"\nsup|h| along perfect tracking: mode1 {show(sup['mode1'])}, mode2 {show(sup['mode2'])}")
    print(f"(1 + {margin:g}) sup|h|: mode1 {show(with_margin(sup['mode1'], margin).tolist())}, "
          f"mode2 {show(with_margin(sup['mode2'], margin).tolist())}")
    print("  (what 'ism-robot scenario --check-gains' suggests: the existence condition alone, along perfect "
          "tracking; the design's K is above it where the joints' coupling (Mode 1) or the closed loop needs more)")
    print(f"Mode-1 coupling of the joints' switching (spectral radius, < 1 guarantees sliding): "
          f"{proposed.mode1_coupling:.3g}")
    print(f"index along perfect tracking: mode1 {show(proposed.index_range['mode1'])}, "
          f"mode2 {show(proposed.index_range['mode2'])}; toggle-free along perfect tracking: "
          f"{proposed.toggle_free_along_reference} (a closed loop can still toggle: checked below)")
    if proposed.mode2_h_is_reference_acceleration:
        same = max(sup["mode2"]) - min(sup["mode2"]) <= 1e-6 * max(max(sup["mode2"]), 1e-12)
        print("note: the controller model is the plant's here (no mass error, no friction to scale), so h_cen along "
              "perfect tracking is ddq_ref itself" + ("; every joint makes the same move in the same time, hence "
                                                     "the same sup|h_cen| (and h_cen,RMS) on every joint" if same
                                                     else ""))
    horizon = f"{evidence['horizon_s']:g} s" + ("" if evidence["full_horizon"] else " (shorter than the scenario's)")
    print()
    for i, r in enumerate(result.rounds, 1):
        status = "passed" if not r["failures"] else f"failed ({len(r['failures'])} check(s))"
        print(f"closed-loop check {i} (Sw, Dec, Cen over {horizon}): {status}")
        for failure in r["failures"]:
            print(f"    {failure['text']}")
        for change in r["changes"]:
            print(f"  repair: {change}")
    for name, run in evidence["strategies"].items():
        if "diverged" in run:
            continue
        ratios = "; ".join(f"{m} [" + ", ".join(f"{x:.2g}" for x in r) + "]"
                           for m, r in run["sigma_band_ratio"].items() if r is not None)
        print(f"  {name}: {run['switches']} switch(es), {run['toggles']} toggle(s), Mode 1 share "
              f"{100 * run['mode1_share']:.1f} %; max |Sigma| / band after {evidence['reaching_s']:g} s: "
              f"{ratios or 'none judged (no sample after it)'}")
    if not result.verified:
        why = {"no_rule": "no repair rule covers what failed",
               "max_repairs": f"still failing after {len(result.rounds) - 1} repair round(s)",
               "no_data": f"not verified: no sample after the reaching phase ({evidence['reaching_s']:g} s) in a "
                          f"{evidence['horizon_s']:g}-s check; give a longer horizon or a shorter checks.reaching_s"
               }[result.stopped]
        print(f"\nno verified design found ({why}); the gains tried are not a design"
              + (", nothing written" if out is not None else ""))
        if not proposed.mode1_sliding_guaranteed and any(f.get("mode") == "mode1" for f in evidence["failures"]):
            print(f"the joints' switching in Mode 1 couples more than it acts on this arm (spectral radius "
                  f"{proposed.mode1_coupling:.3g} >= 1): no constant K is guaranteed to keep Mode 1 sliding")
        print(f"ism-robot: no verified design: {'; '.join(f['text'] for f in evidence['failures'])}", file=sys.stderr)
        return EXIT_DIVERGED  # 1: the closed loop failed its checks
    sw = evidence["strategies"].get("Sw")
    if sw and "diverged" not in sw and sw["switches"] == 0:  # verified, but not as a switched scheme
        print(f"note: Sw did not switch in the check: it ran in Mode {1 if sw['mode1_share'] == 1 else 2} "
              "throughout, so the switching rule itself was not exercised on this motion")
    print(f"\nguarantee: {result.guarantee}")
    if out is not None:
        header = [f"# designed by ism-robot design (margin {margin:g}); {result.guarantee}"]
        header += [f"# repair: {change}" for r in result.rounds for change in r["changes"]]
        for name, run in evidence["strategies"].items():
            header.append(f"# closed loop {name}: {run['switches']} switch(es), {run['toggles']} toggle(s), max |Sigma| "
                          f"/ band " + ", ".join(f"{m} {max(r):.3g}" for m, r in run["sigma_band_ratio"].items()
                                                 if r is not None))
        with atomic_open(out, "w") as handle:
            handle.write("\n".join(header) + "\n" + config_mod.dumps(apply_design(base, designed)))
        print(f"wrote {out}")
    return 0


def _search_budget(args) -> dict:
    """The optimizer's budget from --generations, --population, --search-seed, --threads (checked
    before any work, as :class:`ism_robot.optimize.Search` does)."""
    from .optimize import check_budget

    check_budget(args.generations, args.population, args.search_seed, args.threads)
    return {"generations": args.generations, "population": args.population, "seed": args.search_seed,
            "threads": args.threads}


def _search_scenario(args) -> Scenario:
    scenario = _scenario_from_args(args)
    if args.robot and args.config:  # the file's scenario on another robot, as design takes it
        scenario = config_mod.from_dict({"robot": {"urdf": args.robot, "data": ""}}, base=scenario)
    build(scenario)  # a scenario that does not fit its robot is refused before any run
    return scenario


def _write_searched(out: Path, outcome, header: list[str]) -> None:
    """The best candidate's scenario as TOML, its search in the header (atomic)."""
    lines = [f"# {line}" for line in header]
    lines += [f"# {key} = {value:.6g}" for key, value in outcome.values.items()]
    with atomic_open(out, "w") as handle:
        handle.write("\n".join(lines) + "\n" + config_mod.dumps(outcome.scenario))


def cmd_fit(args) -> int:
    """The paper's unpublished settings fitted to 20 Table II entries, scored on the other 10."""
    from . import optimize
    from .comparison import PAPER_SCENARIOS

    budget = _search_budget(args)
    out = _check_output(args.out, ".toml")
    scenario = _search_scenario(args)
    if scenario.name not in PAPER_SCENARIOS:
        raise InputError(f"fit compares with the paper's Table II: use a paper scenario or a reading of it "
                         f"(name {' or '.join(PAPER_SCENARIOS)}), not '{scenario.name}'")
    search = optimize.Search(optimize.FIT_PARAMETERS, ("sw", "dec", "cen"), budget["generations"],
                             budget["population"], budget["seed"], budget["threads"])
    print(f"ism-robot fit: differential evolution over {len(search.parameters)} settings, at most "
          f"{search.evaluations} candidates x Sw, Dec, Cen over {scenario.horizon_s:g} s ...", file=sys.stderr,
          flush=True)
    outcome = optimize.minimize(scenario, search, optimize.table_ii_cost,
                                echo=None if args.no_progress else lambda line: print(line, file=sys.stderr))
    d = outcome.detail
    print(f"optimizer: cost {outcome.cost:.4g} after {outcome.evaluations} evaluations in {outcome.generations} "
          f"generation(s) ({outcome.message})")
    for key, value in outcome.values.items():
        print(f"  {key} = {value:.4g}")

    def shown(distance):
        return "undetermined" if distance is None else f"{distance:.3f}"

    for what, key in (("fitted on", "fitted"), ("scored on (held out)", "held_out"), ("all", "all")):
        c = d[f"counts_{key}"]
        print(f"Table II {what}: {c['entries']} entries, distance {shown(d[f'distance_{key}'])}, "
              f"{c['within_2x']} within 2x, {c['within_3x']} within 3x")
    failed = d["failed_checks"]
    print("checks: " + ("every run admissible" if not failed else "NOT admissible: " + "; ".join(failed)))
    if out is not None:
        _write_searched(out, outcome, [
            f"fitted by ism-robot fit: cost {outcome.cost:.4g}, {outcome.evaluations} evaluations; distance "
            f"fitted {shown(d['distance_fitted'])} (20 entries), held out {shown(d['distance_held_out'])} (10)"])
        print(f"wrote {out}")
    return 0 if not failed else EXIT_DIVERGED


def cmd_tune(args) -> int:
    """Gains and thresholds for a robot and scenario against the stated cost (optimize.tuning_cost)."""
    from . import optimize

    budget = _search_budget(args)
    out = _check_output(args.out, ".toml")
    scenario = _search_scenario(args)
    strategies = _strategy_names(args.strategies)
    if "sw" not in strategies:
        raise InputError("tune judges the switched strategy: its --strategies must include 'sw'")
    weights = {"tracking": args.tracking_weight, "torque": args.torque_weight, "chattering": args.chattering_weight}
    optimize.check_weights(weights)
    if args.start == "design":
        from .design import apply_design, verified_design

        print("ism-robot tune: looking for a verified design to start from (ism-robot design) ...", file=sys.stderr,
              flush=True)
        designed = verified_design(build(scenario))
        if designed.verified:
            scenario = apply_design(scenario, designed.design)
            print("start: the verified design (its closed-loop check passed)")
        else:
            print(f"start: the scenario's own gains (design found no verified design: {designed.stopped})")
    else:
        print("start: the scenario's own gains")
    params = optimize.tune_parameters(scenario)
    evaluations = optimize.Search(params, tuple(strategies), budget["generations"], budget["population"]).evaluations
    print(f"ism-robot tune: differential evolution over {', '.join(p.key for p in params)}; at most {evaluations} "
          f"candidates x {', '.join(strategies)} over {scenario.horizon_s:g} s ...", file=sys.stderr, flush=True)
    outcome = optimize.tune(scenario, strategies=strategies, weights=weights,
                            echo=None if args.no_progress else lambda line: print(line, file=sys.stderr), **budget)
    d = outcome.detail
    terms = d["terms"]
    print(f"optimizer: cost {outcome.cost:.4g} after {outcome.evaluations} evaluations in {outcome.generations} "
          f"generation(s) ({outcome.message})")
    print(f"  cost = J / (1 + J) + penalty {d['penalty']:.4g} of the failed checks; "
          f"J = {d['J']:.4g} = {weights['tracking']:g} x tracking {terms['tracking']:.4g} + {weights['torque']:g} x "
          f"torque {terms['torque']:.4g} + {weights['chattering']:g} x chattering {terms['chattering']:.4g}")
    for key, value in outcome.values.items():
        print(f"  {key} = {value:.4g}")
    failed = d["failed_checks"]
    print(f"Sw: {d['switches']} switch(es); checks: "
          + ("sliding kept, no toggling, estimators within their limit in every run" if not failed
             else "NOT admissible: " + "; ".join(failed)))
    _write_searched(out, outcome, [
        f"tuned by ism-robot tune: cost {outcome.cost:.4g} after {outcome.evaluations} evaluations "
        f"(tracking {terms['tracking']:.4g}, torque {terms['torque']:.4g}, chattering {terms['chattering']:.4g}); "
        + ("every run admissible" if not failed else "NOT admissible: " + "; ".join(failed))])
    print(f"wrote {out} (ism-robot compare --config {out})")
    return 0 if not failed else EXIT_DIVERGED


def cmd_strategies(args) -> int:
    names = available()
    width = max(map(len, names), default=0)
    for name in names:
        cls = strategy_class(name)
        # A plug-in's class may have no docstring of its own: then say where it comes from.
        lines = (cls.__doc__ or "").strip().splitlines()
        print(f"{name:{width}} {lines[0] if lines else f'({cls.__module__}.{cls.__qualname__})'}")
    return 0


def _robots_help() -> str:
    from .robot import available_robots

    return (f"a bundled robot ({', '.join(available_robots())}) or the path of any fixed-base URDF (PATH.urdf), "
            "or of a robot data file that names one (PATH.toml)")


ROBOTS_HELP = _robots_help()


class _Parser(argparse.ArgumentParser):
    """argparse with our one-line errors: ``ism-robot: error: argument --threads: ...`` and exit
    code 2, in place of its usage lines (``COMMAND --help`` shows those)."""

    def error(self, message: str):
        self.exit(EXIT_BAD_INPUT, f"ism-robot: error: {shown(message, 300)} ('{self.prog} --help' lists the options)\n")


def _add_import_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--import", dest="imports", action="append", default=[], metavar="MODULE",
                   help="import this module first (a dotted name on the Python path, or the path of a .py file), so "
                        "that the strategies it registers can be named; repeatable")


def _add_scenario_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE.toml", help="scenario file (keys it omits keep the paper's values)")
    from .scenarios import LIBRARY

    p.add_argument("--scenario", metavar="NAME", help=f"a named scenario: {', '.join(LIBRARY)} (fast:K for K times "
                                                      "faster)")
    p.add_argument("--robot", metavar="NAME|PATH", help=f"a move of another robot with designed gains: {ROBOTS_HELP}")
    p.add_argument("--horizon", type=float, metavar="S", help="override horizon_s")
    p.add_argument("--sample-time", type=float, metavar="S", help="override sample_time_s")
    p.add_argument("--seed", type=int, help="override seed")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--max-memory", type=float, metavar="GB",
                   help="memory the full logs of the runs may take (default: 4 GB, or half the available memory if "
                        "less); a longer run is refused before it starts")
    p.add_argument("--engine", choices=["reference", "fast"], default="fast",
                   help="fast: the loop compiled with numba (default; a strategy it does not implement runs on the "
                        "reference engine, and says so); reference: Python + Pinocchio, step by step, and it measures "
                        "the controller's time per step")
    _add_import_option(p)  # a scenario may name a plug-in's components


def make_parser() -> argparse.ArgumentParser:
    """The argument parser of ``ism-robot``."""
    from . import __version__

    parser = _Parser(prog="ism-robot", description=__doc__.splitlines()[0],
                     epilog=f"Robots: --robot takes {ROBOTS_HELP}. 'ism-robot COMMAND --help' for a command's options.")
    parser.add_argument("--version", action="version", version=f"ism-robot {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("compare", help="the paper's comparison: Sw, Dec, Cen and Table II side by side")
    _add_scenario_options(p)
    p.add_argument("--strategies", default="sw,dec,cen", help="comma-separated registry names (default sw,dec,cen)")
    p.add_argument("--json", metavar="PATH", help="also write the numbers as JSON")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("reproduce", help="the reproduction report: one self-contained HTML page (and Markdown) "
                                         "with settings and sources, Table II entry by entry, figures, replay")
    _add_scenario_options(p)
    p.add_argument("--out", required=True, metavar="DIR", help="folder to create (must not exist or be empty)")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("readings", help="Table II under each reading of the paper (saturation, gravity feed-forward, "
                                        "the plain RMS index, ...): counts, distance, admissible, source")
    from .readings import BY_NAME

    p.add_argument("--only", metavar="NAME,...", help=f"only these readings (default: all): {', '.join(BY_NAME)}")
    p.add_argument("--horizon", type=float, metavar="S", help="override every reading's horizon_s (default 10)")
    p.add_argument("--seed", type=int, help="override every reading's seed")
    p.add_argument("--json", metavar="PATH", help="also write the table as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--max-memory", type=float, metavar="GB", help="memory the full logs of one reading's runs may take")
    p.add_argument("--engine", choices=["reference", "fast"], default="fast", help="fast (default) or reference")
    p.set_defaults(func=cmd_readings)

    p = sub.add_parser("run", help="one run, saved as a result file (.npz)")
    _add_scenario_options(p)
    p.add_argument("--strategy", required=True, help="registry name (ism-robot strategies lists them)")
    p.add_argument("--out", required=True, metavar="PATH.npz", help="result file to write")
    p.add_argument("--compress", action="store_true",
                   help="deflate the file: about a third smaller, about ten times slower to write")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("scenario", help="print the default (or a given) scenario as TOML, or check its gains")
    p.add_argument("--dump", action="store_true", help="print the scenario as TOML (the default action)")
    p.add_argument("--config", metavar="FILE.toml", help="scenario file to start from")
    p.add_argument("--check-gains", action="store_true", help="sup|h| along the reference against K, per mode")
    p.add_argument("--margin", type=float, default=0.3, help="margin of the suggested K (default 0.3)")
    _add_import_option(p)
    p.set_defaults(func=cmd_scenario)

    p = sub.add_parser("replay", help="watch a saved run in the browser (meshcat), or write a screenshot or video of it")
    p.add_argument("run", metavar="RUN.npz", help="a result file from 'ism-robot run'")
    p.add_argument("--html", metavar="OUT.html",
                   help="write one self-contained HTML file (no server, no network), with a time slider and play/pause")
    p.add_argument("--live", action="store_true",
                   help="serve on a private meshcat server at 127.0.0.1 (the printed address carries its access "
                        "token) and play it, links coloured by mode, until Ctrl-C")
    p.add_argument("--speed", type=float, default=1.0, help="playback speed (1 = real time)")
    p.add_argument("--fps", type=float, default=60.0, help="keyframes per second of simulated time (at most 60)")
    p.add_argument("--repetitions", type=int, default=1, help="times the --html animation plays (--live repeats)")
    p.add_argument("--screenshot", metavar="PNG", help="take a screenshot in headless Chromium at --at")
    p.add_argument("--at", type=float, metavar="S",
                   help="simulated time of the screenshot, s (default 1, or the run's end if sooner)")
    p.add_argument("--video", metavar="OUT.mp4",
                   help="render the replay in headless Chromium into a video: .mp4 (H.264) or .gif")
    p.add_argument("--video-fps", type=float, default=25.0, metavar="FPS",
                   help="video frames per second of video (default 25); the run plays at --speed")
    p.add_argument("--package-dir", action="append", metavar="DIR",
                   help="a folder holding the URDF's package://NAME/ meshes (NAME/ inside it); repeatable, "
                        "looked in before the robot data file's package_dirs and the folders above the URDF")
    p.add_argument("--no-progress", action="store_true", help="no progress output (a first run's compile note)")
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("figures", help="the paper's figures (PNG and SVG), from saved runs or a new comparison")
    _add_scenario_options(p)
    p.add_argument("--out", required=True, metavar="DIR", help="folder to write into (created if missing)")
    p.add_argument("--runs", nargs="+", metavar="RUN.npz", help="saved runs to plot instead of running the comparison")
    p.add_argument("--formats", default="png,svg", help="comma-separated file formats (png, svg, pdf; default png,svg)")
    p.add_argument("--strategies", default="sw,dec,cen", help="comma-separated registry names (default sw,dec,cen)")
    p.add_argument("--window", metavar="T0,T1", help="only this stretch of simulated time, in s (e.g. 0,0.5)")
    p.add_argument("--joints", metavar="J,...", help="only these joints, numbered from 1 (e.g. 1,3)")
    p.add_argument("--style", choices=["screen", "paper"], default="screen",
                   help="screen (default) or paper: a two-column paper's text width, print-sized fonts, 300 dpi")
    p.set_defaults(func=cmd_figures)

    p = sub.add_parser("sweep", help="a campaign over scenario parameters: one Parquet table, resumable")
    p.add_argument("campaign", metavar="CAMPAIGN.toml")
    p.add_argument("--out", metavar="DIR", help="output folder (default: the campaign file's name without .toml)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run the chunks on this Dask scheduler's workers")
    p.add_argument("--threads", type=int, help="threads of the batched engine per chunk (a positive integer; "
                                               "default: the cores of the machine running the chunk)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_import_option(p)
    p.set_defaults(func=cmd_sweep)

    # Listed for the help text; main() hands its arguments to the benchmarks untouched.
    sub.add_parser("bench", help="speed and memory against peer implementations (python -m benchmarks --help)")

    p = sub.add_parser("design", help="gains, mu and thresholds designed from the model; writes a scenario TOML")
    # --config FILE and --scenario NAME as in compare, run, figures and reproduce.
    p.add_argument("--config", metavar="FILE.toml", help="scenario file to design for (keys it omits keep the "
                                                         "paper's values; default: the paper's scenario)")
    from .scenarios import LIBRARY

    p.add_argument("--scenario", metavar="NAME", help=f"a named scenario to design for: {', '.join(LIBRARY)} (fast:K "
                                                      "for K times faster); a FILE.toml here is the deprecated "
                                                      "spelling of --config FILE.toml")
    p.add_argument("--robot", metavar="NAME|PATH", help=f"design a move of this robot: {ROBOTS_HELP}")
    p.add_argument("--margin", type=float, default=0.3, help="K = (1 + margin) sup|h| (default 0.3)")
    p.add_argument("--out", metavar="FILE.toml", help="write the designed scenario")
    p.add_argument("--no-progress", action="store_true", help="no progress output (a first run's compile note)")
    _add_import_option(p)
    p.set_defaults(func=_design_command)

    def add_budget(p, generations: int, population: int) -> None:
        p.add_argument("--generations", type=int, default=generations,
                       help=f"differential evolution's generations after the first (default {generations})")
        p.add_argument("--population", type=int, default=population,
                       help=f"candidates per searched parameter and generation (default {population})")
        p.add_argument("--search-seed", type=int, default=0, help="the optimizer's seed (default 0)")
        p.add_argument("--threads", type=int, help="threads of the batched engine (default: every core)")

    p = sub.add_parser("fit", help="the paper's unpublished settings fitted to Table II (20 entries; scored on 10)")
    _add_scenario_options(p)
    add_budget(p, 6, 5)
    p.add_argument("--out", metavar="FILE.toml", help="write the fitted scenario")
    p.set_defaults(func=cmd_fit)

    p = sub.add_parser("tune", help="gains and thresholds for a robot and scenario against a stated cost; writes TOML")
    _add_scenario_options(p)
    add_budget(p, 8, 6)
    p.add_argument("--strategies", default="sw,dec,cen", help="runs whose checks each candidate must pass (default "
                                                              "sw,dec,cen; the cost is Sw's)")
    p.add_argument("--tracking-weight", type=float, default=1.0, help="weight of mean e_RMS / travel (default 1)")
    p.add_argument("--torque-weight", type=float, default=1.0, help="weight of mean tau_RMS / limit (default 1)")
    p.add_argument("--chattering-weight", type=float, default=1.0,
                   help="weight of mean TV(tau) per s / (100 Hz x limit) (default 1)")
    p.add_argument("--start", choices=["design", "scenario"], default="design",
                   help="the first candidate: the verified design of the scenario (default; its own gains where "
                        "design verifies none) or the scenario's own gains")
    p.add_argument("--out", required=True, metavar="FILE.toml", help="the tuned scenario, for compare --config")
    p.set_defaults(func=cmd_tune)

    p = sub.add_parser("strategies", help="list the registered strategies (the installed plug-ins' included)")
    _add_import_option(p)
    p.set_defaults(func=cmd_strategies)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    with warnings.catch_warnings():  # puts warnings.showwarning back for a caller in the same process
        default = warnings.showwarning

        def show(message, category, *rest, **kwargs):
            # Ours (a skipped plug-in, a strategy the fast engine cannot run) as one line, with no
            # source path, which would point into the package; other warnings as Python shows them.
            if issubclass(category, (PluginWarning, EngineFallbackWarning)):
                print(f"ism-robot: warning: {message}", file=sys.stderr)
            elif issubclass(category, RuntimeWarning):  # numpy's overflow and invalid-value warnings
                print(f"ism-robot: warning: {shown(str(message), 300)} (numbers overflowed or were not "
                      "defined in the computation; results may hold inf or NaN)", file=sys.stderr)
            else:
                default(message, category, *rest, **kwargs)

        warnings.showwarning = show
        if "stdout" in _reopen_closed_standard_streams():
            # Not silent: the table or the summary a command prints is its output.
            print("ism-robot: note: stdout is closed (>&-); what this command prints there is discarded",
                  file=sys.stderr)
        previous = {number: signal.getsignal(number) for number in (signal.SIGINT, signal.SIGTERM)}
        if threading.current_thread() is threading.main_thread():  # (signals reach only the main thread)
            signal.signal(signal.SIGTERM, _terminate)
        final_output_placed(forget=True)
        try:
            return _main(sys.argv[1:] if argv is None else list(argv))
        finally:
            # Put back for a caller in this process; the console script whose result is in place
            # keeps ignoring them to its exit (its interpreter's shutdown takes a tenth of a second).
            if threading.current_thread() is threading.main_thread() and not (
                    argv is None and final_output_placed()):
                for number, handler in previous.items():
                    signal.signal(number, handler)



def _terminate(signum, frame):
    raise Terminated()


def _reopen_closed_standard_streams() -> set[str]:
    """Point a closed stdin, stdout or stderr (``>&-``) at the null device; returns the names of
    those it reopened.

    Otherwise the next file opened would get its descriptor, and what is printed, by us or by a
    library's native code, would land in it (a result file, say). What is printed is discarded,
    as with a closed pipe.
    """
    reopened = set()
    for fd, name in ((0, "stdin"), (1, "stdout"), (2, "stderr")):
        try:
            os.fstat(fd)
        except OSError:
            null = os.open(os.devnull, os.O_RDONLY if fd == 0 else os.O_WRONLY)
            if null != fd:  # the lowest free descriptor is taken: fd, if the lower ones are open
                os.dup2(null, fd)
                os.close(null)
            setattr(sys, name, open(fd, "r" if fd == 0 else "w", closefd=False))
            reopened.add(name)
    return reopened


class _WatchedStream:
    """A text stream that remembers whether a write or flush of it failed (to tell, after an
    ``OSError`` without a file name, that it was stdout's)."""

    def __init__(self, stream):
        self._stream, self.failed = stream, False

    def _watched(self, method, *args):
        try:
            return method(*args)
        except OSError:
            self.failed = True
            raise

    def write(self, text):
        return self._watched(self._stream.write, text)

    def flush(self):
        return self._watched(self._stream.flush)

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _say_interrupted(exc: BaseException | None = None) -> int:
    """Print the one line of a Ctrl-C or a SIGTERM (``exc`` a :class:`Terminated`) and return
    its exit code; on a terminal it first clears the line, where a progress bar may be drawn
    (an interrupted bar is not closed)."""
    clear = "\r\x1b[K" if sys.stderr.isatty() else ""
    terminated = isinstance(exc, Terminated)
    print(f"{clear}ism-robot: {'terminated' if terminated else 'interrupted'}", file=sys.stderr)
    return EXIT_TERMINATED if terminated else EXIT_INTERRUPTED


def compile_takes() -> str:
    """How long a first run compiles, by ``python -m benchmarks``' "first run after a fresh
    install" on an idle 2-core machine: with the driver compiled with the package
    (:mod:`ism_robot.kernels.aot`) the robot's dynamics and the components are left (2-12 s a
    robot), without it the driver too (44 s for the driver alone here, a first compare about a
    minute)."""
    from .kernels import driver

    if driver.AHEAD_OF_TIME:
        return "a few seconds on an idle 2-core machine for each new robot"
    return ("about a minute on an idle 2-core machine (the driver was not compiled with the package: "
            f"{driver.NOT_AHEAD_OF_TIME_BECAUSE}), plus a few seconds for each new robot")


def _say_compiling_once():
    """A listener of :mod:`ism_robot.kernels.compiling` that prints one line, the first time."""
    said = []

    def say(what: str) -> None:
        # On a terminal and in a log alike (but not with --no-progress): a first run is otherwise
        # silent for tens of seconds.
        if not said:
            said.append(what)
            print(f"ism-robot: compiling the simulation code for this machine, {compile_takes()} (first run only; "
                  "later runs load it from the cache)", file=sys.stderr, flush=True)

    return say


PATH_OPTIONS = ("out", "config", "json", "run", "runs", "campaign", "imports", "html", "screenshot", "video",
                "package_dir", "robot")
"""The arguments that name files or folders (``dest`` names), checked by :func:`_refuse_unusable_paths`."""


def _refuse_unusable_paths(args) -> None:
    """Refuse, before any work, a path argument no file can be at (a name too long, a loop of
    links, a link to nothing: :func:`~ism_robot._io.usable_name`), which would otherwise end in an
    ``OSError`` deep in the command (or after its runs)."""
    from ._io import usable_name

    for key in PATH_OPTIONS:
        value = getattr(args, key, None)
        for path in (value if isinstance(value, list) else [value]):
            if isinstance(path, str) and path:
                usable_name(path, {"run": "run", "campaign": "campaign", "imports": "--import"}.get(
                    key, "--" + key.replace("_", "-")))


def _refuse_empty_values(args) -> None:
    """Refuse an option given as an empty string (``--robot ''``), which would otherwise read as
    not given at all (the paper's robot) and run something the user did not ask for."""
    for key, value in vars(args).items():
        if isinstance(value, str) and not value.strip():
            raise InputError(f"{'--' + key.replace('_', '-') if key not in ('run', 'campaign') else key} is empty")


def _main(argv: list[str]) -> int:
    parser = make_parser()
    given_stdout = sys.stdout
    sys.stdout = _WatchedStream(given_stdout)
    say_compiling = _say_compiling_once()
    listening = False
    args = None
    try:
        if argv[:1] == ["bench"]:
            return cmd_bench(argv[1:])
        args = parser.parse_args(argv)
        _refuse_empty_values(args)
        _refuse_unusable_paths(args)
        from .kernels._cache import check_configured_folders

        check_configured_folders()  # before a run compiles everything again without a word
        if not getattr(args, "no_progress", False):  # --no-progress: the results alone, even on a first run
            compiling.add_listener(say_compiling)
            listening = True
        check_extras(args)  # before any work: a missing library is one line, not a traceback after the runs
        if getattr(args, "imports", None):  # before any name is resolved; absolute paths, for Dask workers
            args.imports = import_strategy_modules(args.imports)
        code = args.func(args)
        sys.stdout.flush()  # a closed pipe shows up here, where it is handled, not at exit
        return code
    except InputError as exc:
        print(f"ism-robot: error: {_from_config_file(args, exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except SimulationError as exc:
        print(f"ism-robot: simulation failed: {exc}", file=sys.stderr)
        return EXIT_DIVERGED
    except ComponentError as exc:
        print(f"ism-robot: run stopped: {exc}", file=sys.stderr)
        return EXIT_DIVERGED
    except KeyboardInterrupt as exc:
        # Output files are written atomically, so an interrupted command leaves none half-written.
        return _say_interrupted(exc)
    except SystemError as exc:
        # Ctrl-C while a compiled kernel runs from Python: the interpreter reports the pending
        # KeyboardInterrupt as the cause of "returned a result with an exception set".
        if not isinstance(exc.__cause__, KeyboardInterrupt):
            raise
        return _say_interrupted(exc.__cause__)
    except BrokenPipeError:
        # https://docs.python.org/3/library/signal.html#note-on-sigpipe: point stdout at devnull so
        # that the interpreter's final flush does not raise (and print) the same error again.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except OSError as exc:  # after BrokenPipeError, itself an OSError
        if exc.errno not in WRITE_ERRNOS:
            raise
        if exc.filename is None and getattr(sys.stdout, "failed", False):
            # What we print failed (stdout is a full disk, say); files written before are whole.
            with contextlib.suppress(OSError):  # drop the rest: the interpreter's final flush would fail again
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, sys.stdout.fileno())
            print(f"ism-robot: error: could not write to standard output: {exc.strerror or exc} (files it "
                  "names as written were written whole)", file=sys.stderr)
            return EXIT_BAD_INPUT
        # A full or read-only disk met outside the result writers (a library's cache, say).
        where = f" {exc.filename}" if exc.filename else ""
        print(f"ism-robot: error: could not write{where}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        if listening:
            compiling.remove_listener(say_compiling)
        sys.stdout = given_stdout


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
