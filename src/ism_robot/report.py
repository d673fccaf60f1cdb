"""The reproduction report: one self-contained HTML page and its Markdown twin.

:func:`settings` lists every setting of the scenario with its source (the paper, the identified
model, fitted to Table II, or our choice); :func:`write_report` runs nothing itself: it takes a
comparison (:func:`ism_robot.comparison.run_comparison` with ``keep_results=True``) and, if
given, the readings table (:func:`ism_robot.readings.readings_table`), and writes

- ``report.html``: the settings, Table II entry by entry (ratios, marks, reasons), the readings
  of the paper (counts, distance, admissible, what each changes and its source), Figs. 2-4 and
  the estimator figure as embedded PNG, the replay of the switched run embedded (an iframe
  ``srcdoc``: no server, no network), and the deviations;
- ``report.md``: the same text, with the figures beside it in ``images/`` and the replay as
  ``replay.html``;
- ``report.json``: the comparison's numbers (and the readings table under ``readings``).

The folder is built beside its final name and renamed into place, so a failed report leaves
nothing behind.
"""

from __future__ import annotations

import base64
import html
import json
import os
import shutil
import tempfile
from pathlib import Path

from . import config as config_mod
from . import fit, paper
from ._io import strict_json
from .errors import InputError

PAPER, MODEL, FITTED, OURS = "paper", "identified model", "fitted to Table II", "our choice"

# Where each scenario key's default comes from. Fitted keys: examples/fit_table_ii.toml.
SOURCES = {
    "sample_time_s": (PAPER, "Section V: T = 5e-5 s"),
    "horizon_s": (OURS, "not stated in the paper; 10 s covers the motion (ends at 6.7 s) and the settling"),
    "seed": (OURS, "the noise's seed"),
    "initial.q": (PAPER, "Section V: q(0) = [pi/15, 0, pi/2]"),
    "initial.dq": (PAPER, "Section V: at rest"),
    "reference.q_start": (PAPER, "Section V"),
    "reference.q_end": (PAPER, "Section V"),
    "reference.t_end": (PAPER, "Section V"),
    "reference.cruise_speed": (PAPER, "Section V"),
    "noise.q_std": (FITTED, "the paper injects noise but gives no figures"),
    "noise.dq_std": (FITTED, "the paper injects noise but gives no figures"),
    "plant.coulomb_friction": (PAPER, "Section II: static friction is not considered; eq. (2)-(3)"),
    "plant.coulomb_velocity": (OURS, "smooth sign of the Coulomb option (off here)"),
    "plant.substeps": (OURS, "semi-implicit Euler at T (SPEC)"),
    "mismatch.friction_scale": (FITTED, "'n-hat a quite accurate replica of n': the size is not given"),
    "mismatch.mass_scale": (PAPER, "Mode 2 assumes B(q) known exactly"),
    "mismatch.payload_kg": (OURS, "no payload"),
    "mode1.kp": (PAPER, "Section V: KP_dec = 2.5e4"),
    "mode1.kd": (PAPER, "Section V: KD_dec = 5e3"),
    "mode1.K": (PAPER, "Table I"),
    "mode1.m": (PAPER, "Section V: m = 1"),
    "mode1.mu_s": (FITTED, "not given"),
    "mode1.filter": (PAPER, "eq. (21): the first-order filter mu du~/dt = u_ISM - u~"),
    "mode2.kp": (PAPER, "Section V: KP_cen = 200"),
    "mode2.kd": (PAPER, "Section V: KD_cen = 100"),
    "mode2.K": (PAPER, "Table I"),
    "mode2.m": (PAPER, "Section V: m = 1"),
    "mode2.mu_s": (FITTED, "not given"),
    "mode2.filter": (PAPER, "eq. (21): the first-order filter mu du~/dt = u_ISM - u~"),
    "switching.t_max": (PAPER, "Section V: T_max = 150"),
    "switching.a_min": (PAPER, "Section V: A_min = 0.08"),
    "switching.dwell_s": (FITTED, "not given; a fresh filter reads h-hat = 0 and must settle"),
    "switching.window_s": (FITTED, "the paper only says 'RMS'"),
    "switching.index_period_s": (OURS, "a supervisory rate"),
    "switching.initial_mode": (OURS, "not stated"),
    "switching.mode1_index": (OURS, "the plain RMS of h_dec is held above T_max by gravity at rest, "
                                    "and the rule toggles; the static gravity load is discounted"),
    "switching.mode2_index": (PAPER, "eq. (13): the RMS of h_cen-hat"),
    "switching.rule": (PAPER, "eq. (13)-(15): hysteresis by mode (with the dwell)"),
    "switching.estimators": (OURS, "Fig. 1 feeds both ISM blocks to the switching block and Fig. 2 draws "
                                   "h_dec-hat and h_cen-hat over the run; 'active' runs the active loop only "
                                   "(the other restarts at Sigma = 0 when switched to); 'both' is the figure's"),
    "checks.reaching_s": (OURS, "how the run is judged: sliding after the initial transient"),
    "mode1.nominal": (PAPER, "Section IV: the nominal PD u = -KP e1 - KD e2"),
    "mode2.nominal": (PAPER, "Section IV: the nominal PD u = -KP e1 - KD e2"),
    "mode1.gravity_feedforward": (PAPER, "Section III-A as printed: tau = -B-bar Kr^-1 v, no gravity term"),
    "actuator.name": (PAPER, "Section V reports no saturation (the first sample's PD kick is 323x joint 1's limit)"),
    "actuator.anti_windup": (OURS, "with saturation: the ISM integral fed the applied control"),
    "table_ii.tau_rms": (OURS, "Section V, Table II: the RMS's samples are not stated; the whole run"),
    "table_ii.h_columns": (OURS, "Section V, Table II: 'the RMS values of the uncertainties'; the true h "
                                 "through the estimator's filter (Fig. 2 draws h-hat)"),
}

