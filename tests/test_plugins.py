"""Strategy plug-ins from the command line and campaign files: an installed distribution's entry
point, ``--import MODULE`` and a campaign's ``imports``, each in a process of its own."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pandas as pd
import pytest

import ism_robot
from ism_robot import InputError, Result

SRC = str(Path(ism_robot.__file__).parents[1])  # the tree under test

TWICE_DEC = """
    from ism_robot.control import DecentralizedISM


    class TwiceDec(DecentralizedISM):
        name = "dec_twice"
"""
# What a module named by --import or a campaign's imports holds: @register does the work.
FILE_LAWS = """
    from ism_robot.control import DecentralizedISM, register


    @register
    class FileDec(DecentralizedISM):
        \"\"\"Mode 1, from a file.\"\"\"

        name = "file_dec"
"""


def cli(*args, path=(), cwd=None):
    """``python -m ism_robot.cli ARGS`` with ``path`` (folders) before the tree under test on PYTHONPATH."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([*map(str, path), SRC]))
    return subprocess.run([sys.executable, "-m", "ism_robot.cli", *args], capture_output=True, text=True, env=env,
                          cwd=cwd, timeout=300)


def _error(proc, *culprits):
    """Exit 2 with one line, ours, naming every culprit: no traceback."""
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ism-robot: error: "), proc.stderr
    for culprit in culprits:
        assert culprit in lines[0]


def _laws_file(folder: Path, name: str = "my_laws.py", source: str = FILE_LAWS) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(textwrap.dedent(source))
    return path


def test_an_installed_plugin_is_listed_and_runs(plugin_site, tmp_path):
    site = plugin_site("mylaws-plugin", {"dec_twice": "plug_cli:TwiceDec"}, {"plug_cli": TWICE_DEC})
    listed = cli("strategies", path=[site])
    assert listed.returncode == 0 and not listed.stderr, listed.stderr
    # No docstring of its own: the line says where the class comes from.
    assert ["dec_twice", "(plug_cli.TwiceDec)"] in [line.split(None, 1) for line in listed.stdout.splitlines()]
    out = tmp_path / "r.npz"
    proc = cli("run", "--strategy", "dec_twice", "--horizon", "0.01", "--no-progress", "--out", str(out), path=[site])
    assert proc.returncode == 0, proc.stderr
    result = Result.load(out)
    assert result.strategy == "dec_twice" and result.n_samples == 200


