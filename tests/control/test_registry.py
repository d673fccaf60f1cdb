"""The strategy registry: names, errors, and a new strategy as a small class."""

import re
import textwrap

import numpy as np
import pytest

from ism_robot import InputError, simulate
from ism_robot.control import DecentralizedISM, available, make, register, strategy_class


def test_paper_strategies_are_registered():
    assert {"sw", "dec", "cen"} <= set(available())
    assert strategy_class("SW").name == "sw"


def test_unknown_strategy_lists_the_known_ones():
    with pytest.raises(InputError, match="unknown strategy 'zz'; available: cen, .*dec, .*sw"):
        strategy_class("zz")


def test_a_name_cannot_be_taken_twice():
    class Impostor(DecentralizedISM):
        name = "dec"

    with pytest.raises(ValueError, match="already registered"):
        register(Impostor)


def test_a_notebook_cell_run_again_replaces_its_strategy():
    from ism_robot.control import base

    saved = dict(base._REGISTRY)
    try:
        defined = []
        for _ in range(2):  # the same cell twice: a new class object of the same module and name
            @register
            class Rerun(DecentralizedISM):
                name = "rerun_cell"
            defined.append(Rerun)
        assert defined[0] is not defined[1] and strategy_class("rerun_cell") is defined[1]
    finally:
        base._REGISTRY.clear()
        base._REGISTRY.update(saved)


def test_a_new_strategy_is_a_small_class(short_setup):
    """The README's example, run end to end."""

    @register
    class StiffDec(DecentralizedISM):
        """Mode 1 with twice the sliding gain."""

        name = "test_stiffdec"

        @classmethod
        def from_setup(cls, setup):
            base = DecentralizedISM.from_setup(setup)
            ism = type(base.ism).from_gains(kp=base.ism.nominal.kp, kd=base.ism.nominal.kd,
                                            K=2 * base.ism.law.K, m=1.0, mu=0.01, dt=setup.dt)
            return cls(ism, gear_ratio=base.gear_ratio, nominal_inertia=base.nominal_inertia)

    result = simulate(short_setup, "test_stiffdec")
    base = simulate(short_setup, "dec")
    assert result.strategy == "test_stiffdec"
    # Twice K: the sign law's torque amplitude doubles at joint 3 once sliding.
    late = result["t"] > 0.2
    amplitude = np.ptp(result["tau"][late, 2]), np.ptp(base["tau"][late, 2])
    assert amplitude[0] > 1.5 * amplitude[1]


# --- Plug-ins: installed distributions' entry points, and modules named on the command line ----

TWICE_DEC = """
    from ism_robot.control import DecentralizedISM

    class TwiceDec(DecentralizedISM):
        \"\"\"Mode 1 under another name.\"\"\"

        name = "dec_twice"
"""
# What a module named by --import or a campaign's imports holds: @register does the work.
REGISTERED = TWICE_DEC.replace("import DecentralizedISM", "import DecentralizedISM, register").replace(
    "    class TwiceDec", "    @register\n    class TwiceDec")


def test_an_installed_plugin_class_is_found_by_name_lazily_and_once(plugin_site, monkeypatch, short_setup):
    import importlib.metadata
    import sys

    plugin_site("mylaws-plugin", {"dec_twice": "plug_lazy:TwiceDec"}, {"plug_lazy": TWICE_DEC})
    calls = []
    real = importlib.metadata.entry_points
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda **kw: calls.append(kw) or real(**kw))
    assert strategy_class("sw").name == "sw"
    assert not calls and "plug_lazy" not in sys.modules  # a built-in name loads no plug-in
    cls = strategy_class("DEC_TWICE")
    assert cls.__module__ == "plug_lazy" and issubclass(cls, DecentralizedISM)
    assert "dec_twice" in available() and {"sw", "dec", "cen"} <= set(available())
    assert isinstance(make("dec_twice", short_setup), cls)
    with pytest.raises(InputError, match="unknown strategy 'zz'"):
        strategy_class("zz")
    assert calls == [{"group": "ism_robot.strategies"}]  # the group is read once


def test_a_plugin_module_registers_all_its_strategies(plugin_site):
    plugin_site("two-laws", {"twolaws": "plug_module"}, {"plug_module": """
        from ism_robot.control import CentralizedISM, DecentralizedISM, register

        @register
        class A(DecentralizedISM):
            name = "mod_a"

        @register
        class B(CentralizedISM):
            name = "mod_b"
    """})
    assert {"mod_a", "mod_b"} <= set(available())
    assert strategy_class("mod_b").__module__ == "plug_module"


