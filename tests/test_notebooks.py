"""The notebooks run end to end (short horizon) and are committed without outputs, in sync with
their jupytext pairs."""

import json
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def test_there_are_notebooks():
    assert {p.name for p in NOTEBOOKS} >= {"01_reproduce_paper.ipynb", "02_switching_and_estimation.ipynb"}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_committed_without_outputs(path):
    nb = json.loads(path.read_text())
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            assert cell.get("outputs") == [] and cell.get("execution_count") is None, path


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_in_sync_with_its_jupytext_pair(path):
    jupytext = pytest.importorskip("jupytext")
    paired = jupytext.read(path.with_suffix(".py"))
    committed = jupytext.read(path)
    assert [c.source for c in paired.cells] == [c.source for c in committed.cells], (
        f"{path.name} and its .py differ: run `jupytext --sync {path}`"
    )


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_runs(path, executed_notebooks):
    nb, _ = executed_notebooks[path.name]
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors, [f"{o.ename}: {o.evalue}" for o in errors]
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert any("image/png" in o.get("data", {}) for o in outputs), "no figure was shown"


def _text(nb) -> str:
    """Everything the notebook's cells printed or displayed as text or Markdown."""
    parts = []
    for cell in nb.cells:
        for o in cell.get("outputs", []):
            parts.append(o.get("text", "") if o.output_type == "stream" else o.get("data", {}).get("text/markdown", ""))
    return "\n".join(parts)


def test_notebook_01_writes_its_explanations_from_the_run(executed_notebooks):
    """The prose that explains the numbers is written by cells, from the run: the sign law's
    amplitudes, the paths' colours and the switches are the run's and the replay's own."""
    from ism_robot import Scenario, build
    from ism_robot.explain import switching_amplitude

    nb, _ = executed_notebooks["01_reproduce_paper.ipynb"]
    text = _text(nb)
    amplitudes = ", ".join(f"±{x:.0f}" for x in switching_amplitude(build(Scenario())))
    assert amplitudes == "±424, ±84, ±4" and f"= {amplitudes} N·m" in text
    assert "the wide **green** tube, the actual path the thin **purple** one" in text
    assert "links **orange** in Mode 1, **blue** in Mode 2" in text
    assert "Sw switched 1 time(s), first at 0.060 s" in text  # 0.3 s: the first switch only
    # Nothing typed that the run contradicts: the old text's numbers are gone.
    source = "".join(c.source for c in nb.cells)
    assert "±109" not in source and "±8 N" not in source and "blue/red" not in source
    # The table's distance as the prose gives it is the one compare printed above it.
    import re

    written = re.search(r"; distance (\d+\.\d{3}) \(mean \|log10", text).group(1)
    assert f"distance mean |log10(ours / paper)| = {written}" in text


def test_notebook_02_explains_its_runs_and_a_register_cell_may_run_twice(executed_notebooks):
    nb, reruns = executed_notebooks["02_switching_and_estimation.ipynb"]
    text = _text(nb)
    assert "None" not in text and "0.30000000000000004" not in text  # formatted, "-" for a mode not judged
    # On 0.3 s the default run never returns to Mode 1, and the cell says so rather than claim an index.
    assert "does not return to Mode 1 within 0.3 s" in text
    assert "16-41" not in "".join(c.source for c in nb.cells)
    assert reruns and all(o.output_type != "error" for cell in reruns for o in cell.outputs)
    assert any("StiffDec" in o.get("text", "") for cell in reruns for o in cell.outputs)
