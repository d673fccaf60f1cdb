"""The reproduction report through the console script, and opened in headless Chromium."""

import json

import pytest

from ism_robot import Scenario, build
from ism_robot.report import MODEL, SOURCES, robot_settings, settings

from .test_cli import cli
from .viz.test_replay import browser


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce") / "report"
    proc = cli("reproduce", "--out", str(out), "--horizon", "1", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    assert "entries within 2x" in proc.stdout
    return out


def test_every_setting_has_a_source_and_fitted_ones_say_so():
    rows = {r["key"]: r for r in settings(Scenario())}
    assert set(rows) == set(SOURCES)
    assert rows["noise.dq_std"]["source"] == "fitted to Table II"
    assert rows["mode1.K"]["source"] == "paper" and rows["mode1.K"]["value"] == [1000.0, 500.0, 500.0]
    robot = {r["key"]: r for r in robot_settings(build(Scenario()))}
    assert robot["robot.gear_ratio"]["value"] == [207.114, 60.004, 37.152]
    assert robot["robot.gear_ratio"]["source"] == MODEL and "COMAU" in robot["robot.gear_ratio"]["note"]
    assert robot["robot.coulomb_friction [N m] (plant)"]["value"] == [0.0, 0.0, 0.0]
    changed = {r["key"]: r for r in settings(Scenario().replace(seed=3))}
    assert changed["seed"]["source"] == "this scenario"


def test_a_run_without_a_reaching_phase_has_a_row_saying_so():
    """checks.reaching_s = 0: no sample in the reaching phase, so no peak (it crashed the table)."""
    from ism_robot import config, simulate
    from ism_robot.metrics import summarize
    from ism_robot.report import _strategy_rows

    metrics = summarize(simulate(build(config.from_dict({"horizon_s": 0.05, "checks": {"reaching_s": 0.0}})), "dec"))
    assert metrics.reaching_phase.peak_band_ratio == [None, None, None]
    (row,) = _strategy_rows({"strategies": {"Dec": metrics.to_json() | {"checks": {"warnings": []}}}})
    assert row[5] == "none (sliding judged from t0)"


def test_report_folder_holds_the_page_its_markdown_twin_and_the_numbers(report_dir):
    names = {p.name for p in report_dir.iterdir()}
    assert {"report.html", "report.md", "report.json", "replay.html", "images"} <= names
    md = (report_dir / "report.md").read_text()
    assert "Table II entry by entry" in md and "fitted to Table II" in md and "images/fig2_overview.png" in md
    for stem in ("fig2_overview", "fig3_sliding", "fig4_joints", "estimator", "comparison"):
        assert (report_dir / "images" / f"{stem}.png").stat().st_size > 10_000
    # The compact Table II, as the paper prints it: a row per strategy and joint, "ours | paper".
    compact = md.split("## Table II, ours | paper")[1].split("\n## ")[0]
    rows = [line for line in compact.splitlines() if line.startswith("| ") and "---" not in line][1:]
    assert len(rows) == 9 and rows[0].startswith("| Sw | 1 | ") and " \\| 0.0462 | " in rows[0]
    assert "(see above)" not in md  # every note stands on its own
    numbers = json.loads((report_dir / "report.json").read_text())
    assert len(numbers["table_ii_entries"]) == 30 and numbers["horizon_s"] == 1.0
    # The readings table, computed by running every reading at the report's horizon.
    from ism_robot.readings import READINGS

    table = numbers["readings"]
    assert [r["name"] for r in table["readings"]] == [r.name for r in READINGS] and table["horizon_s"] == 1.0
    readings_md = md.split("## Readings of the paper")[1].split("\n## ")[0]
    assert readings_md.count("\n| ") == len(READINGS) + 1  # the header and a row per reading
    assert "examples/saturated.toml" in readings_md and "Section V" in readings_md
    assert 'id="readings"' in (report_dir / "report.html").read_text()
    page = (report_dir / "report.html").read_text()
    assert "http://" not in page.split("<iframe")[0] and "https://" not in page.split("<iframe")[0]


def test_bad_report_requests_are_refused_before_any_work(tmp_path, report_dir):
    proc = cli("reproduce", "--out", str(report_dir))  # exists, not empty
    assert proc.returncode == 2 and "not empty" in proc.stderr and "Traceback" not in proc.stderr
    proc = cli("reproduce", "--scenario", "pick_and_place", "--out", str(tmp_path / "r"))
    assert proc.returncode == 2 and "paper scenario" in proc.stderr
    assert not (tmp_path / "r").exists()


@browser
def test_report_opens_without_a_server_with_its_table_images_and_replay(report_dir):
    from playwright.sync_api import sync_playwright

    from ism_robot.viz.browser import CHROMIUM_ARGS, chromium_path

    with sync_playwright() as pw:
        chromium = pw.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_ARGS, headless=True)
        try:
            page = chromium.new_page(viewport={"width": 1200, "height": 900})
            requests = []
            page.on("request", lambda r: requests.append(r.url))
            page.goto((report_dir / "report.html").resolve().as_uri(), wait_until="load", timeout=60_000)
            assert page.evaluate("document.querySelectorAll('#table-ii tbody tr').length") == 30
            rows = page.evaluate("document.querySelectorAll('#settings tbody tr').length")
            assert rows == len(SOURCES) + len(robot_settings(build(Scenario())))
            widths = page.evaluate("Array.from(document.querySelectorAll('img.figure')).map(i => i.naturalWidth)")
            assert len(widths) == 5 and min(widths) > 300  # every figure decoded
            replay = next(f for f in page.frames if f is not page.main_frame)
            # Chromium does not draw frames of an iframe out of view; the replay starts on its first.
            page.evaluate("document.getElementById('replay').scrollIntoView()")
            replay.wait_for_function("window.ismReplayReady === true", timeout=60_000)
            assert replay.evaluate("document.querySelectorAll('canvas').length") >= 1
            # Nothing fetched from a network: the page, its data URIs and the srcdoc only.
            assert all(u.startswith(("file:", "data:", "about:")) for u in requests), requests
        finally:
            chromium.close()
