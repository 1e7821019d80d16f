"""The layout's rules, read from the source: imports flow one way between the packages, no
module imports another's `_private` name, and no modules import each other in a circle,
counting imports inside functions and `importlib.import_module("...")` with a literal name."""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("arena", "agents", "analytics", "league", "web", "cli")
# which project packages each may import (STYLE.md's layout); its own is always allowed
ALLOWED = {
    "arena": set(),
    "agents": {"arena"},
    "analytics": {"arena"},
    "league": {"arena", "agents", "analytics"},
    "web": {"arena", "agents", "analytics", "league"},
    "cli": set(PACKAGES),
}


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def project_modules(root: Path) -> dict[str, Path]:
    return {
        module_name(p, root): p
        for package in PACKAGES
        for p in sorted((root / package).rglob("*.py"))
        if "migrations" not in p.relative_to(root).parts  # Alembic loads those by path
    }


def imported(tree: ast.AST, module: str, *, is_package: bool) -> Iterator[tuple[str, str | None]]:
    """(module, name) for every import in `tree`: name None for `import x`, else the name
    taken `from` it; relative imports made absolute."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, None
        elif isinstance(node, ast.ImportFrom):
            source = node.module or ""
            if node.level:
                base = module.split(".") if is_package else module.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            for alias in node.names:
                yield source, alias.name
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            yield node.args[0].value, None


def owner(name: str, modules: dict[str, Path]) -> str | None:
    """The project module `name` lives in (the longest prefix that is one)."""
    parts = name.split(".")
    while parts:
        if ".".join(parts) in modules:
            return ".".join(parts)
        parts.pop()
    return None


def import_graph(root: Path) -> tuple[dict[str, set[str]], list[str]]:
    """Module -> project modules it imports, and the private names crossing modules."""
    modules = project_modules(root)
    edges: dict[str, set[str]] = {m: set() for m in modules}
    private: list[str] = []
    for module, path in modules.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        for source, name in imported(tree, module, is_package=path.name == "__init__.py"):
            full = f"{source}.{name}" if name else source
            target = owner(full, modules)
            if target is not None and target != module:
                edges[module].add(target)
            is_private = name is not None and name.startswith("_") and not name.startswith("__")
            if is_private and full not in modules and owner(source, modules) not in (None, module):
                private.append(f"{module} imports {name} from {source}")
    return edges, private


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return sorted(found)


def layer_violations(edges: dict[str, set[str]]) -> list[str]:
    out = []
    for module, targets in edges.items():
        package = module.split(".")[0]
        for target in sorted(targets):
            other = target.split(".")[0]
            if other != package and other not in ALLOWED[package]:
                out.append(f"{module} imports {target}")
    return out


@pytest.fixture(scope="module")
def graph() -> tuple[dict[str, set[str]], list[str]]:
    return import_graph(ROOT)


def test_imports_flow_one_way_between_packages(graph):
    edges, _ = graph
    assert layer_violations(edges) == []


def test_no_module_imports_another_modules_private_name(graph):
    _, private = graph
    assert private == []


def test_no_modules_import_each_other_in_a_circle(graph):
    edges, _ = graph
    assert cycles(edges) == []


def test_nothing_imports_the_command_line(graph):
    edges, _ = graph
    assert sorted(m for m, t in edges.items() if not m.startswith("cli") and "cli" in {
        x.split(".")[0] for x in t
    }) == []  # fmt: skip


def test_the_checks_catch_what_they_are_for(tmp_path):
    """The same checks on a small tree with one fault of each kind find each of them."""
    files = {
        "arena/__init__.py": "",
        "arena/a.py": "def _hidden():\n    pass\n",
        "agents/__init__.py": "",
        "agents/b.py": "from arena.a import _hidden\n",
        "agents/c.py": "def f():\n    from agents import d\n",
        "agents/d.py": "import importlib\nimportlib.import_module('agents.c')\n",
        "league/__init__.py": "",
        "league/e.py": "from web import app\n",
        "web/__init__.py": "",
        "web/app.py": "",
    }
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    edges, private = import_graph(tmp_path)
    assert private == ["agents.b imports _hidden from arena.a"]
    assert cycles(edges) == [["agents.c", "agents.d"]]
    assert layer_violations(edges) == ["league.e imports web.app"]