DEVIATIONS = [
    ("Eq. (22)", "as printed", "(19) and (21)", "as printed, (22) is sign-inconsistent (Sigma-dot would contain 2u "
     "and 2u_ISM); we implement phi-dot = -(m e2 + u), phi(t0) = -sigma(t0), mu du~/dt = u_ISM - u~"),
    ("Mode-1 coordinates", "eq. (6)", "motor side: Kr e1, Kr e2; tau = -B-bar Kr^-1 v_dec",
     "eq. (6) is written for motor positions q_m = Kr q; the reading whose magnitudes agree with Table II"),
    ("B-bar", "not given", "constant part of diag B of the controller model",
     "the mean of diag B(q) over a turn of every joint: (gamma3, gamma2, gamma1) on the identified model"),
    ("Mode-1 switching index", "RMS of h_dec", "RMS of h_dec - Kr B-bar^-1 g-hat(q)",
     "gravity holds the plain RMS at 360-510 even at rest: with T_max = 150 the rule never stays in Mode 1"),
    ("Unpublished settings", "noise, mismatch, mu, dwell, window not given",
     "fitted: mean |log10(ours / paper)| over Table II minimized over admissible settings",
     "ism-robot sweep examples/fit_table_ii.toml --out fit/"),
    ("Switch timing", "not stated", "a switch takes effect one sample after the deciding sample",
     "the block decides on that sample's estimate; 50 us at 20 kHz"),
]


def _value(table: dict, key: str):
    node = table
    for part in key.split("."):
        node = node[part]
    return node


def robot_settings(setup) -> list[dict]:
    """The robot's numbers the runs use, with the provenance its data file records."""
    robot = setup.robot
    cite = robot.provenance
    rows = [
        ("robot.viscous_friction [N m s/rad]", robot.viscous_friction, cite.get("base_parameters", "the URDF")),
        ("robot.coulomb_friction [N m] (plant)", robot.coulomb_friction,
         "identified, kept in the robot data; zero here unless plant.coulomb_friction"),
        ("robot.gear_ratio", robot.gear_ratio, cite.get("gear_ratio", "the robot data")),
        ("robot.armature [kg m^2]", robot.model.armature, cite.get("armature", "the robot data")),
        ("B-bar [kg m^2]", setup.nominal_inertia, "derived: constant part of diag B of the controller model"),
        ("robot.torque_limit [N m]", robot.torque_limit, cite.get("torque_limit", "the URDF")),
    ]
    return [{"key": key, "value": [round(float(x), 6) for x in value], "source": MODEL, "note": note}
            for key, value, note in rows]


