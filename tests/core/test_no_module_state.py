"""No module-level mutable state in flexarm_core: what a run needs is in its plan (flexarm_core.control.plan).

A cache at module level (``functools.lru_cache``, a dict filled as a side effect, a ``global``)
makes a run's speed and, where it is filled by another process, its correctness depend on what
ran before it in the process. The scan reads every module's source (``ast``) and reports each
``global`` statement, each ``lru_cache``/``functools.cache``, and each mutation (item assignment
or deletion, an in-place operator, or a mutating method such as ``append``, ``update`` or
``clear``) of a dict, list or set bound at a module's top level, from any module of the package.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

CORE = Path(__file__).resolve().parents[2] / "flexarm_core"
MUTATORS = {"append", "extend", "insert", "pop", "popitem", "clear", "update", "setdefault", "add", "discard",
            "remove", "sort", "reverse", "appendleft", "extendleft", "move_to_end", "__setitem__", "__delitem__"}
CONTAINER_CALLS = {"dict", "list", "set", "defaultdict", "OrderedDict", "deque", "Counter"}
CACHES = {"lru_cache", "cache"}


def _is_container(value: ast.expr | None) -> bool:
    if isinstance(value, ast.Dict | ast.List | ast.Set | ast.DictComp | ast.ListComp | ast.SetComp):
        return True
    if isinstance(value, ast.Call):
        f = value.func
        name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None
        return name in CONTAINER_CALLS
    return False


def _module_containers(tree: ast.Module) -> set[str]:
    names: set[str] = set()
    for node in tree.body:
        if isinstance(node, ast.Assign) and _is_container(node.value):
            names |= {t.id for t in node.targets if isinstance(t, ast.Name)}
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and _is_container(node.value):
            names.add(node.target.id)
    return names


def _root(node: ast.expr) -> tuple[str | None, str | None]:
    """(bare name, attribute name) a mutated expression is rooted at: ``X[k]`` -> (X, None), ``m.X[k]`` -> (None, X)."""
    while isinstance(node, ast.Subscript):
        node = node.value
    if isinstance(node, ast.Name):
        return node.id, None
    if isinstance(node, ast.Attribute):
        return None, node.attr
    return None, None


def _local_names(func: ast.FunctionDef | ast.AsyncFunctionDef) -> set[str]:
    args = func.args
    names = {a.arg for a in [*args.posonlyargs, *args.args, *args.kwonlyargs]}
    names |= {a.arg for a in (args.vararg, args.kwarg) if a is not None}
    for node in ast.walk(func):
        if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            names.add(node.id)
    return names


def _mutated(target: ast.expr, local: set[str], mine: set[str], everywhere: set[str]) -> bool:
    bare, attr = _root(target)
    if bare is not None:
        return bare in mine and bare not in local
    return attr in everywhere


def violations(sources: dict[str, str]) -> list[str]:
    """Each piece of module-level mutable state in ``sources`` (module name -> its text), as "module:line what"."""
    trees = {name: ast.parse(text) for name, text in sources.items()}
    containers = {name: _module_containers(tree) for name, tree in trees.items()}
    everywhere: set[str] = set().union(*containers.values()) if containers else set()
    found: list[str] = []
    for name, tree in trees.items():
        mine = set(containers[name])
        for top in tree.body:  # names imported from a module of the package that holds them
            if isinstance(top, ast.ImportFrom) and top.module in containers:
                mine |= {a.asname or a.name for a in top.names if a.name in containers[top.module]}
        shadowed: dict[int, set[str]] = {}  # per node: the names bound locally in the functions around it
        for func in ast.walk(tree):
            if isinstance(func, ast.FunctionDef | ast.AsyncFunctionDef):
                local = _local_names(func)
                for inner in ast.walk(func):
                    shadowed.setdefault(id(inner), set()).update(local)
        for node in ast.walk(tree):
            where = f"{name}:{getattr(node, 'lineno', 0)}"
            local = shadowed.get(id(node), set())
            if isinstance(node, ast.Global):
                found.append(f"{where} global {', '.join(node.names)}")
            elif isinstance(node, ast.Attribute) and node.attr in CACHES and isinstance(node.value, ast.Name) \
                    and node.value.id == "functools":
                found.append(f"{where} functools.{node.attr}")
            elif isinstance(node, ast.ImportFrom) and node.module == "functools":
                found += [f"{where} functools.{a.name}" for a in node.names if a.name in CACHES]
            elif isinstance(node, ast.Assign | ast.Delete):
                found += [f"{where} item of {ast.unparse(t.value)}" for t in node.targets
                          if isinstance(t, ast.Subscript) and _mutated(t, local, mine, everywhere)]
            elif isinstance(node, ast.AugAssign) and _mutated(node.target, local, mine, everywhere):
                found.append(f"{where} in-place {ast.unparse(node.target)}")
            elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in MUTATORS
                  and _mutated(node.func.value, local, mine, everywhere)):
                found.append(f"{where} {ast.unparse(node.func)}()")
    return found


def _package_sources(root: Path) -> dict[str, str]:
    return {".".join(p.relative_to(root.parent).with_suffix("").parts): p.read_text()
            for p in sorted(root.rglob("*.py"))}


def test_flexarm_core_keeps_no_module_level_mutable_state() -> None:
    found = violations(_package_sources(CORE))
    assert found == [], "module-level mutable state in flexarm_core (put it in the run's plan):\n" + "\n".join(found)


@pytest.mark.parametrize(("source", "kind"), [
    ("import functools\n@functools.lru_cache(maxsize=8)\ndef f(x):\n    return x\n", "functools.lru_cache"),
    ("from functools import cache\n", "functools.cache"),
    ("_N = 0\ndef bump():\n    global _N\n    _N += 1\n", "global _N"),
    ("_T: dict = {}\ndef keep(k, v):\n    _T[k] = v\n", "item of _T"),
    ("_T = {}\ndef forget():\n    _T.clear()\n", "_T.clear()"),
    ("_L = []\ndef add(x):\n    _L.append(x)\n", "_L.append()"),
    ("_S = set()\n_S |= {1}\n", "in-place _S"),
])
def test_the_scan_finds_each_kind(source: str, kind: str) -> None:
    found = violations({"pkg.mod": source})
    assert len(found) == 1 and found[0].endswith(kind), found


def test_the_scan_follows_a_table_into_another_module() -> None:
    """The shape of the outer-pole table the loop process installed: a dict in one module, filled from another."""
    sources = {"pkg.tuning": "TABLES: dict = {}\n",
               "pkg.loop": "from pkg import tuning\ndef install(k, t):\n    tuning.TABLES[k] = t\n"}
    assert violations(sources) == ["pkg.loop:3 item of tuning.TABLES"]


def test_the_scan_leaves_local_and_read_only_containers_alone() -> None:
    source = ("NAMES = {'a': 1}\nCOLUMNS = ('t', 'u')\n"
              "def f():\n    NAMES = {}\n    NAMES['b'] = 2\n    out = []\n"
              "    out.append(NAMES.get('a'))\n    return out\n")
    assert violations({"pkg.mod": source}) == []