@pytest.mark.parametrize(
    "value, modules, reason",
    [
        ("plug_bad:X", {"plug_bad": "raise RuntimeError('boom at import')\n"}, "RuntimeError: boom at import"),
        ("plug_bad_missing:X", {}, "ModuleNotFoundError: No module named 'plug_bad_missing'"),
        ("plug_bad:Nope", {"plug_bad": "X = 1\n"}, "AttributeError"),
        ("plug_bad:law", {"plug_bad": "def law(): pass\n"}, "neither a Strategy subclass nor a module"),
        ("plug_bad:Other", {"plug_bad": TWICE_DEC.replace("TwiceDec", "Other")},
         "its class Other has name 'dec_twice'; the entry point name must equal"),
        ("plug_bad:Half", {"plug_bad": """
            from ism_robot.control import Strategy

            class Half(Strategy):
                name = "broken"
        """}, "Half is abstract"),
    ],
    ids=["raises", "no-module", "no-attribute", "not-a-strategy", "other-name", "abstract"],
)
def test_a_broken_plugin_is_skipped_with_a_warning_and_named_when_asked_for(plugin_site, value, modules, reason):
    from ism_robot.control.base import PluginWarning

    plugin_site("bad-plugin", {"broken": value}, modules)
    plugin_site("mylaws-plugin", {"dec_twice": "plug_good:TwiceDec"}, {"plug_good": TWICE_DEC})
    culprit = f"strategy plug-in 'broken' = '{value}' of distribution 'bad-plugin' cannot be loaded"
    with pytest.warns(PluginWarning, match=re.escape(culprit)) as record:
        names = available()
    assert reason in str(record[0].message) and str(record[0].message).endswith("(skipped)")
    assert "broken" not in names and {"sw", "dec_twice"} <= set(names)  # the others still load
    with pytest.raises(InputError, match=re.escape(culprit)) as info:
        strategy_class("broken")
    assert reason in str(info.value)


def test_a_plugin_cannot_take_a_builtin_name(plugin_site):
    from ism_robot.control.base import PluginWarning

    plugin_site("impostor", {"dec": "plug_impostor:Dec"}, {"plug_impostor": TWICE_DEC.replace(
        "TwiceDec", "Dec").replace('"dec_twice"', '"dec"')})
    culprit = "'dec' = 'plug_impostor:Dec' of distribution 'impostor' cannot be loaded: ValueError: strategy name 'dec'"
    with pytest.warns(PluginWarning, match=f"{re.escape(culprit)} is already registered by DecentralizedISM"):
        available()
    assert strategy_class("dec") is DecentralizedISM


def test_names_are_lowercase():
    class Shouty(DecentralizedISM):
        name = "LOUD"

    with pytest.raises(ValueError, match="'LOUD' of Shouty must be lowercase"):
        register(Shouty)


def test_modules_to_import_by_name_or_file(plugin_site, tmp_path):
    import sys

    from ism_robot.control.base import import_strategy_modules

    plugin_site("nothing", {}, {"plug_dotted": REGISTERED.replace("dec_twice", "by_name")})
    folder = tmp_path / "laws"
    folder.mkdir()
    (folder / "plug_file.py").write_text(textwrap.dedent(REGISTERED.replace("dec_twice", "by_file")))
    try:
        done = import_strategy_modules(["plug_dotted", "plug_file.py"], folder=folder)
        assert done == ["plug_dotted", str(folder / "plug_file.py")]
        assert strategy_class("by_name").__module__ == "plug_dotted"
        assert strategy_class("by_file").__module__ == "plug_file"
        module = sys.modules["plug_file"]
        # Twice is once: a second run of the file would register a second class under its name.
        assert import_strategy_modules([str(folder / "plug_file.py"), "plug_dotted"]) == done[::-1]
        assert sys.modules["plug_file"] is module
    finally:
        sys.modules.pop("plug_file", None)


@pytest.mark.parametrize(
    "spec, message",
    [
        ("plug_nosuch", "--import: cannot import module 'plug_nosuch' (ModuleNotFoundError: No module named "
                        "'plug_nosuch'); is its folder on PYTHONPATH?"),
        ("missing.py", "--import: cannot import {folder}/missing.py: no such file"),
        ("plug_raises.py", "--import: cannot import module '{folder}/plug_raises.py' (NameError: name 'oops' is not "
                           "defined)"),
        ("json.py", "--import: cannot import {folder}/json.py: its module name 'json' is taken by"),
        ("my-laws.py", "--import: cannot import {folder}/my-laws.py: 'my-laws' is not a module name"),
        ("laws/", "--import: cannot import {folder}/laws: a file to import must end in .py"),
    ],
)
def test_a_module_that_does_not_import_is_named(tmp_path, spec, message):
    import sys

    from ism_robot.control.base import import_strategy_modules

    for name, source in {"plug_raises": "oops\n", "json": "", "my-laws": ""}.items():
        (tmp_path / f"{name}.py").write_text(source)
    (tmp_path / "laws").mkdir()
    with pytest.raises(InputError, match=re.escape(message.format(folder=tmp_path))):
        import_strategy_modules([spec], folder=tmp_path)
    assert "plug_raises" not in sys.modules  # a module that failed is not left half-imported