def settings(scenario) -> list[dict]:
    """Every sourced setting of ``scenario``: ``key``, ``value``, ``source`` and ``note``.

    A value that differs from the paper scenario's default is reported as set by this scenario.
    """
    ours, default = config_mod.to_dict(scenario), config_mod.to_dict(config_mod.Scenario())
    rows = []
    for key, (source, note) in SOURCES.items():
        value = _value(ours, key)
        if value != _value(default, key):
            source, note = "this scenario", f"changed from {_value(default, key)!r}"
        rows.append({"key": key, "value": value, "source": source, "note": note})
    return rows


def _entries_rows(report: dict) -> list[list[str]]:
    from .explain import reason_text

    names = {"e_rms": "e_RMS [rad]", "tau_rms": "tau_RMS [N m]", "h_dec_rms": "h_dec,RMS [rad/s^2]",
             "h_cen_rms": "h_cen,RMS [rad/s^2]"}
    rows = []
    for e in report["table_ii_entries"]:
        ours = "-" if e["ours"] is None else f"{e['ours']:.4g}"
        ratio = "-" if e["ratio"] is None else f"{e['ratio']:.3g}"
        rows.append([e["label"], str(e["joint"]), names[e["column"]], ours, f"{e['paper']:.4g}", ratio, e["mark"],
                     reason_text(e)])
    return rows


def _strategy_rows(report: dict) -> list[list[str]]:
    from .metrics import Metrics

    rows = []
    for label, entry in report["strategies"].items():
        metrics = Metrics.from_json(entry)
        est = ", ".join(f"{m} {'-' if v is None else f'{100 * v:.2f} %'}"
                        for m, v in metrics.estimator_rel_error.items())
        band = "; ".join(f"{m} " + ("-" if r is None else ", ".join(f"{x:.2g}" for x in r))
                         for m, r in metrics.sigma_band_ratio.items())
        raw = ", ".join(f"{m} {'-' if v is None else f'{100 * v:.0f} %'}"
                        for m, v in metrics.estimator_rel_error_raw.items())
        phase = metrics.reaching_phase
        if phase is None:
            reaching = "-"
        elif all(x is None for x in phase.peak_band_ratio):  # checks.reaching_s = 0: judged from t0
            reaching = "none (sliding judged from t0)"
        else:
            reaching = ("ends " + ", ".join(f"{x:.3g}" for x in phase.duration_s) + " s; peak "
                        + ", ".join("-" if x is None else f"{x:.3g}" for x in phase.peak_band_ratio))
        warnings = " / ".join(entry["checks"]["warnings"]) or "none"
        switches = ", ".join(f"{t:.3f}" for t in metrics.switch_times_s) or "none"
        rows.append([label, switches, f"{100 * metrics.mode1_share:.1f} %", est, raw, reaching, band, warnings])
    return rows


def _compact_rows(report: dict) -> list[list[str]]:
    """Table II as the paper prints it, one row per strategy and joint, each cell "ours | paper"."""
    from .comparison import metrics_of, table_ii_keys

    specs = {"e_rms": ".3g", "tau_rms": ".4g", "h_dec_rms": ".4g", "h_cen_rms": ".3g"}
    keys = table_ii_keys(report)
    rows = []
    for label, metrics in metrics_of(report).items():
        theirs = paper.TABLE_II.get(label) or []
        for j, row in enumerate(metrics.joints):
            ref = theirs[j] if j < len(theirs) else {}
            cells = [" | ".join("-" if v is None else format(v, spec) for v in (getattr(row, keys[key]), ref.get(key)))
                     for key, spec in specs.items()]
            rows.append([label if j == 0 else "", str(j + 1), *cells])
    return rows


