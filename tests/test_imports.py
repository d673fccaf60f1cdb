"""The package's modules import each other without a circle (module-level imports, the ones
that make import order matter; ``if TYPE_CHECKING:`` blocks excluded)."""

import ast
from pathlib import Path

import ism_robot

PACKAGE = Path(ism_robot.__file__).parent


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def top_level_imports(tree: ast.Module, name: str, is_package: bool, modules) -> set[str]:
    """Modules of the package imported by the module's own body (not inside functions):
    ``from package import module`` counts as the module, ``from module import name`` as the
    module."""
    out = set()
    here = name if is_package else name.rpartition(".")[0]

    def visit(statements):
        for node in statements:
            if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
                continue
            if isinstance(node, (ast.If, ast.Try)):
                for block in ("body", "orelse", "finalbody"):
                    visit(getattr(node, block, []))
                for handler in getattr(node, "handlers", []):
                    visit(handler.body)
            elif isinstance(node, ast.Import):
                out.update(alias.name for alias in node.names if alias.name.startswith("ism_robot"))
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = here.split(".")
                    base = base[: len(base) - (node.level - 1)]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                if target.startswith("ism_robot"):
                    for alias in node.names:
                        sub = f"{target}.{alias.name}"
                        out.add(sub if sub in modules else target)

    visit(tree.body)
    return out


def import_graph() -> dict[str, set[str]]:
    modules = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph = {}
    for name, path in modules.items():
        found = top_level_imports(ast.parse(path.read_text()), name, path.name == "__init__.py", modules)
        graph[name] = {m for m in found if m in modules and m != name}
    return graph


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


def test_the_walker_sees_a_circle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_circle_in_the_package():
    graph = import_graph()
    assert "ism_robot.kernels.driver" in graph and graph["ism_robot.kernels.driver"]
    cycle = find_cycle(graph)
    assert cycle is None, " -> ".join(cycle)


def test_the_compiled_layer_and_the_setup_import_nothing_above_them():
    graph = import_graph()
    for name, deps in graph.items():
        if name.startswith("ism_robot.kernels"):  # the package's exception types excepted (a leaf)
            assert all(d.startswith("ism_robot.kernels") or d == "ism_robot.errors" for d in deps), (name, deps)
    assert not any(d.startswith(("ism_robot.control", "ism_robot.engine", "ism_robot.simulate"))
                   for d in graph["ism_robot.setup"])
