"""Shared fixtures. Nothing here reads ../shared: the tests use only what the package ships."""

import pytest

from ism_robot import build, config, load_robot


@pytest.fixture(scope="session")
def robot():
    return load_robot()


@pytest.fixture(scope="session")
def short_scenario():
    """The paper's scenario on a 0.3 s horizon: the initial transient and the first switch; the
    reaching phase judged to end at 0.15 s (Dec is back in its band by 0.14 s)."""
    return config.from_dict({"horizon_s": 0.3, "checks": {"reaching_s": 0.15}})


@pytest.fixture(scope="session")
def short_setup(short_scenario):
    return build(short_scenario)


@pytest.fixture
def plugin_site(tmp_path, monkeypatch):
    """A factory of throwaway installed distributions: ``write(dist, entry_points, modules)``.

    Each call writes the modules (name -> source) and a ``<dist>-0.1.dist-info`` with the
    ``ism_robot.strategies`` entry points (name -> value) into ``tmp_path / "site"``, and puts that
    folder on ``sys.path``, where :mod:`importlib.metadata` finds the distribution as if installed.
    The registry is restored afterwards, and the modules are forgotten.
    """
    import sys
    import textwrap

    from ism_robot.control import base

    site = tmp_path / "site"
    site.mkdir()
    monkeypatch.syspath_prepend(str(site))
    # A copy for the test: what its plug-ins register does not reach the other tests.
    monkeypatch.setattr(base, "_REGISTRY", dict(base._REGISTRY))
    monkeypatch.setattr(base, "_PLUGIN_ERRORS", None)
    written = []

    def write(dist: str, entry_points: dict[str, str], modules: dict[str, str] | None = None):
        for name, source in (modules or {}).items():
            (site / f"{name}.py").write_text(textwrap.dedent(source))
            written.append(name)
        info = site / f"{dist.replace('-', '_')}-0.1.dist-info"
        info.mkdir()
        (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
        lines = "".join(f"{name} = {value}\n" for name, value in entry_points.items())
        (info / "entry_points.txt").write_text(f"[ism_robot.strategies]\n{lines}")
        return site

    yield write
    for name in written:
        sys.modules.pop(name, None)


NOTEBOOK_HORIZON_S = "0.3"
"""The horizon the tests run the notebooks on (``ISM_NOTEBOOK_HORIZON``; they default to the paper's 10 s)."""


@pytest.fixture(scope="session")
def executed_notebooks(tmp_path_factory):
    """Each notebook of ``notebooks/`` executed once on a short horizon, for the notebook tests
    and the documentation's build: ``{name: (notebook, reruns)}``, where ``reruns`` are the
    cells that register a strategy, executed a second time in the same kernel (a user re-running
    a cell), with their outputs."""
    import copy
    import os
    from pathlib import Path

    import nbformat
    from nbclient import NotebookClient

    executed = {}
    folder = Path(__file__).resolve().parents[1] / "notebooks"
    saved = os.environ.get("ISM_NOTEBOOK_HORIZON")
    os.environ["ISM_NOTEBOOK_HORIZON"] = NOTEBOOK_HORIZON_S  # the kernel inherits it
    try:
        for path in sorted(folder.glob("*.ipynb")):
            nb = nbformat.read(path, as_version=4)
            work = tmp_path_factory.mktemp(path.stem)
            client = NotebookClient(nb, timeout=600, kernel_name="python3", allow_errors=True,
                                    resources={"metadata": {"path": str(work)}})
            reruns = []
            with client.setup_kernel():
                for index, cell in enumerate(nb.cells):
                    client.execute_cell(cell, index)
                for cell in list(nb.cells):
                    if cell.cell_type == "code" and "@register" in cell.source:
                        again = copy.deepcopy(cell)
                        nb.cells.append(again)  # (the client writes the cell back at its index)
                        client.execute_cell(again, len(nb.cells) - 1)
                        reruns.append(nb.cells.pop())
            executed[path.name] = (nb, reruns)
    finally:
        if saved is None:
            os.environ.pop("ISM_NOTEBOOK_HORIZON", None)
        else:
            os.environ["ISM_NOTEBOOK_HORIZON"] = saved
    return executed