def test_import_of_a_file_or_a_module_makes_its_strategy_runnable(tmp_path):
    laws = _laws_file(tmp_path / "laws")
    out = tmp_path / "r.npz"
    # A relative path, from the working directory.
    proc = cli("run", "--import", "laws/my_laws.py", "--strategy", "file_dec", "--horizon", "0.01", "--no-progress",
               "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert Result.load(out).strategy == "file_dec"
    listed = cli("strategies", "--import", "my_laws", path=[laws.parent])  # a dotted name on the Python path
    assert listed.returncode == 0, listed.stderr
    assert ["file_dec", "Mode 1, from a file."] in [line.split(None, 1) for line in listed.stdout.splitlines()]
    assert "file_dec" not in cli("strategies").stdout  # only with the import


def test_a_campaign_imports_its_strategies_relative_to_its_file(tmp_path):
    _laws_file(tmp_path / "campaign" / "laws")
    campaign = tmp_path / "campaign" / "c.toml"
    campaign.write_text('name = "plugged"\nimports = ["laws/my_laws.py"]\nstrategies = ["file_dec", "dec"]\n'
                        'horizon_s = 0.02\n[parameters]\nseed = [0, 1]\n')
    out = tmp_path / "out"
    proc = cli("sweep", str(campaign), "--out", str(out), "--no-progress", "--threads", "1", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    table = pd.read_parquet(out / "results.parquet")
    assert list(table["strategy"]) == ["file_dec", "dec", "file_dec", "dec"]
    assert table["e_rms_j1"].notna().all()


def test_dask_workers_import_the_campaign_modules_themselves(tmp_path):
    """A worker is a process of its own: without the import there, it would not know the strategy."""
    from distributed import LocalCluster

    from ism_robot.campaign import sweep

    laws = _laws_file(tmp_path / "laws")
    # Imports in this process, and fails in any child process: a worker that cannot import it.
    local_only = _laws_file(tmp_path / "laws", "here_only.py", """
        import multiprocessing

        if multiprocessing.parent_process() is not None:
            raise ImportError("not on this machine")
    """)
    good, bad = tmp_path / "good.toml", tmp_path / "bad.toml"
    good.write_text(f'imports = ["{laws}"]\nstrategies = ["file_dec"]\nhorizon_s = 0.02\nchunk_runs = 1\n'
                    "[parameters]\nseed = [0, 1]\n")
    bad.write_text(f'imports = ["{local_only}"]\nstrategies = ["dec"]\nhorizon_s = 0.02\n')
    try:
        with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address=None) as cluster:
            table = pd.read_parquet(sweep(good, tmp_path / "good", scheduler=cluster.scheduler_address,
                                          progress=False, echo=lambda *_: None))
            assert list(table["strategy"]) == ["file_dec", "file_dec"] and table["e_rms_j1"].notna().all()
            with pytest.raises(InputError, match=f"a worker of {cluster.scheduler_address} cannot run the campaign's "
                                                 f"strategies: .*cannot import module '{local_only}' "
                                                 r"\(ImportError: not on this machine\)"):
                sweep(bad, tmp_path / "bad", scheduler=cluster.scheduler_address, progress=False,
                      echo=lambda *_: None)
    finally:
        sys.modules.pop("my_laws", None)
        sys.modules.pop("here_only", None)
    assert not (tmp_path / "bad").exists()  # refused before any chunk was sent


def test_a_broken_plugin_is_a_warning_when_listed_and_an_error_when_named(plugin_site, tmp_path):
    site = plugin_site("bad-plugin", {"broken": "plug_broken:X"}, {"plug_broken": "raise RuntimeError('boom')\n"})
    plugin_site("mylaws-plugin", {"dec_twice": "plug_cli:TwiceDec"}, {"plug_cli": TWICE_DEC})
    culprit = "strategy plug-in 'broken' = 'plug_broken:X' of distribution 'bad-plugin' cannot be loaded: " \
              "RuntimeError: boom"
    listed = cli("strategies", path=[site])
    assert listed.returncode == 0, listed.stderr
    assert listed.stderr == f"ism-robot: warning: {culprit} (skipped)\n"
    assert {"dec_twice", "sw"} <= {line.split()[0] for line in listed.stdout.splitlines()}
    out = tmp_path / "r.npz"
    _error(cli("run", "--strategy", "broken", "--horizon", "0.01", "--out", str(out), path=[site]), culprit)
    _error(cli("compare", "--strategies", "sw,broken", "--horizon", "0.01", path=[site]), culprit)
    campaign = tmp_path / "c.toml"
    campaign.write_text('strategies = ["broken"]\nhorizon_s = 0.02\n')
    _error(cli("sweep", str(campaign), "--out", str(tmp_path / "sweep"), path=[site]), culprit)
    assert not out.exists() and not (tmp_path / "sweep").exists()


@pytest.mark.parametrize("command", ["run", "compare", "figures", "sweep", "strategies"])
def test_a_module_that_does_not_import_exits_2_naming_it(tmp_path, command):
    campaign = tmp_path / "c.toml"
    campaign.write_text('strategies = ["dec"]\nhorizon_s = 0.02\n')
    args = {"run": ["--strategy", "dec", "--out", str(tmp_path / "r.npz")], "compare": [],
            "figures": ["--out", str(tmp_path / "figs")], "sweep": [str(campaign), "--out", str(tmp_path / "s")],
            "strategies": []}[command]
    _error(cli(command, *args, "--import", "no_such_laws_module"),
           "--import: cannot import module 'no_such_laws_module' (ModuleNotFoundError")
    assert list(tmp_path.iterdir()) == [campaign]  # nothing written


@pytest.mark.parametrize(
    "imports, culprit",
    [
        ('["no_such_laws_module"]', "campaign key 'imports': cannot import module 'no_such_laws_module'"),
        ('["laws/missing.py"]', "campaign key 'imports': cannot import {folder}/laws/missing.py: no such file"),
        ('["laws/raises.py"]', "campaign key 'imports': cannot import module '{folder}/laws/raises.py' "
                               "(ZeroDivisionError: division by zero)"),
        ('"laws.py"', "campaign key 'imports' must be a list"),
    ],
    ids=["module", "missing-file", "raises", "not-a-list"],
)
def test_a_campaign_whose_imports_do_not_import_exits_2_naming_them(tmp_path, imports, culprit):
    _laws_file(tmp_path / "laws", "raises.py", "1 / 0\n")
    campaign = tmp_path / "c.toml"
    campaign.write_text(f'imports = {imports}\nstrategies = ["dec"]\nhorizon_s = 0.02\n')
    _error(cli("sweep", str(campaign), "--out", str(tmp_path / "out")), culprit.format(folder=tmp_path))
    assert not (tmp_path / "out").exists()
