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
