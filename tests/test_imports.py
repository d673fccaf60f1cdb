"""The package's modules import each other without a circle.

Every import counts, at module level or inside a function (an import deferred into a function
hides a circle rather than removing it: moving it back up breaks ``import ism_robot``), except
those under ``if TYPE_CHECKING:``. Importing ``a.b.c`` also runs the package ``a.b`` first, so
it counts as importing ``a.b`` too (the root package ``ism_robot`` aside, and a package's own
modules aside, which its ``__init__`` may import)."""

import ast
import functools
from pathlib import Path

import ism_robot

PACKAGE = Path(ism_robot.__file__).parent
ROOT = PACKAGE.name


def imported_module(node: ast.ImportFrom, here: str) -> str:
    """The module a ``from ... import`` names, its relative level resolved against the package
    ``here``."""
    if node.level:
        base = here.split(".")
        base = base[: len(base) - (node.level - 1)]
        return ".".join(base + ([node.module] if node.module else []))
    return node.module or ""


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _under_type_checking(tree: ast.Module) -> set[int]:
    """Ids of the nodes inside ``if TYPE_CHECKING:`` blocks (their ``else`` branches count)."""
    skipped = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for statement in node.body:
                skipped.update(id(sub) for sub in ast.walk(statement))
    return skipped


def imports_of(tree: ast.Module, name: str, is_package: bool, modules) -> set[str]:
    """Modules of the package a module imports, anywhere in it (module level, functions,
    methods, ``try`` blocks) but under ``if TYPE_CHECKING:``: ``from package import module``
    counts as the module, ``from module import name`` as the module, and each as its parent
    packages too."""
    out = set()
    here = name if is_package else name.rpartition(".")[0]
    skipped = _under_type_checking(tree)
    for node in ast.walk(tree):
        if id(node) in skipped:
            continue
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names if alias.name.split(".")[0] == ROOT)
        elif isinstance(node, ast.ImportFrom):
            target = imported_module(node, here)
            if target.split(".")[0] == ROOT:
                for alias in node.names:
                    sub = f"{target}.{alias.name}"
                    out.add(sub if sub in modules else target)
    for found in list(out):  # importing a.b.c runs the package a.b first
        parent = found.rpartition(".")[0]
        while parent != ROOT and "." in parent:
            out.add(parent)
            parent = parent.rpartition(".")[0]
    # A package's own modules may import their siblings through it only at their own peril;
    # the package importing them is the normal direction, so an import of an enclosing
    # package is not an edge.
    return {m for m in out if m in modules and m != name and not name.startswith(m + ".")}


def import_graph() -> dict[str, set[str]]:
    modules = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    return {name: imports_of(ast.parse(path.read_text()), name, path.name == "__init__.py", modules)
            for name, path in modules.items()}


def find_cycle(graph):
    state, stack = {}, []

    def dfs(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == "open":
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                cycle = dfs(nxt)
                if cycle:
                    return cycle
        stack.pop()
        state[node] = "done"
        return None

    for node in sorted(graph):
        if node not in state:
            cycle = dfs(node)
            if cycle:
                return cycle
    return None


def reachable(graph, start: str) -> set[str]:
    """Every module ``start`` imports, directly or through others."""
    seen, todo = set(), [start]
    while todo:
        for nxt in graph[todo.pop()]:
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    return seen


def longest_chain(graph) -> list[str]:
    """The longest import chain of an acyclic graph, as module names from the top."""

    @functools.lru_cache(maxsize=None)
    def depth(node):
        return 1 + max((depth(nxt) for nxt in graph[node]), default=0)

    chain = [max(sorted(graph), key=depth)]
    while graph[chain[-1]]:
        chain.append(max(sorted(graph[chain[-1]]), key=depth))
    return chain


def graph_of(sources: dict[str, str]) -> dict[str, set[str]]:
    """The import graph of a made-up package: module name -> its source."""
    modules = set(sources)
    return {name: imports_of(ast.parse(text), name, False, modules) for name, text in sources.items()}


def test_the_walker_sees_a_circle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_the_reader_sees_imports_inside_functions_and_not_under_type_checking():
    graph = graph_of({
        f"{ROOT}.a": "from . import b\n",
        f"{ROOT}.b": "def f():\n    from .c import thing\n    return thing\n",
        f"{ROOT}.c": ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .a import x\n"
                      "class C:\n    def m(self):\n        import ism_robot.a\n"),
    })
    assert graph == {f"{ROOT}.a": {f"{ROOT}.b"}, f"{ROOT}.b": {f"{ROOT}.c"}, f"{ROOT}.c": {f"{ROOT}.a"}}
    assert find_cycle(graph) == [f"{ROOT}.a", f"{ROOT}.b", f"{ROOT}.c", f"{ROOT}.a"]
    only_typing = graph_of({
        f"{ROOT}.a": "from . import b\n",
        f"{ROOT}.b": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .a import x\n",
    })
    assert find_cycle(only_typing) is None


