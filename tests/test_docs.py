"""The documentation site: it builds with warnings as errors, its tutorials are the notebooks as
run, and its code examples run (Python) or parse (the ism-robot commands)."""

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = sorted(DOCS.glob("*.md")) + [ROOT / "README.md"]
FENCE = re.compile(r"^```(\w+)([^\n]*)\n(.*?)^```", re.M | re.S)


def blocks(language: str):
    """``(page, header, code)`` of every fenced block in ``language`` of the pages."""
    for page in PAGES:
        for found in FENCE.finditer(page.read_text()):
            if found.group(1) == language:
                yield page, found.group(2).strip(), found.group(3)


def test_the_site_builds_strict_with_the_notebooks_as_run(tmp_path, executed_notebooks):
    """``mkdocs build --strict`` of a copy of the site whose tutorials are the notebooks executed
    by the notebook tests (so they run once; the real build executes them itself)."""
    yaml = pytest.importorskip("yaml")
    pytest.importorskip("mkdocstrings")
    import nbformat

    docs = tmp_path / "docs"
    shutil.copytree(DOCS, docs, symlinks=False)
    for name, (nb, _) in executed_notebooks.items():
        nbformat.write(nb, docs / "tutorials" / name)
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text())
    config["docs_dir"] = str(docs)
    config["site_dir"] = str(tmp_path / "site")
    for plugin in config["plugins"]:
        if isinstance(plugin, dict) and "mkdocs-jupyter" in plugin:
            plugin["mkdocs-jupyter"]["execute"] = False  # executed above
        if isinstance(plugin, dict) and "mkdocstrings" in plugin:
            plugin["mkdocstrings"]["handlers"]["python"]["paths"] = [str(ROOT / "src")]
    for extension in config["markdown_extensions"]:
        if isinstance(extension, dict) and "pymdownx.snippets" in extension:
            extension["pymdownx.snippets"]["base_path"] = [str(ROOT)]
    (tmp_path / "mkdocs.yml").write_text(yaml.safe_dump(config))
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(tmp_path / "mkdocs.yml")],
                          capture_output=True, text=True, timeout=600, env=env, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert "WARNING" not in proc.stderr, proc.stderr[-4000:]
    site = tmp_path / "site"
    tutorial = (site / "tutorials" / "01_reproduce_paper" / "index.html").read_text()
    assert "Sw switched" in tutorial and "±424" in tutorial  # the prose the run wrote
    api = (site / "reference" / "figures" / "index.html").read_text()
    assert 'id="ism_robot.viz.figures.fig2_overview"' in api and "window" in api
    plugins = (site / "plugins" / "index.html").read_text()
    assert "proportional_rate_law" in plugins  # the example file itself, included


PYTHON = [(page, header, code) for page, header, code in blocks("python") if "title=" not in header]


@pytest.mark.parametrize("page, header, code", PYTHON, ids=lambda v: v.name if isinstance(v, Path) else None)
def test_every_python_example_runs(page, header, code, tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=tmp_path,
                          env=env)
    assert proc.returncode == 0, f"{page.name}:\n{code}\n{proc.stderr[-3000:]}"


def test_the_excerpts_of_example_files_are_the_files():
    """The plug-in guide shows the example files by inclusion, so it cannot drift from them."""
    titled = [(page, header, code) for page, header, code in blocks("python") if "title=" in header]
    assert titled
    for page, header, code in titled:
        name = re.search(r'title="([^"]+)"', header).group(1)
        assert code.strip() == f'--8<-- "{name}"' and (ROOT / name).is_file(), (page.name, name)


def _commands():
    """Every ``ism-robot ...`` line of the bash blocks, as argument lists."""
    for page, _, code in blocks("bash"):
        for line in code.splitlines():
            for part in line.split("&&"):
                words = shlex.split(part.split(" #")[0].split(">")[0])
                if words[:1] == ["ism-robot"] and words[1:2] != ["bench"]:
                    yield page, words[1:]


def test_every_command_shown_parses():
    from ism_robot.cli import make_parser

    shown = list(_commands())
    assert len(shown) > 20
    for page, argv in shown:
        try:
            make_parser().parse_args(argv)
        except SystemExit:
            pytest.fail(f"{page.name}: ism-robot {' '.join(argv)} does not parse")