FIGURES = [("fig2_overview", "Fig. 2: tool path, switching index and thresholds, torques, mode flag (Sw)"),
           ("fig3_sliding", "Fig. 3: the integral sliding variables (Sw)"),
           ("fig4_joints", "Fig. 4: joints, velocities, accelerations and their errors (Sw)"),
           ("estimator", "The perturbation estimator: h-hat against the true h (Sw)"),
           ("comparison", "Sw, Dec and Cen side by side")]


def _md_table(header: list[str], rows: list[list[str]]) -> list[str]:
    def cell(x):
        return str(x).replace("|", "\\|")

    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + [
        "| " + " | ".join(cell(x) for x in row) + " |" for row in rows]


def _html_table(header: list[str], rows: list[list[str]], table_id: str) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(x))}</td>" for x in row) + "</tr>" for row in rows)
    return f'<table id="{table_id}"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


def _sections(report: dict, scenario, readings: dict | None = None) -> list[tuple[str, str, list[str], list[list[str]]]]:
    from . import readings as readings_mod
    from .explain import BEYOND_FACTOR
    from .setup import build

    rows = robot_settings(build(scenario)) + settings(scenario)
    setting_rows = [[s["key"], json.dumps(s["value"]), s["source"], s["note"]] for s in rows]
    reading_sections = [] if readings is None else [
        ("readings", readings_mod.title(readings), readings_mod.HEADER, readings_mod.table_rows(readings))]
    return [
        ("settings", "Every setting and its source", ["key", "value", "source", "note"], setting_rows),
        ("table-ii-compact", "Table II, ours | paper (RMS per joint over the run)",
         ["strategy", "joint", "e_RMS [rad]", "tau_RMS [N m]", "h_dec,RMS [rad/s^2]", "h_cen,RMS [rad/s^2]"],
         _compact_rows(report)),
        ("table-ii", f"Table II entry by entry: {fit.counts_line(report['table_ii_entries'])}",
         ["strategy", "joint", "column", "ours", "paper", "ours / paper", "mark", f"reason (beyond {BEYOND_FACTOR:g}x, from our run)"],
         _entries_rows(report)),
        *reading_sections,
        ("runs", "The runs: switches, estimator, sliding and warnings",
         ["strategy", "switch times [s]", "Mode 1 share", "estimator error while sliding (vs filtered h)",
          "estimator error vs raw h", "reaching phase per joint (|Sigma| / band)",
          "max |Sigma| / band after reaching", "warnings"], _strategy_rows(report)),
        ("deviations", "Where we deviate from the paper, and why", ["what", "paper", "here", "why"],
         [list(d) for d in DEVIATIONS]),
    ]


def _intro(report: dict) -> str:
    return (f"Scenario '{report['scenario']}', horizon {report['horizon_s']:g} s, T = {report['sample_time_s']} s, "
            f"seed {report['seed']}, engine {report['engine']}; ism_robot {report['versions']['ism_robot']}, "
            f"Pinocchio {report['versions']['pinocchio']}, NumPy {report['versions']['numpy']}. "
            f"Paper: {paper.SOURCE}.")


def render_markdown(report: dict, scenario, readings: dict | None = None) -> str:
    """The report as Markdown (figures in ``images/``, the replay in ``replay.html``); with
    ``readings`` (:func:`ism_robot.readings.readings_table`), their table after Table II."""
    lines = ["# Reproduction of the paper's comparison", "", _intro(report), ""]
    for _, title, header, rows in _sections(report, scenario, readings):
        lines += [f"## {title}", ""] + _md_table(header, rows) + [""]
    lines += ["## Figures", ""]
    for stem, caption in FIGURES:
        lines += [f"![{caption}](images/{stem}.png)", "", f"*{caption}*", ""]
    lines += ["## Replay", "", "The switched run in the browser: [replay.html](replay.html) (self-contained).", ""]
    return "\n".join(lines)


