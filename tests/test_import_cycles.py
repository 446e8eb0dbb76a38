"""No module of flexarm_core, server or web imports itself in a circle, function-local imports included.

The graph is read from the source (ast), not from what an import happens to load: an import inside a
function counts as much as one at the top (it runs as soon as the function does); an import under
``if TYPE_CHECKING:`` does not (it never runs). Importing ``a.b.c`` runs ``a/__init__`` and ``a/b/__init__``:
those package edges are left out, as every package would otherwise be a cycle with its own modules.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("flexarm_core", "server", "web")


def _modules(root: Path, packages: Iterable[str]) -> dict[str, Path]:
    mods: dict[str, Path] = {}
    for pkg in packages:
        for path in (root / pkg).rglob("*.py"):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(parts)] = path
    return mods


def _imported_names(node: ast.AST, package: str) -> list[str]:
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if isinstance(node, ast.ImportFrom):
        base = node.module or ""
        if node.level:
            up = package.split(".")
            up = up[: len(up) - (node.level - 1)] if node.level > 1 else up
            base = ".".join(up + ([base] if base else []))
        return [base] + [f"{base}.{a.name}" for a in node.names]
    return []


def import_graph(root: Path, packages: Iterable[str] = PACKAGES) -> dict[str, set[str]]:
    """Module -> the project's modules it imports anywhere in its source (but under TYPE_CHECKING)."""
    mods = _modules(root, packages)

    def resolve(name: str) -> str | None:  # the longest known module that ``name`` is or lies inside
        while name:
            if name in mods:
                return name
            name = name.rpartition(".")[0]
        return None

    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, path in mods.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        package = m if path.name == "__init__.py" else m.rpartition(".")[0]
        typing_only = {id(n) for top in ast.walk(tree)
                       if isinstance(top, ast.If) and "TYPE_CHECKING" in ast.unparse(top.test)
                       for n in ast.walk(top)}  # fmt: skip
        for node in ast.walk(tree):
            if id(node) in typing_only:
                continue
            for name in _imported_names(node, package):
                target = resolve(name)
                if target and target != m and not (m.startswith(target + ".") and mods[target].name == "__init__.py"):
                    graph[m].add(target)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected sets of more than one module (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            v, successors = work[-1]
            w = next(successors, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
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
    return found


def test_no_import_cycles_in_flexarm_core_server_or_web() -> None:
    graph = import_graph(ROOT)
    assert len(graph) > 100, "the packages were not found"  # 158 modules today
    assert cycles(graph) == []


def test_the_check_sees_a_cycle_closed_by_a_function_local_import(tmp_path: Path) -> None:
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("from pkg.a import f\n")
    (pkg / "a.py").write_text("from pkg.sub import b\n\ndef f():\n    return b\n")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "b.py").write_text("def g():\n    from ..c import h\n    return h\n")
    (pkg / "c.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg.a import f\n"
                              "import pkg.a as a\n")
    (pkg / "d.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import pkg.c\n")
    graph = import_graph(tmp_path, ["pkg"])
    assert graph["pkg.sub.b"] == {"pkg.c"}  # relative, function-local
    assert graph["pkg.d"] == set()  # for type checkers only
    assert cycles(graph) == [["pkg.a", "pkg.c", "pkg.sub.b"]]
    (pkg / "c.py").write_text("")
    assert cycles(import_graph(tmp_path, ["pkg"])) == []