def test_the_reader_counts_the_package_a_submodule_import_runs():
    graph = graph_of({
        f"{ROOT}.pkg": "from .pkg.low import y\n",  # the package's own __init__ importing its module
        f"{ROOT}.pkg.low": "from ..top import x\n",
        f"{ROOT}.top": "def f():\n    from .pkg.other import z\n",
        f"{ROOT}.pkg.other": "",
    })
    assert f"{ROOT}.pkg" in graph[f"{ROOT}.top"]
    assert find_cycle(graph) is not None  # top -> pkg -> pkg.low -> top


def test_no_import_circle_in_the_package():
    graph = import_graph()
    assert "ism_robot.kernels.driver" in graph and graph["ism_robot.kernels.driver"]
    assert "ism_robot.design" in graph["ism_robot.scenarios"]  # an import inside a function counts
    cycle = find_cycle(graph)
    assert cycle is None, " -> ".join(cycle)
    assert len(longest_chain(graph)) > 5


def test_the_compiled_layer_and_the_setup_import_nothing_above_them():
    graph = import_graph()
    for name, deps in graph.items():
        if name.startswith("ism_robot.kernels"):  # the package's exception types excepted (a leaf)
            assert all(d.startswith("ism_robot.kernels") or d == "ism_robot.errors" for d in deps), (name, deps)
    above = ("ism_robot.control", "ism_robot.engine", "ism_robot.simulate", "ism_robot.checks", "ism_robot.design")
    assert not any(d.startswith(above) for d in reachable(graph, "ism_robot.setup"))


def test_the_analysis_layer_sits_below_the_checks_and_the_design():
    graph = import_graph()
    for name in ("ism_robot.checks", "ism_robot.design"):
        assert any(d.startswith("ism_robot.analysis") for d in graph[name]), name
    for name in (m for m in graph if m.startswith("ism_robot.analysis")):
        assert not reachable(graph, name) & {"ism_robot.checks", "ism_robot.design", "ism_robot.simulate"}, name
    for name in ("ism_robot.analysis.model", "ism_robot.analysis.band"):
        assert not any(d.startswith(("ism_robot.control", "ism_robot.engine")) for d in reachable(graph, name))


def defined_names(tree: ast.Module) -> set[str]:
    """Names a module defines itself at its top level: functions, classes and assignments (also
    inside top-level ``if`` and ``try`` blocks), not the names it imports."""
    names = set()

    def visit(statements):
        for node in statements:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                names.add(node.name)
            elif isinstance(node, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
                targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                names.update(n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name))
            elif isinstance(node, (ast.If, ast.Try)):
                for block in ("body", "orelse", "finalbody"):
                    visit(getattr(node, block, []))
                for handler in getattr(node, "handlers", []):
                    visit(handler.body)

    visit(tree.body)
    return names


def imports_through_reexports(sources: dict[str, tuple[str, bool]]) -> list[str]:
    """``from X import name`` in a module (not a package's ``__init__``, the public facade)
    where X neither defines ``name`` nor has it as a submodule: the name comes through X's
    re-export. ``sources``: module name -> (source, is_package)."""
    trees = {name: ast.parse(text) for name, (text, _) in sources.items()}
    defined = {name: defined_names(tree) for name, tree in trees.items()}
    found = []
    for name, tree in trees.items():
        if sources[name][1]:
            continue
        here = name.rpartition(".")[0]
        for node in ast.walk(tree):
            if not isinstance(node, ast.ImportFrom):
                continue
            target = imported_module(node, here)
            if target not in trees:
                continue
            for alias in node.names:
                if f"{target}.{alias.name}" not in trees and alias.name not in defined[target]:
                    found.append(f"{name}:{node.lineno}: {alias.name} from {target}")
    return found


def test_the_reexport_reader_sees_a_name_taken_through_another_module():
    sources = {
        f"{ROOT}.low": ("def build():\n    pass\n", False),
        f"{ROOT}.mid": ("from .low import build\n\ndef run():\n    return build()\n", False),
        f"{ROOT}.top": ("def f():\n    from .mid import build, run\n", False),
    }
    assert imports_through_reexports(sources) == [f"{ROOT}.top:2: build from {ROOT}.mid"]


def test_modules_import_names_from_where_they_are_defined():
    sources = {module_name(p): (p.read_text(), p.name == "__init__.py") for p in PACKAGE.rglob("*.py")}
    assert imports_through_reexports(sources) == []