STYLE = """
body { font-family: sans-serif; max-width: 1200px; margin: 2em auto; padding: 0 1em; color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.5em; text-align: left; vertical-align: top; }
th { background: #f0f0f0; }
figure { margin: 1.5em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
iframe { width: 100%; height: 560px; border: 1px solid #ccc; }
"""


def render_html(report: dict, scenario, images: dict[str, bytes], replay_page: str, readings: dict | None = None) -> str:
    """The report as one self-contained HTML page (PNG as data URIs, the replay in ``srcdoc``;
    ``readings`` as in :func:`render_markdown`)."""
    parts = ["<!DOCTYPE html><html><head><meta charset='utf-8'><title>ism_robot: reproduction report</title>",
             f"<style>{STYLE}</style></head><body>", "<h1>Reproduction of the paper's comparison</h1>",
             f"<p>{html.escape(_intro(report))}</p>"]
    for table_id, title, header, rows in _sections(report, scenario, readings):
        parts += [f"<h2>{html.escape(title)}</h2>", _html_table(header, rows, table_id)]
    parts.append("<h2>Figures</h2>")
    for stem, caption in FIGURES:
        data = base64.b64encode(images[stem]).decode()
        parts.append(f'<figure><img class="figure" alt="{html.escape(caption)}" src="data:image/png;base64,{data}">'
                     f"<figcaption>{html.escape(caption)}</figcaption></figure>")
    parts += ["<h2>Replay of the switched run</h2>",
              f'<iframe id="replay" sandbox="allow-scripts" srcdoc="{html.escape(replay_page, quote=True)}">'
              "</iframe>", "</body></html>"]
    return "\n".join(parts)


def check_folder(out_dir: str | os.PathLike) -> Path:
    """The report folder: it must not exist yet, or be empty, and its parent must exist."""
    out = Path(out_dir)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InputError(f"report folder exists and is not empty: {out}")
    if not out.parent.is_dir():
        raise InputError(f"output folder's parent does not exist: {out.parent}")
    return out


def write_report(report: dict, results: dict, scenario, out_dir: str | os.PathLike, *, echo=None,
                 readings: dict | None = None) -> Path:
    """Write ``report.html``, ``report.md`` (+ ``images/``, ``replay.html``) and ``report.json``.

    Parameters
    ----------
    report
        A comparison of the paper's strategies on a paper scenario, with its Table II entries.
    results
        Label -> result of the same comparison (the figures and the replay use Sw).
    scenario
        The scenario it ran.
    out_dir
        The folder to create; it must not exist yet (or be empty). Built beside it and renamed.
    echo
        Called with a line of text as each step starts (progress), or ``None``.
    readings
        The readings table (:func:`ism_robot.readings.readings_table`), set after Table II and
        stored in ``report.json`` under ``readings``; ``None``: no such section.
    """
    from .viz.figures import write_all
    from .viz.replay import replay_html

    out = check_folder(out_dir)
    if "table_ii_entries" not in report:
        raise InputError("the reproduction report needs a paper scenario (Table II is for it only)")
    main = results.get("Sw") or next(iter(results.values()))
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp"))
    try:
        (tmp / "images").mkdir()
        write_all(results, tmp / "images", formats=("png",), echo=echo)
        images = {stem: (tmp / "images" / f"{stem}.png").read_bytes() for stem, _ in FIGURES}
        if echo is not None:
            echo("writing the replay of the switched run")
        page = replay_html(main)
        (tmp / "replay.html").write_text(page)
        (tmp / "report.md").write_text(render_markdown(report, scenario, readings))
        (tmp / "report.html").write_text(render_html(report, scenario, images, page, readings))
        (tmp / "report.json").write_text(strict_json(report if readings is None else {**report, "readings": readings}))
        os.chmod(tmp, 0o755)  # mkdtemp makes it private; a report is an ordinary folder
        if out.exists():
            out.rmdir()  # empty, checked above
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out / "report.html"
